"""Helpers shared by the test modules (no tests here): the synthetic rig of the
supervisor tests (synth), the controller tests' parameters and measurements
(controllers), the replay tests' session log and damaged copies of it (replay), the
campaign tests' short sequence (campaign)."""
