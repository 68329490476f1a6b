"""The SocketCAN interface preflight: is the interface set up the way rig.yaml says?

python-can's socketcan interface takes the bus as the kernel has it: bitrate, CAN FD,
automatic restart and the TX queue are set with ``ip link``, never by the program that
opens the socket. So before a run arms, the interface's state is read
(``ip -details -json link show DEV``) and checked:

  exists, is CAN     a socketcan spec names a CAN interface (link type can)
  up                 a down interface takes no frame
  state              ERROR-ACTIVE: an interface already error-warning, error-passive or
                     bus-off has had errors since it came up (counters are reset by
                     taking it down and up)
  bitrate            rig.yaml ``bus.bitrate``: a node at another bitrate sees only
                     errors, and the bus-load check assumed this bitrate
  FD                 with ``bus.fd``: the interface in FD mode (MTU 72) at
                     ``bus.data_bitrate``; without it an FD interface is accepted (it
                     carries the classic frames too)
  restart-ms         > 0: after bus-off the controller rejoins the bus by itself after
                     this time, so the safe stop's frames (clamping held while the
                     torques ramp out) reach the devices again; 0 leaves the rig cut off
                     until someone types ``ip link set DEV type can restart``
  txqueuelen         at least the rig's largest burst of one cycle (its due frames plus
                     the last word, every cyclic frame at once), so a healthy bus never
                     refuses one of its frames; at most the frames it sends within the
                     longest staleness limit of those frames, so that a queue filled
                     while the bus was blocked never delivers a command older than
                     every device accepts when the bus comes back
  berr-reporting     on where the driver supports it: protocol and ACK errors then
                     reach the log as error frames (rig.can.error_frames), the evidence
                     of why a bus faulted; off, only state changes are reported

vcan (the kernel's virtual CAN) has no bitrate, controller state, error counters or
restart, and its qdisc is noqueue (a send never waits in a TX queue): the preflight says
so and checks what vcan has (exists, up, MTU for FD).

A failed check is one UserError line naming every problem and the ``ip link`` commands
that fix them; ``Preflight.text()`` is the table ``rig bus-check`` prints.
"""
from __future__ import annotations

import json
import math
import shutil
import socket
import subprocess
from dataclasses import dataclass, field

from rig.errors import UserError

__all__ = ["LinkState", "Preflight", "parse_link", "read_link", "tx_queue_bounds",
           "check_link", "preflight", "has_af_can", "RESTART_MS", "CANFD_MTU", "CAN_MTU"]

CAN_MTU, CANFD_MTU = 16, 72     # bytes of struct can_frame / canfd_frame (linux/can.h)
RESTART_MS = 100                # ms, what the fix command sets: one bus-off costs this
IP_TIMEOUT_S = 30.0            # s (instant on a rig; seconds in a TCG guest)


@dataclass
class LinkState:
    """What ``ip -details -json link show DEV`` says about a CAN interface (None where it
    does not say)."""
    name: str
    kind: str | None = None           # "can", "vcan", "vxcan", ... (linkinfo.info_kind)
    link_type: str | None = None      # "can" for every CAN interface
    up: bool = False                  # administratively up (flag UP)
    operstate: str | None = None
    mtu: int | None = None
    qdisc: str | None = None
    txqueuelen: int | None = None
    state: str | None = None          # ERROR-ACTIVE, ERROR-WARNING, ERROR-PASSIVE, BUS-OFF, ...
    bitrate: int | None = None
    data_bitrate: int | None = None
    restart_ms: int | None = None
    ctrlmode: tuple = ()              # e.g. ("FD", "BERR-REPORTING")
    ctrlmode_supported: tuple | None = None   # None: iproute2/kernel too old to say
    berr_tx: int | None = None
    berr_rx: int | None = None
    stats: dict = field(default_factory=dict)  # restarts, bus_error, bus_off, ... (xstats)

    @property
    def is_virtual(self) -> bool:
        return self.kind in ("vcan", "vxcan")


def _int(x) -> int | None:
    return int(x) if isinstance(x, (int, float)) and not isinstance(x, bool) and \
        math.isfinite(x) else None


def _dict(x) -> dict:
    return x if isinstance(x, dict) else {}


def _names(x) -> tuple:
    return tuple(str(v) for v in x) if isinstance(x, list) else ()


