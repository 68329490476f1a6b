"""Errors that reach the operator as one line, never as a traceback."""
import traceback

from plant.config import ConfigError  # noqa: F401  (re-exported: bad files)


def describe(exc: BaseException) -> str:
    """An exception in one line: its type, its text and the file:line it was raised at
    (a bug reported to an operator or written to the log, not a traceback)."""
    tb = traceback.extract_tb(exc.__traceback__)
    at = f" at {tb[-1].filename.rsplit('/', 1)[-1]}:{tb[-1].lineno}" if tb else ""
    return f"{type(exc).__name__}: {' '.join(str(exc).split())}{at}"


class UserError(Exception):
    """A refusal the operator must read: printed as one line, exit status 2."""
