"""Safety: limits, the rig's state machine with watchdogs and the safe stop, fault injection.

Pure computation (no I/O, no clock): rig/ composes it into the cycle.
"""
