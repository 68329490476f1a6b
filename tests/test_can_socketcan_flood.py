"""SocketCAN for real (vcan0 in a QEMU guest, tests/vcan): a flood after a stall worked
off within the time budget per call, the receive buffer's size, kernel drops counted."""
import pytest

from vcan.harness import vcan, vcan_guest  # noqa: F401  (the fixtures)


@pytest.mark.vcan("flood.stall_flood")
def test_a_flood_after_a_stall_is_drained_by_time_budget_in_order_and_whole(vcan):
    assert vcan["received"] == vcan["sent"] and vcan["in_order"]
    # every call stopped at its time budget, far below the frame limit; the rest waited
    assert vcan["calls"][0] < vcan["max_drain"] and vcan["calls"][0] < vcan["sent"]
    assert vcan["n_calls"] > 3 and vcan["counts"]["drain_cut"] > 0
    kinds = [(k, c) for k, c, _ in vcan["events"]]
    assert ("backlog", "cut") in kinds and ("backlog", "drained") in kinds
    # the receive buffer holds STALL_BUDGET_S of a full bus; nothing was dropped
    assert vcan["rcvbuf"] >= vcan["rcvbuf_want"] and vcan["kernel_drops"] == 0
    assert "rcvbuf" not in [k for k, _ in kinds]


@pytest.mark.vcan("flood.kernel_drops")
def test_kernel_drops_are_counted_from_so_rxq_ovfl(vcan):
    lost = vcan["sent"] - vcan["held"]
    assert lost > 0 and vcan["kernel_drops"] == lost == vcan["counts"]["kernel_drops"]
    assert vcan["after"] == 5            # python-can's receive works with the option on
    assert any(k == "kernel_drops" for k, _, _ in vcan["events"])
    # CAN_FRAME_BYTES (what the buffer is sized by) covers a queued frame's kernel memory
    from rig.can.bus import CAN_FRAME_BYTES
    assert vcan["bytes_per_frame"] <= CAN_FRAME_BYTES
