"""Output paths checked before the work starts, and results never lost after it.

Every command that writes files (``alignenv evaluate/compare/fly``, ``agents/train.py``,
``agents/run.py``) checks its output paths *before* it flies or trains anything:

* :func:`check_output_file` -- the parent directory exists (or can be created) and is
  writable, the path is not a directory, and an existing file is refused unless the
  caller passes ``overwrite=True`` (the ``--overwrite`` flag of the CLI).
* :func:`check_output_dir` -- the directory exists and is writable, or can be created.

If writing still fails after the work (disk full, a directory removed meanwhile),
:func:`write_or_fallback` writes the same content to a named fallback path in
:func:`fallback_dir` and says where on stderr, so finished work is never lost.

No gymnasium, no heavy imports: the CLI calls these before it imports the simulation.
"""

from __future__ import annotations

import os
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

from alignenv.errors import ConfigError


class OutputPathError(ConfigError):
    """An output path cannot be written; the message names the option and the path."""


def _nearest_existing(path: Path) -> Path:
    p = path
    while not p.exists():
        if p.parent == p:
            break
        p = p.parent
    return p


def check_output_dir(path: str | Path, field: str) -> Path:
    """Return *path* as a :class:`Path` if it is, or can become, a writable directory.

    Nothing is created here; a missing directory is accepted when its nearest existing
    ancestor is a writable directory.  Raises :class:`OutputPathError` naming *field*.
    """
    p = Path(path)
    if p.exists() and not p.is_dir():
        raise OutputPathError(f"{field}={str(p)!r}: exists and is not a directory")
    base = _nearest_existing(p)
    if not base.is_dir():
        raise OutputPathError(f"{field}={str(p)!r}: {str(base)!r} is not a directory")
    if not os.access(base, os.W_OK | os.X_OK):
        raise OutputPathError(f"{field}={str(p)!r}: {str(base)!r} is not writable")
    return p


def check_output_file(path: str | Path, field: str, overwrite: bool = False) -> Path:
    """Return *path* as a :class:`Path` if a file can be written there.

    Refuses a directory, a parent that cannot be created or written, and an existing
    file unless *overwrite* (the message then names ``--overwrite``).
    """
    p = Path(path)
    if p.is_dir():
        raise OutputPathError(f"{field}={str(p)!r}: is a directory, expected a file path")
    if p.exists():
        if not overwrite:
            raise OutputPathError(f"{field}={str(p)!r}: file exists; pass --overwrite to "
                                  f"replace it")
        if not os.access(p, os.W_OK):
            raise OutputPathError(f"{field}={str(p)!r}: file exists and is not writable")
    check_output_dir(p.parent if str(p.parent) else Path("."), field)
    return p


def fallback_dir() -> Path:
    """Directory for results that could not be written where asked (created on demand).

    ``$ALIGNENV_FALLBACK_DIR`` if set, else ``<tmp>/alignenv-unsaved``.
    """
    d = Path(os.environ.get("ALIGNENV_FALLBACK_DIR")
             or Path(tempfile.gettempdir()) / "alignenv-unsaved")
    d.mkdir(parents=True, exist_ok=True)
    return d


def write_or_fallback(path: str | Path, write: Callable[[Path], object]) -> Path:
    """Call ``write(path)``; on :class:`OSError` call ``write(fallback)`` instead.

    The fallback is ``fallback_dir() / "<time>_<name>"``; a one-line warning on stderr
    names both paths.  Returns the path actually written.
    """
    p = Path(path)
    try:
        if str(p.parent):
            p.parent.mkdir(parents=True, exist_ok=True)
        write(p)
        return p
    except OSError as exc:
        alt = fallback_dir() / f"{time.strftime('%Y%m%d-%H%M%S')}_{p.name}"
        write(alt)
        print(f"warning: cannot write {str(p)!r} ({exc.strerror or exc}); "
              f"wrote {str(alt)!r} instead", file=sys.stderr)
        return alt


__all__ = ["OutputPathError", "check_output_dir", "check_output_file", "fallback_dir",
           "write_or_fallback"]
