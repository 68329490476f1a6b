"""The `rig` command. Each subcommand lives in its own module with a ``register(sub)``.

A user error (bad config, sequence, log, bus spec) is one line on stderr and exit 2,
never a traceback.
"""
from __future__ import annotations

import argparse
import importlib
import os
import sys

# One thread per BLAS library: the model's matrices are 12 x 12 to 36 x 36, where worker
# threads gain nothing and, spinning beside a real-time loop, take its CPU. Set before
# numpy is imported (an operator's own setting wins).
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

from rig import __version__
from rig.errors import ConfigError, UserError

# Modules that add subcommands, in the order `rig --help` lists them.
COMMAND_MODULES = [
    "rig.commands.run",
    "rig.commands.sim",
    "rig.commands.plot",
    "rig.commands.bench",
    "rig.commands.busload",
    "rig.commands.check",
    "rig.commands.faults",
    "rig.commands.plant",
    "rig.commands.replay",
    "rig.commands.export",
]


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="rig", description="Empact CVT test-rig controller and plant simulator.")
    parser.add_argument("--version", action="version", version=f"rig {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMAND_MODULES:
        importlib.import_module(name).register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        return int(args.func(args) or 0)
    except (ConfigError, UserError) as exc:
        print(f"rig {args.command}: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"rig {args.command}: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
