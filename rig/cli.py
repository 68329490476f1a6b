"""The `rig` command. Each subcommand lives in its own module with a ``register(sub)``.

A user error (bad config, sequence, log, bus spec) is one line on stderr and exit 2,
never a traceback. Exit statuses (EXIT_STATUS) are what a CI pipeline tells apart.
"""
from __future__ import annotations

import argparse
import importlib
import os
import re
import sys
import traceback

# One thread per BLAS library (rig/blas.py says why), before numpy is imported.
from rig.blas import one_blas_thread

one_blas_thread()

from plant.config import unknown  # noqa: E402
from rig import __version__  # noqa: E402
from rig.errors import ConfigError, UserError, describe  # noqa: E402

EXIT_STATUS = ("exit status: 0 success; 1 the run or the comparison failed (rig run: aborted, "
               "fault, e-stop, incomplete log; rig sim: incomplete log or report; rig replay "
               "--controllers: not identical; rig replay --bus: frames refused; rig faults "
               "--suite: a fault not handled; rig analyze: a window flagged; rig identify: "
               "no parameter identifiable); 2 refused (bad argument, file, sequence, log, "
               "bus: one line); 3 internal error (a bug: one line, RIG_TRACEBACK=1 prints the "
               "traceback); 130 Ctrl-C outside a rig's run (rig run before its loop "
               "starts, replay, export, ...)")
EXIT_INTERNAL = 3

# Modules that add subcommands, in the order `rig --help` lists them.
COMMAND_MODULES = [
    "rig.commands.init",
    "rig.commands.run",
    "rig.commands.sim",
    "rig.commands.plot",
    "rig.commands.bench",
    "rig.commands.busload",
    "rig.commands.buscheck",
    "rig.commands.check",
    "rig.commands.faults",
    "rig.commands.plant",
    "rig.commands.replay",
    "rig.commands.export",
    "rig.commands.map",
    "rig.commands.analyze",
    "rig.commands.report",
    "rig.commands.identify",
    "rig.commands.campaign",
]


class RigParser(argparse.ArgumentParser):
    """argparse with the project's refusals: one line (no usage block), and a name that is
    not known (a subcommand, a choice, an option) with its closest known one and every
    allowed name (plant.config.unknown)."""

    _CHOICE = re.compile(r"invalid choice: '(.*)' \(choose from (.*)\)$")

    def error(self, message: str):
        m = self._CHOICE.search(message)
        if m:
            choices = [c.strip().strip("'") for c in m.group(2).split(",")]
            message = (message[:m.start()]
                       + unknown("choice", m.group(1), choices).replace("; known:", "; choose from"))
        self.exit(2, f"{self.prog}: {message} (see {self.prog} --help)\n")

    def parse_args(self, args=None, namespace=None):
        ns, extras = self.parse_known_args(args, namespace)
        if extras:
            parser = _chosen(self, ns)
            options = sorted({o for a in parser._actions for o in a.option_strings
                              if o.startswith("--")})
            bad = next((e for e in extras if e.startswith("-")), extras[0])
            if bad.startswith("-"):
                parser.error(unknown("option", bad.split("=")[0], options))
            parser.error(f"unexpected argument '{bad}'")
        return ns


def _chosen(parser: argparse.ArgumentParser, ns) -> argparse.ArgumentParser:
    """The (sub)parser of the command the arguments chose (`rig plant locus`: locus's)."""
    for act in parser._actions:
        if isinstance(act, argparse._SubParsersAction):
            sub = act.choices.get(getattr(ns, act.dest, None) or "")
            if sub is not None:
                return _chosen(sub, ns)
    return parser


def build_parser() -> argparse.ArgumentParser:
    parser = RigParser(
        prog="rig", description="Empact CVT test-rig controller and plant simulator.",
        epilog=EXIT_STATUS)
    parser.add_argument("--version", action="version", version=f"rig {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMAND_MODULES:
        importlib.import_module(name).register(sub)
    _describe(parser)
    return parser


def _describe(parser: argparse.ArgumentParser) -> None:
    """`rig CMD --help` says what CMD does: its one-line help where it has no description
    (subcommands of subcommands too)."""
    for act in parser._actions:
        if isinstance(act, argparse._SubParsersAction):
            for choice in act._choices_actions:
                cmd = act.choices[choice.dest]
                if not cmd.description and choice.help:
                    text = choice.help.replace("%%", "%")    # (help is %-formatted, this not)
                    cmd.description = text[:1].upper() + text[1:] + "."
                _describe(cmd)


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help(sys.stderr)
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
    except Exception as exc:  # noqa: BLE001 - a bug: one line and its own exit status
        if os.environ.get("RIG_TRACEBACK"):
            traceback.print_exc()
        print(f"rig {args.command}: internal error: {describe(exc)} (RIG_TRACEBACK=1 "
              f"shows the traceback)", file=sys.stderr)
        return EXIT_INTERNAL


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
