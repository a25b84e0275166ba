"""The ``alignenv`` command line.

Sub-commands are registered by the layer that owns them, each module exposing
``add_parser(subparsers)`` that sets ``func`` on its parser:

* ``alignenv fly``       -- fly a scripted maneuver through the alignment pipeline
  (:mod:`alignenv.evaluation.fly`)
* ``alignenv theory``    -- Lipton's tables, error budgets and figures (:mod:`alignenv.theory.cli`)
* ``alignenv evaluate``  -- evaluate one policy (:mod:`alignenv.evaluation.cli`)
* ``alignenv compare``   -- several policies on the same seeds (:mod:`alignenv.evaluation.cli`)

Only the module of the command being run is imported (``alignenv -h`` imports none of
them), so help answers at once.  Usage errors print one line
``alignenv <cmd>: error: <message>`` on stderr and exit with status 2; so does any
:class:`alignenv.errors.ConfigError` (bad value, unwritable output path, unusable model)
escaping a command.  Other exceptions are bugs and keep their traceback.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence
from typing import NoReturn

from alignenv.errors import ConfigError

#: command -> (module that adds it, one-line summary for ``alignenv -h``).
COMMANDS: dict[str, tuple[str, str]] = {
    "fly": ("alignenv.evaluation.fly", "fly a scripted maneuver through the alignment pipeline "
                                       "(summary, plot, ACMI/.npz)"),
    "theory": ("alignenv.theory.cli", "Lipton's Tables 2-2/2-3, error budgets and figures"),
    "evaluate": ("alignenv.evaluation.cli",
                 "evaluate a policy (baseline:NAME, a model .zip or a run directory)"),
    "compare": ("alignenv.evaluation.cli", "compare several policies on the same seeds"),
}

EPILOG = """\
the main job -- train a short agent, evaluate it against the scripted baselines and
the committed default model, one report -- is a script, not a sub-command:
  python agents/run.py [--episodes 10] [--out reports/main]
training alone: python agents/train.py --config configs/ppo.yaml
help on one command: alignenv COMMAND -h"""


def one_line(exc: BaseException) -> str:
    """The exception's message on one line (a usage error prints exactly one line)."""
    return " ".join(str(exc).split()) or type(exc).__name__


class OneLineParser(argparse.ArgumentParser):
    """An argument parser whose usage errors are one line on stderr, exit status 2."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {one_line(Exception(message))} "
                     f"(see {self.prog} -h)\n")


def _selected(argv: Sequence[str]) -> str | None:
    for a in argv:
        if not a.startswith("-"):
            return a
    return None


def build_parser(argv: Sequence[str] = ()) -> argparse.ArgumentParser:
    """The parser, with the full sub-parser of the command named in *argv* only.

    The other commands are listed with their one-line summary (no import of their
    module); ``build_parser(["evaluate"])`` is what ``alignenv evaluate ...`` parses with.
    """
    parser = OneLineParser(
        prog="alignenv",
        description="Transfer-alignment maneuvers: simulation, theory, estimation, learning.",
        epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    from alignenv import __version__

    parser.add_argument("--version", action="version", version=f"alignenv {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    cmd = _selected(argv)
    if cmd in COMMANDS:
        name = COMMANDS[cmd][0]
        try:
            mod = importlib.import_module(name)
        except ModuleNotFoundError as exc:  # pragma: no cover - only while a layer is missing
            if exc.name != name:
                raise
        else:
            mod.add_parser(sub)
    for c, (_, summary) in COMMANDS.items():
        if c not in sub.choices:
            sub.add_parser(c, help=summary, add_help=False)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser(argv)
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        return int(args.func(args) or 0)
    except ConfigError as exc:
        print(f"alignenv {args.command}: error: {one_line(exc)}", file=sys.stderr)
        return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