def parse_link(obj, name: str) -> LinkState:
    """A LinkState from the parsed JSON of ``ip -details -json link show NAME`` (a list of
    one object); any shape, never raises (what is missing stays None)."""
    if isinstance(obj, list):
        obj = next((o for o in obj if isinstance(o, dict)), {})
    obj = _dict(obj)
    info = _dict(obj.get("linkinfo"))
    data = _dict(info.get("info_data"))
    flags = _names(obj.get("flags"))
    bt, dbt, berr = _dict(data.get("bittiming")), _dict(data.get("data_bittiming")), \
        _dict(data.get("berr_counter"))
    supported = data.get("ctrlmode_supported")
    stats = {k: v for k, v in _dict(info.get("info_xstats")).items() if _int(v) is not None}
    kind = info.get("info_kind")
    state = data.get("state")
    return LinkState(
        name=str(obj.get("ifname") or name),
        kind=kind if isinstance(kind, str) else None,
        link_type=obj.get("link_type") if isinstance(obj.get("link_type"), str) else None,
        up="UP" in flags,
        operstate=obj.get("operstate") if isinstance(obj.get("operstate"), str) else None,
        mtu=_int(obj.get("mtu")),
        qdisc=obj.get("qdisc") if isinstance(obj.get("qdisc"), str) else None,
        txqueuelen=_int(obj.get("txqlen")),
        state=state if isinstance(state, str) else None,
        bitrate=_int(bt.get("bitrate")) or _int(data.get("bittiming_bitrate")),
        data_bitrate=_int(dbt.get("bitrate")) or _int(data.get("data_bittiming_bitrate")),
        restart_ms=_int(data.get("restart_ms")),
        ctrlmode=_names(data.get("ctrlmode")),
        ctrlmode_supported=_names(supported) if isinstance(supported, list) else None,
        berr_tx=_int(berr.get("tx")), berr_rx=_int(berr.get("rx")),
        stats=stats)


def read_link(name: str) -> LinkState | None:
    """The interface's state from ``ip``; None when it does not exist. UserError when
    ``ip`` is missing or its output cannot be read."""
    ip = shutil.which("ip")
    if ip is None:
        raise UserError(f"cannot check CAN interface {name}: the `ip` command (iproute2) "
                        "is not installed (apt-get install iproute2)")
    try:
        proc = subprocess.run([ip, "-details", "-json", "link", "show", "dev", name],
                              capture_output=True, text=True, timeout=IP_TIMEOUT_S)
    except (OSError, subprocess.SubprocessError) as exc:
        raise UserError(f"cannot check CAN interface {name}: `ip link show` failed: "
                        f"{exc}") from None
    if proc.returncode != 0:
        err = " ".join(proc.stderr.split())
        if "does not exist" in err or "Cannot find device" in err:
            return None
        raise UserError(f"cannot check CAN interface {name}: `ip link show` said: "
                        f"{err or f'exit status {proc.returncode}'}")
    try:
        obj = json.loads(proc.stdout)
    except ValueError:
        raise UserError(f"cannot check CAN interface {name}: `ip -json link show` gave no "
                        "JSON (iproute2 too old?)") from None
    return parse_link(obj, name)


def tx_queue_bounds(can_config, dt: float, nodes=None) -> tuple[int, int, str]:
    """(least, most, why) TX queue length for the frames ``nodes`` (default: the rig)
    send on a loop of step ``dt`` (see the module docstring)."""
    db, timing = can_config.db, can_config.timing
    nodes = nodes or (db.controller,)
    schedule = can_config.schedule(dt)
    tx = [f.name for f in db.sent_by(nodes)]
    cyclic = [n for n in tx if db.frame(n).send_type != "IfActive"]
    events = len(tx) - len(cyclic)            # IfActive frames may go on any cycle
    hyper = 1
    for n in cyclic:
        hyper = math.lcm(hyper, schedule[n][0])
    hyper = min(hyper, 100_000)
    due = max((sum(1 for n in cyclic if k % schedule[n][0] == schedule[n][1])
               for k in range(hyper)), default=0)
    least = due + events + len(cyclic)         # a cycle's frames, then the last word
    rate = sum(timing[n].rate_hz for n in tx)
    stale = max((timing[n].stale_s for n in tx if timing[n].stale_s > 0), default=0.0)
    most = max(least, math.floor(rate * stale + 1e-9))
    why = (f"{least} = one cycle's {due + events} frame(s) + the last word's {len(cyclic)}; "
           f"{most} = {rate:g} frames/s x the longest staleness limit {stale * 1e3:g} ms")
    return least, most, why


