"""The host side of the vcan tests: boot the guest once, run the selected scenarios, hand
each test its scenario's result (pytest fixtures ``vcan_guest`` and ``vcan``).

A test names its scenario in its marker and gets the dict the scenario returned::

    from vcan.harness import vcan, vcan_guest  # noqa: F401  (the fixtures)

    @pytest.mark.vcan("exchange.two_processes")
    def test_x(vcan):
        assert vcan["rig_values"]["omega_p"] == 150.0

A scenario that raised fails its test with the guest's traceback; a guest that cannot
run (no qemu-system-x86_64, no kernel or initrd in /boot, no boot) skips every vcan test
with the reason. EMPACT_VCAN_KEEP=1 keeps the guest's work directory (console log,
results) and prints its path; EMPACT_VCAN_RIG=TREE runs the scenarios against the rig
package of another tree (an older commit: which scenarios fail there).
"""
from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
BOOT_TIMEOUT_S = 300      # from start to the init script running (15 s measured idle)
RUN_TIMEOUT_S = 900       # the whole guest: a backstop (about 90 s idle)
SCENARIO_TIMEOUT_S = 300  # one scenario (guest.py stops it with SIGALRM): a backstop
QEMU = "qemu-system-x86_64"

INIT = """#!/bin/sh
# init of the vcan test guest (tests/vcan/harness.py): set up, run the scenarios, power off
export PATH=/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin
W={work}
mountpoint -q /proc || mount -t proc proc /proc
mountpoint -q /sys || mount -t sysfs sys /sys
mountpoint -q /dev || mount -t devtmpfs dev /dev
mount -t tmpfs tmpfs /run
mkdir -p /dev/shm && mount -t tmpfs tmpfs /dev/shm
cut -d' ' -f1 /proc/uptime > $W/booted
{{ modprobe vcan && modprobe can-raw &&
  ip link add dev vcan0 type vcan && ip link set vcan0 mtu 16 && ip link set vcan0 up &&
  ip link add dev vcan1 type vcan && ip link set vcan1 mtu 72 && ip link set vcan1 up &&
  echo ok; }} > $W/setup.log 2>&1
cd {root}
HOME=/root PYTHONPATH={code}:{root}/tests PYTHONUNBUFFERED=1 \\
  {python} {root}/tests/vcan/guest.py $W/job.json > $W/guest.log 2>&1
cut -d' ' -f1 /proc/uptime > $W/done
sync
echo o > /proc/sysrq-trigger
while :; do sleep 1; done
"""


@dataclass
class GuestRun:
    """What one boot gave: results by scenario, or the reason there are none."""
    results: dict = field(default_factory=dict)
    skip: str | None = None
    boot_s: float | None = None     # host seconds until the init script ran
    wall_s: float = 0.0             # host seconds for the whole guest
    work: Path | None = None
    log_tail: str = ""


def unavailable() -> str | None:
    """Why the guest cannot be started here (None: it can)."""
    if shutil.which(QEMU) is None:
        return f"no {QEMU} (Debian package qemu-system-x86; .ci/run installs it)"
    kernel, initrd = boot_files()
    if kernel is None:
        return "no kernel in /boot (Debian package linux-image-amd64; .ci/run installs it)"
    if initrd is None:
        return f"no initrd for {kernel.name} in /boot"
    return None


def boot_files() -> tuple[Path | None, Path | None]:
    """The newest /boot/vmlinuz-* and its initrd."""
    kernels = sorted(Path("/boot").glob("vmlinuz-*"),
                     key=lambda p: [int(x) if x.isdigit() else x for x in
                                    p.name.replace("-", ".").split(".")])
    if not kernels:
        return None, None
    kernel = kernels[-1]
    initrd = Path("/boot") / kernel.name.replace("vmlinuz-", "initrd.img-")
    return kernel, initrd if initrd.exists() else None


def qemu_argv(kernel: Path, initrd: Path, init: Path) -> list[str]:
    """platform.md's recipe: TCG (a KVM guest hung after the boot loader), this machine's
    / over 9p as the guest's root, our init script as its init."""
    return [QEMU, "-accel", "tcg,thread=multi", "-cpu", "max", "-smp", "2",
            "-m", "2048", "-nographic", "-no-reboot", "-kernel", str(kernel), "-initrd",
            str(initrd), "-fsdev",
            "local,id=r,path=/,security_model=passthrough,multidevs=remap",
            "-device", "virtio-9p-pci,fsdev=r,mount_tag=rootfs", "-append",
            "console=ttyS0 root=rootfs rootfstype=9p rootflags=trans=virtio,version=9p2000.L,"
            f"msize=512000 rw init={init} panic=-1 quiet"]


