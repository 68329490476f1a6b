"""CAN protocol of the rig: database (configs/empact.dbc), compiled codecs, bus load,
transports. The device layer (the protocol endpoint of either side) is rig/can/endpoint.py; docs/protocol.md
documents frames, signals, scaling and rates."""
from rig.can.bus import BusSpec, CanBus, open_bus, parse_bus_spec
from rig.can.busload import BusLoadReport, bus_load, check_bus_load
from rig.can.codec import EncodeError, FrameCodec, SignalSpec
from rig.can.config import BusConfig, CanConfig, FrameTiming, frame_bits
from rig.can.dbc import (STATUS_ENABLED, STATUS_FAULT, STATUS_TRIPPED, STATUS_WATCHDOG,
                         Database, SignalKeys, load_dbc)

__all__ = ["BusSpec", "CanBus", "open_bus", "parse_bus_spec", "BusLoadReport", "bus_load",
           "check_bus_load", "EncodeError", "FrameCodec", "SignalSpec", "BusConfig",
           "CanConfig", "FrameTiming", "frame_bits", "SignalKeys",
           "STATUS_ENABLED", "STATUS_FAULT", "STATUS_TRIPPED", "STATUS_WATCHDOG", "Database",
           "load_dbc"]
