"""The private network namespace of the cross-process tests (no tests here)."""
from rig import netns


def netns_missing():
    """Why a private network namespace cannot be made here (None: it can)."""
    ok, why = netns.available()
    return None if ok else why
