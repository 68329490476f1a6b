"""CANopen CiA 402 drives (servo amplifiers, inverters) beside the DBC devices.

The canopen package reads the EDS and gives the profile's tables; the 1 kHz path is the
rig's own codec. docs/canopen.md describes profiles, objects, start-up, state machine,
scaling, the lost-link reaction and the bus layout.

  config.py   drives_from_section(root, db): `buses:`, `canopen:`, `drives:` of rig.yaml
  eds.py      load_eds(path, node_id): an EDS as canopen's object dictionary, checked
  objects.py  CiA 301 / 402 tables (state machine, controlword, NMT, EMCY, PDO roles)
  codec.py    BusLink(cfg, bus, dt): the cycle's PDO codec, SYNC, heartbeat, EMCY
  startup.py  Startup(cfg, bus): NMT, SDO configuration and read-back, to Operation enabled
  layout.py   frames_by_bus, bus_reports: which frame on which bus, load per bus
"""
