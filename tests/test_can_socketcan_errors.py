"""SocketCAN for real (vcan0 in a QEMU guest, tests/vcan): error frames injected and judged
by class, a bus-off queued before the first cycle, a full TX queue."""
import pytest

from vcan.harness import vcan, vcan_guest  # noqa: F401  (the fixtures)


@pytest.mark.vcan("errors.classified")
def test_error_frames_are_classified_and_only_bus_trouble_counts(vcan):
    counts = vcan["counts"]
    assert vcan["handed_out"] == 0                  # never a device frame
    # lost arbitration, back to error-active, restarted: normal operation, not counted;
    # warning (+ counters), passive, protocol (+ bus error), ack, bus-off: bus trouble
    assert counts["error_frames"] == 5 and counts["error_frames_info"] == 3
    assert counts["bus_off"] == 1
    classes = [c for k, c, _ in vcan["events"] if k == "error_frame"]
    assert classes == ["lost_arbitration", "state", "state", "counters", "state",
                       "protocol", "bus_error", "ack", "bus_off", "restarted"]
    details = " | ".join(d for _, _, d in vcan["events"])
    for text in ("arbitration lost at bit 7", "back to error-active", "TX warning",
                 "TX passive", "error counters TX 97", "stuff", "in data", "no acknowledgement",
                 "bus-off"):
        assert text in details


@pytest.mark.vcan("errors.backlog_bus_off")
def test_a_bus_off_queued_before_the_first_cycle_is_counted(vcan):
    assert vcan["dropped"] == vcan["sent"] == vcan["counts"]["backlog"] == 10
    assert vcan["counts"]["bus_off"] == 1 and vcan["counts"]["error_frames"] == 1
    assert [(k, c) for k, c, _ in vcan["events"] if k != "preflight"] == [
        ("backlog", "startup"), ("error_frame", "bus_off")]
    assert vcan["after"] == 0


@pytest.mark.vcan("errors.tx_queue_full")
def test_refused_sends_are_counted_reported_and_not_returned_as_sent(vcan):
    refused = vcan["offered"] - len(vcan["accepted"])
    assert refused == vcan["offered"] // 3 > 0
    assert vcan["counts"]["tx_errors"] == refused and vcan["counts"]["tx"] == len(vcan["accepted"])
    # what send_all returned is exactly what reached the bus
    assert vcan["seen"] == vcan["accepted"] and vcan["seen_data"] == vcan["accepted_data"]
    events = vcan["events"]
    assert [(k, c) for k, c, _ in events][:1] == [("tx_refused", "enobufs")]
    assert "ENOBUFS" in events[0][2]