@dataclass
class Preflight:
    """The checked state: ``rows`` (setting, value, verdict) for the table, ``problems``
    (what is wrong, one phrase each), ``fixes`` (ip commands), ``notes``."""
    spec: str
    link: LinkState | None
    rows: list = field(default_factory=list)
    problems: list = field(default_factory=list)
    fixes: list = field(default_factory=list)
    notes: list = field(default_factory=list)
    # what the fix has to do: create (vcan), set up (bitrate, FD, restart-ms, MTU, up),
    # take down and up (error counters), the TX queue length to set
    need: dict = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        return not self.problems

    def refusal(self) -> str:
        """The one line a refusal prints."""
        fix = " && ".join(self.fixes)
        return (f"--bus {self.spec}: interface not ready: {'; '.join(self.problems)}"
                + (f"; fix: {fix}" if fix else ""))

    def raise_if_refused(self) -> None:
        if self.problems:
            raise UserError(self.refusal())

    def summary(self) -> str:
        """One line for the log: the state as found."""
        return f"{self.spec}: " + ", ".join(f"{k} {v}" for k, v, _ in self.rows)

    def text(self) -> str:
        """The table `rig bus-check` prints, then the verdict."""
        lines = [f"{self.spec}"]
        width = max((len(k) for k, _, _ in self.rows), default=0)
        for key, value, verdict in self.rows:
            lines.append(f"  {key:<{width}}  {value:<40} {verdict}".rstrip())
        lines += [f"  note: {n}" for n in self.notes]
        lines.append("ready" if self.ok else f"not ready: {'; '.join(self.problems)}")
        return "\n".join(lines)


def _setup(dev: str, link: LinkState | None, bus, restart: bool = True) -> list[str]:
    """The ip commands that set DEV up as rig.yaml ``bus`` wants it."""
    if link is not None and link.is_virtual:
        mtu = CANFD_MTU if bus.fd else None
        out = [f"ip link set {dev} down"] if (mtu and link.up) else []
        if mtu:
            out.append(f"ip link set {dev} mtu {mtu}")
        return out + [f"ip link set {dev} up"]
    opts = f"bitrate {bus.bitrate}"
    if bus.fd:
        opts += f" dbitrate {bus.data_bitrate} fd on"
    if restart:
        opts += f" restart-ms {RESTART_MS}"
    supported = link.ctrlmode_supported if link is not None else None
    if supported is None or "BERR-REPORTING" in supported:
        opts += " berr-reporting on"
    return [f"ip link set {dev} down", f"ip link set {dev} type can {opts}",
            f"ip link set {dev} up"]


def check_link(spec: str, dev: str, link: LinkState | None, bus, bounds=None) -> Preflight:
    """Judge ``link`` (None: no such interface) against rig.yaml ``bus`` (BusConfig);
    ``bounds``: tx_queue_bounds(...) or None (the TX queue length is then shown, not
    judged)."""
    pf = Preflight(spec, link)
    _judge(pf, dev, link, bus, bounds)
    need = pf.need
    if need.get("create"):
        pf.fixes += ["modprobe vcan", f"ip link add dev {dev} type vcan"]
        pf.fixes += _setup(dev, LinkState(dev, kind="vcan"), bus)
    elif need.get("find"):
        pf.fixes.append("`ip link` lists the interfaces (is the adapter plugged in, its "
                        "driver loaded?)")
    elif need.get("setup"):
        pf.fixes += _setup(dev, link, bus)
    elif need.get("bounce"):
        pf.fixes += [f"ip link set {dev} down", f"ip link set {dev} up"]
    if "txqueuelen" in need:
        pf.fixes.append(f"ip link set {dev} txqueuelen {need['txqueuelen']}")
    return pf


def _judge(pf: Preflight, dev: str, link: LinkState | None, bus, bounds) -> None:
    rows, problems, need = pf.rows, pf.problems, pf.need
    if link is None:
        problems.append(f"no interface {dev}")
        need["create" if dev.startswith("vcan") else "find"] = True
        return
    kind = link.kind or "unknown"
    rows.append(("type", f"{kind} (link type {link.link_type or '?'})",
                 "ok" if link.link_type == "can" else "NOT CAN"))
    if link.link_type != "can":
        problems.append(f"{dev} is not a CAN interface (link type {link.link_type})")
        return
    rows.append(("up", f"{'yes' if link.up else 'no'} (operstate {link.operstate or '?'})",
                 "ok" if link.up else "DOWN"))
    if not link.up:
        problems.append(f"{dev} is down")
        need["setup"] = True
    fd_ok = link.mtu == CANFD_MTU
    mtu_text = f"{link.mtu} ({'CAN FD' if fd_ok else 'classic CAN'})"
    if bus.fd:
        rows.append(("mtu", mtu_text, "ok" if fd_ok else "NOT FD"))
        if not fd_ok:
            problems.append(f"rig.yaml bus.fd is on but {dev} is not in FD mode "
                            f"(MTU {link.mtu}, FD needs {CANFD_MTU})")
            need["setup"] = True
    else:
        rows.append(("mtu", mtu_text, "ok"))
    if link.is_virtual:
        pf.notes.append(f"{kind} is a virtual bus: no bitrate, controller state, error "
                        "counters, restart-ms or berr-reporting to check; qdisc "
                        f"{link.qdisc or '?'}: a send never waits in a TX queue, so "
                        "txqueuelen does not apply")
        return
    _check_controller(pf, dev, link, bus, bounds)


