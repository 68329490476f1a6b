"""SocketCAN error frames (rig/can/error_frames.py): classes and how each is judged."""
from hypothesis import given, settings, strategies as st

from rig.can import error_frames as ef


@settings(deadline=None, max_examples=500)
@given(st.integers(0, 0x7FF), st.binary(max_size=12))
def test_every_error_frame_gets_classes_each_judged_by_its_kind(can_id, data):
    classes = ef.classify(can_id, data)
    assert classes and all(c in ef.CLASSES for c, _, _ in classes)
    for cls, detail, counted in classes:
        assert isinstance(detail, str) and detail
        if cls == "state":
            assert counted == (detail != "back to error-active")
        else:
            assert counted == (cls in ef.COUNTED)
    assert ("bus_off" in [c for c, _, _ in classes]) == bool(can_id & ef.CAN_ERR_BUSOFF)


def test_the_details_drivers_send_are_read():
    assert ef.classify(ef.CAN_ERR_LOSTARB, bytes([12])) == [
        ("lost_arbitration", "arbitration lost at bit 12", False)]
    assert ef.classify(ef.CAN_ERR_CRTL, bytes([0, ef.CAN_ERR_CRTL_RX_OVERFLOW])) == [
        ("controller", "RX overflow", True)]
    assert ef.classify(ef.CAN_ERR_CRTL, bytes([0, ef.CAN_ERR_CRTL_ACTIVE])) == [
        ("state", "back to error-active", False)]
    assert ef.classify(ef.CAN_ERR_PROT | ef.CAN_ERR_ACK, bytes([0, 0, 0x01, 0x19])) == [
        ("protocol", "protocol violation (bit) in ACK slot", True),
        ("ack", "no acknowledgement (no other node on the bus received the frame)", True)]
    assert ef.classify(ef.CAN_ERR_TRX, bytes([0, 0, 0, 0, 0x70])) == [
        ("transceiver", "CANL short to ground", True)]
    assert ef.classify(ef.CAN_ERR_CNT, bytes([0, 0, 0, 0, 0, 0, 130, 4])) == [
        ("counters", "error counters TX 130 RX 4", False)]
    assert ef.classify(0, b"") == [("bus_error", "error frame 0x0 without a class", True)]
