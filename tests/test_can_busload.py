"""Worst-case bus load: the stuffing formula, the default budget, refusal over the limit."""
import json
from pathlib import Path

import pytest

from plant.config import ConfigError
from rig.can.busload import bus_load, check_bus_load
from rig.can.config import CanConfig, default_config_path, frame_bits

DEFAULT_CONFIG = default_config_path()
from rig.cli import main
from rig.errors import UserError

from support.text import rewrite

CONFIG_TEXT = Path(DEFAULT_CONFIG).read_text()


def config_from(text, tmp_path):
    p = tmp_path / "rig.yaml"
    p.write_text(text.replace("dbc: empact.dbc", f"dbc: {Path(DEFAULT_CONFIG).parent / 'empact.dbc'}"))
    return p


def test_worst_case_bits_formula():
    # 8n + 47 + floor((34 + 8n - 1) / 4): 135 for 8 bytes (platform.md), 65 for 1
    assert [frame_bits(n) for n in range(9)] == [55, 65, 75, 85, 95, 105, 115, 125, 135]
    assert frame_bits(8, extended=True) == 64 + 67 + (54 + 64 - 1) // 4 == 160


def test_default_frame_set_fits_sixty_percent_of_1_mbit():
    report = check_bus_load(CanConfig.default())
    assert report.bitrate == 1_000_000
    assert report.total_pct <= 60.0
    # 1 kHz: SERVO_CMD 5 B, 2 x servo feedback 8 B, SHAFT_SPEED 6 B = 490 bit/ms; slow frames
    # INV_CMD 6 B + 2 x 8 B at 200 Hz, TORQUE 8 B and heartbeat 2 B at 100 Hz, e-stop 2 B at 20 Hz
    expected = (105 + 135 + 135 + 115) * 1000 + (115 + 2 * 135) * 200 + (135 + 75) * 100 + 75 * 20
    assert report.total_pct == pytest.approx(100 * expected / 1e6)
    rows = {r.name: r for r in report.rows}
    assert rows["AMP_P_FB"].bits == 135 and rows["AMP_P_FB"].rate_hz == 1000
    assert rows["TORQUE"].load_pct == pytest.approx(1.35)
    # the slow frames are spread: the busiest 1 ms cycle is the 1 kHz set plus one 8-byte frame
    assert report.peak_cycle_pct == pytest.approx(62.5)


def test_schedule_spreads_slow_frames_over_distinct_cycles():
    sched = CanConfig.default().schedule(1e-3)
    assert sched["SERVO_CMD"] == (1, 0) and sched["INV_CMD"][0] == 5 and sched["TORQUE"][0] == 10
    fives = [sched[n][1] for n in ("INV_CMD", "INV_D_FB", "INV_L_FB")]
    assert len(set(fives)) == 3


def test_over_the_limit_is_refused_with_the_figures(tmp_path):
    text = CONFIG_TEXT.replace("TORQUE:        {rate_hz: 100,  stale_ms: 40}",
                               "TORQUE:        {rate_hz: 1000, stale_ms: 5}")
    text = text.replace("INV_D_FB:      {rate_hz: 200,  stale_ms: 20}",
                        "INV_D_FB:      {rate_hz: 1000, stale_ms: 5}")
    text = text.replace("INV_L_FB:      {rate_hz: 200,  stale_ms: 20}",
                        "INV_L_FB:      {rate_hz: 1000, stale_ms: 5}")
    cfg = CanConfig.load(config_from(text, tmp_path))
    report = bus_load(cfg)
    assert report.total_pct == pytest.approx(58.95 + 3 * 13.5 - 1.35 - 2 * 2.7)
    with pytest.raises(UserError) as e:
        check_bus_load(cfg)
    msg = str(e.value)
    assert f"{report.total_pct:.2f} %" in msg and "bus.max_load_pct 80" in msg
    assert "TORQUE 13.50 %" in msg and "\n" not in msg


def test_max_load_pct_is_read_from_the_config(tmp_path):
    cfg = CanConfig.load(config_from(CONFIG_TEXT.replace("max_load_pct: 80", "max_load_pct: 50"),
                                     tmp_path))
    with pytest.raises(UserError, match="58.95 % of 1000000 bit/s is over bus.max_load_pct 50"):
        check_bus_load(cfg)


@pytest.mark.parametrize("entry, message", [
    ("TORQUE: {rate_hz: 300}", "frames.TORQUE.rate_hz: 300 Hz is not the loop rate 1000 Hz"),
    ("TORQUE: {rate_hz: 100, stale_ms: 5}", "frames.TORQUE.stale_ms: 5 ms is shorter than one"),
    ("TORQUES: {rate_hz: 100}", "unknown frame 'TORQUES'"),
    ("TORQUE: {rate: 100}", "unknown key 'frames.TORQUE.rate'"),
    ("TORQUE: {rate_hz: 100, phase: 10}", "frames.TORQUE.phase: must be < the frame's period"),
])
def test_bad_frame_entries_name_file_line_and_key(tmp_path, entry, message):
    text = CONFIG_TEXT.replace("  TORQUE:        {rate_hz: 100,  stale_ms: 40}", "  " + entry)
    path = config_from(text, tmp_path)
    with pytest.raises(ConfigError) as e:
        CanConfig.load(path).schedule(1e-3)
    line = next(i for i, t in enumerate(text.splitlines(), 1) if t.strip().startswith(entry[:7]))
    assert message in str(e.value)
    assert f"{path}:{line}:" in str(e.value)


def test_rates_default_to_the_dbc(tmp_path):
    line = next(ln for ln in CONFIG_TEXT.splitlines(keepends=True) if ln.startswith("  TORQUE:"))
    text = rewrite(CONFIG_TEXT, line, "")
    cfg = CanConfig.load(config_from(text, tmp_path))
    t = cfg.timing["TORQUE"]
    assert t.rate_hz == 100 and t.stale_s == pytest.approx(0.04)   # GenMsgCycleTime 10, 4 periods


def test_bus_section_is_checked(tmp_path):
    bad = CONFIG_TEXT.replace("options: {}", "options: {nosuchcan: {x: 1}}")
    with pytest.raises(ConfigError, match="unknown python-can interface 'nosuchcan'"):
        CanConfig.load(config_from(bad, tmp_path))
    with pytest.raises(ConfigError, match="unknown key 'bus.bitrat'"):
        CanConfig.load(config_from(CONFIG_TEXT.replace("bitrate: 1000000", "bitrat: 1000000"),
                                   tmp_path))


def test_cli_prints_the_table_and_json(capsys):
    assert main(["bus-load"]) == 0
    out = capsys.readouterr().out
    assert "SERVO_CMD" in out and "0x100" in out and "58.95" in out
    assert main(["bus-load", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["bus_load_pct"] == pytest.approx(58.95)
    assert {f["name"] for f in doc["frames"]} >= {"SERVO_CMD", "ESTOP", "RIG_HEARTBEAT"}


def test_cli_refuses_an_overloaded_config(tmp_path, capsys):
    path = config_from(CONFIG_TEXT.replace("max_load_pct: 80", "max_load_pct: 40"), tmp_path)
    assert main(["bus-load", "--config", str(path)]) == 2
    captured = capsys.readouterr()
    assert "total" in captured.out   # the figures are printed before the refusal
    assert captured.err.count("\n") == 1 and "over bus.max_load_pct 40" in captured.err


def test_bench_figure():
    from bench.can import bus_load_figure
    assert bus_load_figure() == {"bus_load_pct": pytest.approx(58.95)}