def run_guest(scenarios: list[str]) -> GuestRun:
    """Boot, run ``scenarios`` ("module.function" under tests/vcan), power off."""
    why = unavailable()
    if why:
        return GuestRun(skip=why)
    kernel, initrd = boot_files()
    work = Path(tempfile.mkdtemp(prefix="empact-vcan-", dir="/tmp"))
    (work / "job.json").write_text(json.dumps(
        {"scenarios": scenarios, "results": str(work / "results.jsonl"),
         "timeout_s": SCENARIO_TIMEOUT_S}))
    init = work / "init.sh"
    code = os.environ.get("EMPACT_VCAN_RIG") or ROOT
    init.write_text(INIT.format(work=work, root=ROOT, code=code, python=sys.executable))
    init.chmod(0o755)
    run = GuestRun(work=work)
    t0 = time.monotonic()
    with open(work / "console.log", "wb") as console:
        proc = subprocess.Popen(qemu_argv(kernel, initrd, init), stdin=subprocess.DEVNULL,
                                stdout=console, stderr=subprocess.STDOUT)
        try:
            while proc.poll() is None:
                now = time.monotonic() - t0
                if run.boot_s is None and (work / "booted").exists():
                    run.boot_s = now
                if (work / "done").exists() or now > RUN_TIMEOUT_S or \
                        (run.boot_s is None and now > BOOT_TIMEOUT_S):
                    try:
                        proc.wait(timeout=30)     # the guest powers itself off after done
                    except subprocess.TimeoutExpired:
                        pass
                    break
                time.sleep(0.2)
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
    run.wall_s = time.monotonic() - t0
    if run.boot_s is None and (work / "booted").exists():
        run.boot_s = run.wall_s
    run.log_tail = _tail(work / "console.log") + _tail(work / "guest.log")
    if run.boot_s is None:
        run.skip = (f"the guest did not boot within {BOOT_TIMEOUT_S} s (an initrd without "
                    f"the 9p modules? .ci/run adds them): {_tail(work / 'console.log', 3)}")
    else:
        setup = (work / "setup.log").read_text(errors="replace") if \
            (work / "setup.log").exists() else ""
        if "ok" not in setup.split():
            run.skip = f"vcan could not be set up in the guest: {' '.join(setup.split())}"
    results = work / "results.jsonl"
    if results.exists():
        for line in results.read_text().splitlines():
            try:
                r = json.loads(line)
            except ValueError:
                continue
            run.results[r["scenario"]] = r
    if os.environ.get("EMPACT_VCAN_KEEP"):
        print(f"vcan guest work directory: {work}", file=sys.stderr)
    else:
        shutil.rmtree(work, ignore_errors=True)
    return run


def _tail(path: Path, lines: int = 15) -> str:
    try:
        text = path.read_text(errors="replace")
    except OSError:
        return ""
    return " | ".join(" ".join(x.split()) for x in text.splitlines()[-lines:] if x.strip())


_session_run: list = []   # the one GuestRun of this pytest process


@pytest.fixture(scope="session")
def vcan_guest(request) -> GuestRun:
    """One boot for the session, running the scenario of every selected vcan test (each
    test module imports this fixture: the run is kept here, so they share it)."""
    if not _session_run:
        wanted = []
        for item in request.session.items:
            mark = item.get_closest_marker("vcan")
            if mark is not None and mark.args and mark.args[0] not in wanted:
                wanted.append(mark.args[0])
        run = run_guest(wanted)
        if run.skip is None:
            sys.stderr.write(f"\nvcan guest: booted in {run.boot_s:.1f} s, {len(wanted)} "
                             f"scenario(s), {run.wall_s:.1f} s in all\n")
        _session_run.append(run)
    return _session_run[0]


@pytest.fixture
def vcan(request, vcan_guest: GuestRun) -> dict:
    """The result of this test's scenario (its marker's argument)."""
    mark = request.node.get_closest_marker("vcan")
    assert mark is not None and mark.args, "a vcan test names its scenario: @pytest.mark.vcan(NAME)"
    if vcan_guest.skip:
        pytest.skip(f"vcan guest: {vcan_guest.skip}")
    name = mark.args[0]
    res = vcan_guest.results.get(name)
    if res is None:
        pytest.fail(f"scenario {name} left no result (guest timeout or crash): "
                    f"{vcan_guest.log_tail}", pytrace=False)
    if res["status"] != "passed":
        pytest.fail(f"scenario {name} failed in the guest:\n{res['error']}", pytrace=False)
    return res["out"]
