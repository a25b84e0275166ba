"""One progress-bar factory for every loop of the project (evaluation, search, pretraining).

:func:`progress_bar` returns a ``tqdm`` bar that behaves on a terminal as usual
(one line redrawn in place with carriage returns) and, when the stream is *not*
a terminal (a log file, a pipe, ``io.StringIO``, CI output), writes plain lines
instead: one at the start, then at most one every ``log_interval`` seconds
(10 s by default), and one when the bar closes -- never a ``'\\r'`` and never
a cursor movement, so ``alignenv compare ... 2> log.txt`` gets a few readable
lines instead of hundreds of overwritten updates.  In a Jupyter kernel (stderr
is not a terminal there either) the notebook widget of ``tqdm.auto`` is used.

``disable=True`` gives a silent bar (the ``--no-progress`` flags).
"""

from __future__ import annotations

import sys
from collections.abc import Iterable
from typing import IO, Any

from tqdm.std import tqdm

__all__ = ["LOG_INTERVAL", "LineTqdm", "is_terminal", "progress_bar"]

LOG_INTERVAL = 10.0
"""Seconds between two lines of a bar written to a non-terminal stream."""


def is_terminal(stream: Any) -> bool:
    """True if *stream* has an ``isatty()`` that says so (False on any error)."""
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError, OSError):
        return False


def _in_notebook() -> bool:
    """True inside a Jupyter kernel (the test ``tqdm.autonotebook`` makes)."""
    ipython = sys.modules.get("IPython")
    try:
        shell = ipython.get_ipython() if ipython is not None else None
        return shell is not None and "IPKernelApp" in shell.config
    except Exception:
        return False


class LineTqdm(tqdm):
    """A tqdm that writes whole lines (no ``'\\r'``, no cursor moves): for logs and pipes.

    Lines come at most every ``mininterval`` seconds (tqdm's own rate limit),
    plus one at the start and one at :meth:`close` if the count moved since the
    last line.
    """

    def display(self, msg: str | None = None, pos: int | None = None) -> bool:
        if msg is not None:  # tqdm asks to clear (msg="") or to print a custom text
            if not msg:
                return False  # False: tqdm.close() then writes no '\r' either
            line = msg
        else:
            if getattr(self, "_logged_n", None) == self.n:
                return True  # nothing new (a refresh from tqdm.write or the monitor)
            line = self.__str__()
            self._logged_n = self.n
        self.fp.write(line.rstrip() + "\n")
        getattr(self.fp, "flush", lambda: None)()
        return True

    def clear(self, nolock: bool = False) -> None:
        return None

    def moveto(self, n: int) -> None:
        return None

    def close(self) -> None:
        if not getattr(self, "disable", True) and hasattr(self, "last_print_t"):
            with self._lock:
                self.display()  # the final count, if it changed since the last line
        self.leave = False
        super().close()


def progress_bar(iterable: Iterable[Any] | None = None, total: float | None = None,
                 desc: str | None = None, unit: str = "it", file: IO[str] | None = None,
                 disable: bool = False, leave: bool = False,
                 log_interval: float = LOG_INTERVAL, **kwargs: Any) -> tqdm:
    """A tqdm bar over *iterable* (or a manual one of *total*) on *file* (default stderr).

    On a terminal: an ordinary tqdm bar (cleared at the end unless *leave*).
    Elsewhere: a :class:`LineTqdm` writing one plain line at most every
    *log_interval* seconds.  Extra keyword arguments go to ``tqdm``.
    """
    stream = sys.stderr if file is None else file
    common: dict[str, Any] = {"total": total, "desc": desc, "unit": unit, "disable": disable}
    common.update(kwargs)
    if is_terminal(stream):
        return tqdm(iterable, file=stream, leave=leave, **common)
    if file is None and not disable and _in_notebook():
        from tqdm.notebook import tqdm as notebook_tqdm

        return notebook_tqdm(iterable, leave=leave, **common)
    common.setdefault("ascii", True)
    common.setdefault("mininterval", log_interval)
    common.setdefault("maxinterval", max(float(log_interval), 10.0))
    return LineTqdm(iterable, file=stream, leave=False, dynamic_ncols=False, **common)
