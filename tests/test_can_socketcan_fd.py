"""SocketCAN for real (vcan1, MTU 72, in a QEMU guest, tests/vcan): CAN FD with bus.fd on."""
import pytest

from vcan.common import MEASURED
from vcan.harness import vcan, vcan_guest  # noqa: F401  (the fixtures)


@pytest.mark.vcan("fd.fd_frames")
def test_fd_frames_with_bitrate_switch_and_classic_frames_on_an_fd_bus(vcan):
    assert vcan["fd_received"] == {"is_fd": True, "brs": True, "dlc": 64, "data_ok": True}
    assert vcan["classic_received"] == vcan["sent"] - 1 == vcan["rig_accepted"]
    assert vcan["omega_p"] == pytest.approx(MEASURED["omega_p"], abs=0.01)
    assert "CAN FD" in vcan["preflight"] and vcan["preflight"].endswith("ready")
