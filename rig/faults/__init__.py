"""Faults: the catalogue of every fault the rig handles (catalogue.py), what each one does
(actions.py), injecting them around the rig's hardware and the simulated devices
(injector.py), and the suite that injects each into its own run (suite.py)."""
