"""The ``alignenv`` command line.

Sub-commands are registered by the layer that owns them, each module
exposing ``add_parser(subparsers)`` that sets ``func`` on its parser:

* ``alignenv fly``      -- fly a scripted maneuver through JSBSim and print a summary
* ``alignenv theory``   -- Lipton's tables, error budgets and figures (:mod:`alignenv.theory.cli`)
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

#: Modules that contribute sub-commands (imported lazily so a missing optional
#: dependency of one command does not break the others).
_COMMAND_MODULES = (
    "alignenv.sim.cli",
    "alignenv.theory.cli",
    "alignenv.evaluation.cli",
)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="alignenv",
        description="Transfer-alignment maneuvers: simulation, theory, estimation, learning.",
    )
    from alignenv import __version__

    parser.add_argument("--version", action="version", version=f"alignenv {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in _COMMAND_MODULES:
        try:
            mod = importlib.import_module(name)
        except ModuleNotFoundError as exc:  # pragma: no cover - only while a layer is missing
            if exc.name == name:
                continue
            raise
        mod.add_parser(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    return int(args.func(args) or 0)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
