"""Text rewrites of shipped files for tests (no tests here)."""


def rewrite(text: str, old: str, new: str, count: int = 1) -> str:
    """``text`` with ``old`` replaced by ``new``, where ``old`` occurs exactly ``count``
    times: a rewrite that misses (the file was reformatted) fails the test instead of
    letting it run on the unchanged text."""
    found = text.count(old)
    assert found == count, f"{old!r} occurs {found} times, expected {count}"
    return text.replace(old, new)
