"""SocketCAN for real (vcan0 in a QEMU guest, tests/vcan): the rig and its devices as two
processes through rig.can.bus and the device layer; the echo rule; a second master."""
import pytest

from vcan.common import CFG
from vcan.harness import vcan, vcan_guest  # noqa: F401  (the fixtures)


def carried(got: dict, sent: dict) -> list:
    """The keys of ``got`` whose value is not ``sent``'s within its signal's resolution."""
    scale = {s.name: s.scale for f in CFG.db.frames.values() for s in f.signals}
    return [k for k, v in got.items()
            if k in sent and abs(float(v) - float(sent[k])) > scale[k] / 2 + 1e-9]


@pytest.mark.vcan("exchange.two_processes")
def test_rig_and_devices_in_two_processes_take_each_others_frames(vcan):
    rig, dev = vcan["rig"], vcan["devices"]
    # on SocketCAN a frame from another local process arrives with is_rx False: taken
    assert False in rig["is_rx"] and False in dev["is_rx"]
    # every value went across, within its signal's resolution; the e-stop pressed by a
    # third local process (a panel, cansend) too
    assert carried({k: v for k, v in rig["values"].items() if k != "estop"},
                   vcan["measured"]) == []
    assert carried(dev["values"], vcan["commands"]) == []
    assert vcan["estop_sent"] > 0 and rig["values"]["estop"] is True
    for side in (rig, dev):
        s = side["stats"]
        assert s["accepted"] > 50 and s["counter"] == s["checksum"] == s["length"] == 0, side
        assert s["unknown_id"] == 0 and s["ignored"] == 0 and side["counts"]["echo"] == 0
        assert side["counts"]["tx_errors"] == 0
    assert min(rig["frames"].values()) > 0 and min(dev["frames"].values()) > 0
    # the simulator plays the e-stop node too: the panel's frames are a second master there
    assert rig["counts"]["second_master"] == 0
    assert dev["counts"]["second_master"] == vcan["estop_sent"]


@pytest.mark.vcan("exchange.own_frames_echoed")
def test_own_frames_handed_back_are_echoes_by_this_sockets_sends(vcan):
    assert vcan["sent"] > 0 and vcan["got"] == 0
    assert vcan["counts"]["echo"] == vcan["sent"] and vcan["counts"]["second_master"] == 0


@pytest.mark.vcan("exchange.second_master")
def test_a_second_sender_of_a_rig_id_is_flagged_not_taken_for_an_echo(vcan):
    counts = vcan["counts"]
    assert counts["second_master"] == vcan["sent_other"] > 0 and counts["echo"] == 0
    assert not set(vcan["got_ids"]) & set(vcan["own_ids"])   # never handed to the device layer
    assert vcan["got_ids"] and vcan["ignored"] == 0           # the device frames still are
    kinds = [(k, c) for k, c, _ in vcan["events"]]
    assert ("second_master", "0x100") in kinds
