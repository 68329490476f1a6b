"""SocketCAN for real: scenarios on vcan0/vcan1 inside a QEMU guest with Debian's kernel.

This machine's kernel has no CAN; a guest kernel does, and it mounts this machine's / over
9p, so the project's code and installed packages run there unchanged
(../shared/reference/platform.md, docs/real-rig.md "How the vcan tests run").

- harness.py (host, pytest): boots the guest once per test session with every scenario
  the selected tests name (``@pytest.mark.vcan("module.function")``), reads their
  results back from the shared file system; skips with the reason where qemu, the kernel
  or the boot is missing.
- guest.py (guest, the init script runs it): runs the scenarios one after the other,
  one JSON line each.
- the scenario modules (exchange, preflight, errors, flood, fd): plain functions that
  import only python-can, rig.can and rig.can.endpoint (TCG runs Python ~17x slower; no plant,
  numba, scipy or pytest in the guest) and return what they observed as a dict.
"""
