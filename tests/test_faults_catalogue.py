"""rig/faults/: the catalogue, `rig faults --json`, parse_inject, the injectors."""
import json
import math
import re

import can
import pytest

from rig.can.codec import CHECKSUM
from rig.can.config import CanConfig
from rig.errors import UserError
from rig.faults.actions import Corrupt, Drop, Freeze, Noise, Other
from rig.faults.catalogue import GROSS_SLIP_RAMP_S, Injection, catalogue, parse_inject
from rig.faults.injector import Injector
from rig.safety.supervisor import State, Supervisor
from rig.safety.watchdogs import feedback_frames, frame_signals

from support.synth import DT, Synth, configs

CAN = CanConfig.default()
DB = CAN.db
FAULTS = catalogue(CAN)


def frame(name, **values):
    fc = DB.frame(name)
    v = {k: 0 for k in fc.keys}
    v.update(values)
    return fc, v


def test_json_shape_and_cli(capsys):
    from rig.cli import main
    assert main(["faults", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out == [f.as_json() for f in FAULTS]
    for item in out:
        assert set(item) == {"name", "bound_ms", "outcome"}
        assert item["outcome"] in ("stop", "tolerate")
        assert item["bound_ms"] is None or item["bound_ms"] > 0
    assert main(["faults"]) == 0
    table = capsys.readouterr().out
    assert table.splitlines()[0].split()[:4] == ["NAME", "BOUND", "ms", "OUTCOME"]
    assert all(f.name in table for f in FAULTS)


def test_catalogue_covers_the_issue():
    names = {f.name for f in FAULTS}
    for fr in feedback_frames(DB):                       # loss of each feedback frame
        assert f"loss_{fr.name}" in names
    assert {f.name for f in feedback_frames(DB)} == {
        "AMP_P_FB", "AMP_S_FB", "SHAFT_SPEED", "INV_D_FB", "INV_L_FB", "TORQUE"}
    need = {"stuck_omega_p", "noisy_omega_s", "corrupt_single", "corrupt_burst",
            "amp_trip_INV_D", "heartbeat_loss", "bus_off", "stall_long", "stall_short",
            "gross_slip"}
    assert need <= names and len(names) == len(FAULTS)
    out = {f.name: f.outcome for f in FAULTS}
    assert out["corrupt_single"] == out["stall_short"] == out["noisy_omega_s"] == "tolerate"
    assert out["corrupt_burst"] == out["bus_off"] == out["stall_long"] == "stop"


def test_every_fault_has_an_injector_that_does_something():
    kinds = (Drop, Corrupt, Freeze, Noise, Other)
    for f in FAULTS:
        acts = f.make(DB)
        assert acts and all(isinstance(a, kinds) for a in acts), f.name
        inj = Injector([Injection(f.name, 1.0)], DB)
        frames = [(fc.frame_id, fc.encode(frame(fc.name)[1], 3)) for fc in DB.frames.values()]
        moved = [(fc.frame_id, fc.encode({k: 2 * sp.resolution for k, sp in
                                          ((s.name, s) for s in fc.signals)}, 4))
                 for fc in DB.frames.values()]
        idle = ({"trip": set(), "estop": False}, {"bus_off": False}, 0.0, {"traction_scale": 1.0})
        before = (inj.device_actions(0.5), inj.bus_actions(0.5), inj.loop_stall(0.5),
                  inj.plant_actions(0.5))
        assert inj.apply_tx(frames, 0.5) == frames and before == idle, f.name
        after = (inj.device_actions(1.0), inj.bus_actions(1.0), inj.loop_stall(1.0),
                 inj.plant_actions(1.5))          # a plant fault may ramp in (gross_slip)
        tx = (inj.apply_tx(frames, 1.0), inj.apply_tx(moved, 1.001))
        assert after != idle or tx != (frames, moved), f"{f.name} injects nothing"
        assert inj.events(1.0) == [f"inject: {f.name} at 1 s"] and inj.events(1.1) == []


def test_drop_only_its_frame_and_keeps_messages():
    fc, v = frame("TORQUE", T_in=10.0)
    other, ov = frame("SHAFT_SPEED")
    msgs = [can.Message(arbitration_id=fc.frame_id, data=fc.encode(v, 1), is_extended_id=False),
            can.Message(arbitration_id=other.frame_id, data=other.encode(ov, 1), is_extended_id=False)]
    out = Injector([Injection("loss_TORQUE", 0.0)], DB).apply_tx(msgs, 0.0)
    assert [m.arbitration_id for m in out] == [other.frame_id] and isinstance(out[0], can.Message)


def test_corrupt_single_and_burst_fail_the_checksum_n_times():
    fc, v = frame("SHAFT_SPEED", omega_p=50.0)
    for name, n in (("corrupt_single", 1), ("corrupt_burst", 10)):
        inj = Injector([Injection(name, 0.0)], DB)
        checks = [fc.check(inj.apply_tx([(fc.frame_id, fc.encode(v, k % 16))], 0.0)[0][1])
                  for k in range(15)]
        assert checks[:n] == [CHECKSUM] * n and all(c >= 0 for c in checks[n:]), name


def test_freeze_keeps_counter_and_checksum_valid():
    fc = DB.frame("SHAFT_SPEED")
    inj = Injector([Injection("stuck_omega_p", 0.0)], DB)
    seen = []
    for k in range(20):
        data = fc.encode({"omega_p": 100.0 + k, "omega_s": 90.0 + k}, k % 16)
        out = inj.apply_tx([(fc.frame_id, data)], 0.001 * k)[0][1]
        assert fc.check(out) == k % 16
        d = fc.decode(out)
        seen.append((d["omega_p"], d["omega_s"]))
    assert {p for p, _ in seen} == {100.0} and seen[-1][1] == pytest.approx(109.0)


def test_noise_is_seeded_and_about_its_std():
    fc = DB.frame("SHAFT_SPEED")

    def run():
        inj = Injector([Injection("noisy_omega_s", 0.0)], DB)
        return [fc.decode(inj.apply_tx([(fc.frame_id, fc.encode({"omega_p": 0.0, "omega_s": 100.0}, 0))],
                                       0.0)[0][1])["omega_s"] - 100.0 for _ in range(2000)]
    a, b = run(), run()
    assert a == b
    rms = math.sqrt(sum(x * x for x in a) / len(a))
    assert 0.08 < rms < 0.12


def test_other_actions_times_and_durations():
    inj = Injector([Injection("bus_off", 2.0), Injection("stall_long", 1.0),
                    Injection("amp_trip_INV_L", 3.0), Injection("gross_slip", 4.0)], DB)
    assert inj.bus_actions(1.99) == {"bus_off": False}
    assert inj.bus_actions(2.1) == {"bus_off": True} and inj.bus_actions(2.2) == {"bus_off": False}
    assert inj.loop_stall(0.5) == 0.0 and inj.loop_stall(1.0) == 0.06 and inj.loop_stall(1.5) == 0.0
    assert inj.device_actions(3.5) == {"trip": {"INV_L"}, "estop": False}
    # gross slip: the traction falls linearly to 0.3 over GROSS_SLIP_RAMP_S from the injection
    assert inj.plant_actions(3.99) == inj.plant_actions(4.0) == {"traction_scale": 1.0}
    half = inj.plant_actions(4.0 + GROSS_SLIP_RAMP_S / 2)["traction_scale"]
    assert half == pytest.approx(0.65)
    assert inj.plant_actions(4.0 + GROSS_SLIP_RAMP_S) == {"traction_scale": pytest.approx(0.3)}
    assert inj.plant_actions(9.0) == {"traction_scale": pytest.approx(0.3)}


@pytest.mark.parametrize("text, msg", [
    ("loss_TORQUE", "--inject expects NAME@SECONDS"),
    ("a@b@c", "--inject expects NAME@SECONDS"),
    ("loss_TORQE@1", "unknown fault 'loss_TORQE' (did you mean 'loss_TORQUE'?); known: "
                     "loss_AMP_P_FB"),
    ("zzz@1", "unknown fault 'zzz'; known: loss_AMP_P_FB"),
    ("bus_off@soon", "time 'soon' is not a number of seconds"),
    ("bus_off@-1", "time must be a finite number of seconds >= 0"),
    ("bus_off@nan", "time must be a finite number"),
])
def test_parse_inject_errors(text, msg):
    with pytest.raises(UserError, match=re.escape(msg)):
        parse_inject(text)


def test_parse_inject_ok():
    assert parse_inject("stall_long@2.5") == Injection("stall_long", 2.5)
    assert parse_inject(" bus_off @ 0 ") == Injection("bus_off", 0.0)


# -- the supervisor detects each frame loss within its catalogue bound -------------------
@pytest.mark.parametrize("fr", [f.name for f in feedback_frames(DB)])
def test_frame_loss_detected_within_bound(fr):
    lim, w, s = configs()
    sig = frame_signals(DB)
    limits = {k: CAN.timing[k].stale_s for k in sig}
    sup = Supervisor(lim, w, s, DT, frame_signals=sig)
    syn = Synth(sup)
    period = {k: CAN.timing[k].period_s for k in sig}
    last_rx = {f: 0.0 for f in sig}
    t_inj = 0.7
    lost = {"on": False}

    def ages():
        for f in sig:
            k = math.floor(syn.t / period[f] + 1e-9)
            t_rx = k * period[f] + 0.0005             # arrival 0.5 ms after sending
            if t_rx > syn.t:
                t_rx -= period[f]
            if not (f == fr and t_rx >= t_inj):
                last_rx[f] = max(last_rx[f], t_rx)
        return {f: (syn.t - last_rx[f], limits[f]) for f in sig}
    syn.ages = ages
    syn.to_running()
    while syn.t < t_inj:
        syn.step()
    d, _ = syn.until(lambda d, c: d.state == State.FAULT)
    detect_ms = (syn.t - DT - t_inj) * 1000
    bound = next(f.bound_ms for f in FAULTS if f.name == f"loss_{fr}")
    assert detect_ms <= bound and f"frame {fr} stale" in " ".join(syn.texts())
