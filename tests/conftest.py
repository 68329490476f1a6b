"""Shared test set-up: the plant's compiled step is built (or loaded from numba's cache)
once before the tests start, so that no test, and no rig process a test starts, meets
the compiler inside a timeout (plant/jit.py)."""


def pytest_sessionstart(session):
    from plant.model import Plant
    from plant.params import load_params
    Plant(load_params())
