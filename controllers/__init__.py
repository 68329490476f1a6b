"""Pure control computation: no I/O, no clock, no imports from rig/."""
