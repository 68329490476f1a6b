"""Physics of the Empact CVT (Klaassen et al., 2008). Knows nothing of rig/ or of CAN."""
