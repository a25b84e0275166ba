"""Where the benchmark scripts write their results: ``reports/benchmarks/`` (git-ignored).

Measurements are not committed: a run's JSON is a scratch file of the machine and the
moment it was taken on, and the README's benchmark table is the only committed record
(docs/performance.md, section 5 "How to measure").  Every script here that writes results:

* writes by default to ``reports/benchmarks/<script>_<YYYYmmdd-HHMMSS>.json`` (``_quick``
  before the time stamp for ``--quick`` runs), so two runs -- two trees compared back to
  back -- never overwrite each other;
* takes ``--out PATH`` for another file; an existing file is refused unless ``--overwrite``;
* checks that path with :func:`alignenv.outputs.check_output_file` *before* it measures
  anything, and exits with status 2 and one line ``<script>: error: --out=...`` on stderr
  when it cannot be written;
* writes through :func:`alignenv.outputs.write_or_fallback`, so a run that finished is not
  lost if the file cannot be written after all.

A tree older than ``alignenv.outputs`` on ``PYTHONPATH`` (comparing two trees) gets this
repository's copy of the module, loaded by path; it needs only ``alignenv.errors``.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import sys
import time
from pathlib import Path
from types import ModuleType
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
REPORTS = ROOT / "reports" / "benchmarks"


def _outputs() -> ModuleType:
    try:
        import alignenv.outputs as outputs
    except ImportError:  # an older tree on PYTHONPATH: this repository's module, by path
        spec = importlib.util.spec_from_file_location(
            "_alignenv_outputs", ROOT / "src" / "alignenv" / "outputs.py")
        assert spec is not None and spec.loader is not None
        outputs = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(outputs)
    return outputs


def add_out_arguments(parser: argparse.ArgumentParser) -> None:
    """``--out`` (default: a time-stamped file in ``reports/benchmarks/``) and ``--overwrite``."""
    parser.add_argument("--out", default=None,
                        help="result file (default: reports/benchmarks/<script>_<time>.json)")
    parser.add_argument("--overwrite", action="store_true",
                        help="replace an existing --out file (refused otherwise)")


def default_out(script: str, quick: bool = False, suffix: str = ".json") -> Path:
    stamp = time.strftime("%Y%m%d-%H%M%S")
    return REPORTS / f"{script}{'_quick' if quick else ''}_{stamp}{suffix}"


def check_out(args: argparse.Namespace, script: str, quick: bool = False,
              suffix: str = ".json") -> Path:
    """The checked output path of this run (before any measurement); exit 2 if unwritable."""
    path = Path(args.out) if args.out else default_out(script, quick, suffix)
    outputs = _outputs()
    try:
        return Path(outputs.check_output_file(path, "--out", overwrite=args.overwrite))
    except outputs.OutputPathError as exc:
        print(f"{script}.py: error: {' '.join(str(exc).split())}", file=sys.stderr)
        raise SystemExit(2) from None


def write_text(path: Path, text: str) -> Path:
    """Write *text* to *path* (its directory created), or to the fallback; say where."""
    written = Path(_outputs().write_or_fallback(path, lambda p: Path(p).write_text(text)))
    print(f"wrote {written}")
    return written


def write_json(path: Path, result: dict[str, Any]) -> Path:
    return write_text(path, json.dumps(result, indent=2) + "\n")