def _check_controller(pf: Preflight, dev: str, link: LinkState, bus, bounds) -> None:
    """The checks of a real CAN controller (kind can and friends)."""
    rows, problems, need = pf.rows, pf.problems, pf.need
    state = link.state or "unknown"
    counters = (f" (berr-counter tx {link.berr_tx} rx {link.berr_rx})"
                if link.berr_tx is not None else "")
    if link.up:
        good = state == "ERROR-ACTIVE"
        rows.append(("state", state + counters, "ok" if good else state))
        if not good:
            problems.append(f"{dev} is {state}, not ERROR-ACTIVE{counters}")
            need["bounce"] = True
    if link.bitrate is None:
        rows.append(("bitrate", "not set", "NOT SET"))
        problems.append(f"{dev} has no bitrate set (rig.yaml bus.bitrate {bus.bitrate})")
        need["setup"] = True
    else:
        good = link.bitrate == bus.bitrate
        rows.append(("bitrate", f"{link.bitrate} bit/s (rig.yaml {bus.bitrate})",
                     "ok" if good else "WRONG"))
        if not good:
            problems.append(f"bitrate {link.bitrate} bit/s, rig.yaml bus.bitrate is "
                            f"{bus.bitrate}")
            need["setup"] = True
    if bus.fd:
        good = link.data_bitrate == bus.data_bitrate and "FD" in link.ctrlmode
        rows.append(("data bitrate", f"{link.data_bitrate or 'not set'} bit/s (rig.yaml "
                     f"{bus.data_bitrate})", "ok" if good else "WRONG"))
        if not good:
            problems.append(f"data bitrate {link.data_bitrate or 'not set'}, rig.yaml "
                            f"bus.data_bitrate is {bus.data_bitrate} with fd on")
            need["setup"] = True
    if link.restart_ms is None:
        rows.append(("restart-ms", "not reported", "?"))
        pf.notes.append("the driver does not report restart-ms: check that it restarts "
                        "after bus-off")
    else:
        good = link.restart_ms > 0
        rows.append(("restart-ms", f"{link.restart_ms}", "ok" if good else "OFF"))
        if not good:
            problems.append(f"restart-ms 0: after a bus-off {dev} would stay off the bus "
                            "and the safe stop could not reach the devices")
            need["setup"] = True
    q = link.txqueuelen
    if bounds is None:
        rows.append(("txqueuelen", f"{q}", "not judged (frame timing not given)"))
    else:
        least, most, why = bounds
        good = q is not None and least <= q <= most
        rows.append(("txqueuelen", f"{q} (the rig's frames need {least}..{most})",
                     "ok" if good else ("TOO SHORT" if q is None or q < least else "TOO LONG")))
        if not good:
            problems.append(f"txqueuelen {q}, outside {least}..{most} ({why})")
            need["txqueuelen"] = min(most, 2 * least)
    berr = "BERR-REPORTING" in link.ctrlmode
    supported = link.ctrlmode_supported
    if berr:
        rows.append(("berr-reporting", "on", "ok"))
    elif supported is not None and "BERR-REPORTING" not in supported:
        rows.append(("berr-reporting", "off (not supported by the driver)", "ok"))
    elif supported is None:
        rows.append(("berr-reporting", "off", "note"))
        pf.notes.append(f"berr-reporting is off (the driver does not say whether it "
                        f"supports it): protocol and ACK errors do not reach the log; "
                        f"ip link set {dev} type can berr-reporting on, where supported")
    else:
        rows.append(("berr-reporting", "off", "OFF"))
        problems.append("berr-reporting off: protocol and ACK errors would not reach the "
                        "log")
        need["setup"] = True
    if link.stats:
        pf.notes.append("since the interface came up: " + ", ".join(
            f"{k} {v}" for k, v in link.stats.items()))


def has_af_can() -> bool:
    """This kernel has SocketCAN (an AF_CAN raw socket opens)."""
    try:
        socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW).close()
    except (AttributeError, OSError):
        return False
    return True


def preflight(spec: str, dev: str, bus, can_config=None, dt: float = 1e-3) -> Preflight:
    """Read and judge interface ``dev`` for --bus ``spec`` (``bus``: BusConfig;
    ``can_config``: CanConfig, for the TX queue bounds of the rig's frames)."""
    if not has_af_can():
        pf = Preflight(spec, None)
        pf.problems.append("this kernel has no SocketCAN (AF_CAN sockets are not supported)")
        pf.fixes.append("modprobe can-raw (or a kernel built with CONFIG_CAN)")
        return pf
    bounds = tx_queue_bounds(can_config, dt) if can_config is not None else None
    return check_link(spec, dev, read_link(dev), bus, bounds)
