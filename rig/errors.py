"""Errors that reach the operator as one line, never as a traceback."""
from plant.config import ConfigError  # noqa: F401  (re-exported: bad files)


class UserError(Exception):
    """A refusal the operator must read: printed as one line, exit status 2."""
