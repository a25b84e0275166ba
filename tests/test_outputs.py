"""Output paths are checked before the work and results are not lost after it."""

from __future__ import annotations

import os

import pytest

from alignenv.outputs import (
    OutputPathError,
    check_output_dir,
    check_output_file,
    write_or_fallback,
)


def test_existing_file_refused_unless_overwrite(tmp_path):
    f = tmp_path / "r.json"
    f.write_text("{}")
    with pytest.raises(OutputPathError, match=r"--json=.*file exists; pass --overwrite"):
        check_output_file(f, "--json")
    assert check_output_file(f, "--json", overwrite=True) == f


def test_directory_given_as_file_and_missing_parent_chain(tmp_path):
    with pytest.raises(OutputPathError, match="is a directory"):
        check_output_file(tmp_path, "--plot")
    # a missing parent chain under a writable directory is fine (created on write)
    assert check_output_file(tmp_path / "a" / "b" / "f.png", "--plot")
    blocker = tmp_path / "blocker"
    blocker.write_text("x")
    with pytest.raises(OutputPathError, match="is not a directory"):
        check_output_dir(blocker / "sub", "--out")
    with pytest.raises(OutputPathError, match="exists and is not a directory"):
        check_output_dir(blocker, "--out")


@pytest.mark.skipif(os.geteuid() == 0, reason="root can write read-only directories")
def test_read_only_directory_refused(tmp_path):  # pragma: no cover - CI runs as root
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o500)
    with pytest.raises(OutputPathError, match="not writable"):
        check_output_dir(ro / "x", "--out")


def test_etc_passwd_is_refused_as_existing_file():
    with pytest.raises(OutputPathError, match="--out='/etc/passwd'"):
        check_output_dir("/etc/passwd", "--out")


def test_write_falls_back_and_names_both_paths(tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("ALIGNENV_FALLBACK_DIR", str(tmp_path / "fb"))
    blocker = tmp_path / "blocker"
    blocker.write_text("x")
    target = blocker / "report.json"  # its parent is a file: mkdir fails with an OSError
    written = write_or_fallback(target, lambda p: p.write_text("data"))
    assert written.parent == tmp_path / "fb" and written.read_text() == "data"
    err = capsys.readouterr().err
    assert str(target) in err and str(written) in err
