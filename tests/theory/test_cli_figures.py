"""The ``alignenv theory`` command and the figure builders."""

from __future__ import annotations

import argparse

import pytest

from alignenv.theory import cli, figures


def _parse(argv):
    p = argparse.ArgumentParser()
    sub = p.add_subparsers(dest="command")
    cli.add_parser(sub)
    return p.parse_args(["theory", *argv])


def test_cli_prints_tables_and_budgets(capsys):
    args = _parse(["--alpha-sa", "0.1", "--bias-ug", "50", "--scale-ppm", "100"])
    assert args.func(args) == 0
    out = capsys.readouterr().out
    assert "Tables 2-2 and 2-3" in out and "indeterm." in out
    # the worked example of Sec. 2.4.2.5 appears in the null-seeking row: 0.1581 mrad
    assert "0.1581" in out and "0.1633" in out
    for tech in ("Vertical indication", "Gyrocompassing", "Star tracking", "Fix-monitored",
                 "Vector matching", "Composite", "Optical"):
        assert tech in out


def test_cli_writes_all_figures(tmp_path, capsys):
    args = _parse(["--no-tables", "--no-budgets", "--out", str(tmp_path)])
    assert args.func(args) == 0
    names = sorted(p.name for p in tmp_path.iterdir())
    assert names == sorted(f"{k}.png" for k in figures.FIGURES)
    for p in tmp_path.iterdir():
        assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and p.stat().st_size > 10_000


def test_cli_reports_invalid_parameters(capsys):
    args = _parse(["--bias-ug", "-5", "--no-tables"])
    assert args.func(args) == 2
    err = capsys.readouterr().err  # one line on stderr naming the flag and its range
    assert err.count("\n") == 1 and "--bias-ug=-5.0 is invalid; allowed: " in err
    with pytest.raises(ValueError, match="--triad"):
        cli._triad_psi("1,2")


def test_top_level_cli_registers_theory(capsys):
    from alignenv.cli import main

    assert main(["theory", "--no-budgets"]) == 0
    assert "Tables 2-2" in capsys.readouterr().out
