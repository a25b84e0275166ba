"""Report plots (bounded legends, percentile bands), the threshold columns of the Markdown
table, and the progress bar's quiet mode on streams that are not a terminal."""

from __future__ import annotations

import io
import time

from alignenv.progress import LineTqdm, progress_bar


class _Tty(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_progress_bar_writes_lines_not_carriage_returns_to_a_non_terminal() -> None:
    f = io.StringIO()
    bar = progress_bar(range(50), desc="episodes", unit="ep", file=f)
    assert isinstance(bar, LineTqdm)
    for _ in bar:
        pass
    out = f.getvalue()
    assert "\r" not in out and "\x1b" not in out
    lines = out.splitlines()
    # 50 fast updates inside one log interval: the start line and the final one only.
    assert len(lines) == 2
    assert lines[0].startswith("episodes:") and "0/50" in lines[0]
    assert "50/50" in lines[-1]


def test_progress_bar_rate_limits_lines_on_a_non_terminal() -> None:
    f = io.StringIO()
    bar = progress_bar(total=6, desc="x", file=f, log_interval=0.05)
    for _ in range(6):
        time.sleep(0.02)
        bar.update(1)
    bar.close()
    lines = f.getvalue().splitlines()
    assert "\r" not in f.getvalue()
    assert 3 <= len(lines) <= 5  # not one per update: ~one per 0.05 s plus start and end
    assert "6/6" in lines[-1]


def test_progress_bar_disabled_writes_nothing() -> None:
    f = io.StringIO()
    assert list(progress_bar(range(3), file=f, disable=True)) == [0, 1, 2]
    assert f.getvalue() == ""


def test_progress_bar_on_a_terminal_is_an_ordinary_tqdm() -> None:
    f = _Tty()
    bar = progress_bar(range(3), desc="t", file=f)
    assert not isinstance(bar, LineTqdm)
    list(bar)
    assert "\r" in f.getvalue()
