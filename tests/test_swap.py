"""files/swap.py: the place holds the old folder or the whole new one, whatever stops a swap."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from gripkit.files.swap import replaced_path, restore_replaced, swap_into_place


def folder(path: Path, text: str) -> Path:
    path.mkdir()
    (path / "data.txt").write_text(text)
    return path


def test_a_new_folder_takes_an_empty_place_and_replaces_an_old_one(tmp_path: Path) -> None:
    out = tmp_path / "out"
    swap_into_place(folder(tmp_path / "new1", "first"), out)
    assert (out / "data.txt").read_text() == "first"
    swap_into_place(folder(tmp_path / "new2", "second"), out)
    assert (out / "data.txt").read_text() == "second"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]  # nothing aside, nothing staged


def test_a_failed_rename_puts_the_old_folder_back(tmp_path: Path) -> None:
    out = folder(tmp_path / "out", "weeks of work")
    with pytest.raises(OSError):
        swap_into_place(tmp_path / "never-written", out)
    assert (out / "data.txt").read_text() == "weeks of work"
    assert not replaced_path(out).exists()


def test_a_swap_killed_between_its_renames_is_undone_by_the_next_run(tmp_path: Path) -> None:
    out = folder(tmp_path / "out", "weeks of work")
    os.replace(out, replaced_path(out))  # what a kill -9 after the first rename leaves
    assert not out.exists()
    assert restore_replaced(out) is True
    assert (out / "data.txt").read_text() == "weeks of work"
    assert restore_replaced(out) is False  # nothing aside: nothing to do


def test_a_swap_never_deletes_an_old_folder_a_stopped_swap_left_aside(tmp_path: Path) -> None:
    """Its caller did not put it back first (`restore_replaced`): refused, and both folders stay."""
    out = tmp_path / "out"
    folder(replaced_path(out), "weeks of work")
    with pytest.raises(FileExistsError, match="waits aside"):
        swap_into_place(folder(tmp_path / "new", "new"), out)
    assert (replaced_path(out) / "data.txt").read_text() == "weeks of work"
    assert (tmp_path / "new" / "data.txt").read_text() == "new" and not out.exists()


def test_an_old_folder_aside_is_never_restored_over_a_new_one(tmp_path: Path) -> None:
    """The kill came after both renames: the new folder is in place and the aside one is only a leftover."""
    out = folder(tmp_path / "out", "new")
    folder(replaced_path(out), "old")
    assert restore_replaced(out) is False
    assert (out / "data.txt").read_text() == "new"
    swap_into_place(folder(tmp_path / "newer", "newer"), out)  # the next swap clears the leftover
    assert (out / "data.txt").read_text() == "newer" and not replaced_path(out).exists()


def test_a_restore_that_fails_is_one_line_naming_what_it_was_doing(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                                                   capsys: pytest.CaptureFixture[str]) -> None:
    """The old output cannot be put back (a read-only folder, say): the command that met it says so in one line,
    exit 2 or 1, and the old output stays aside, untouched."""
    from gripkit.cli import main
    from gripkit.files import swap

    out = tmp_path / "ds"
    folder(replaced_path(out), "weeks of work")

    def refused(src: object, dst: object) -> None:
        raise PermissionError(13, "Permission denied")

    monkeypatch.setattr(swap.os, "replace", refused)
    (tmp_path / "src").mkdir()
    for args in (["dataset", "import-letac", str(tmp_path / "src"), "--out", str(out)],
                 ["train", str(tmp_path / "src"), "--out", str(out)]):
        with pytest.raises(SystemExit) as stopped:
            main(args)
        err = capsys.readouterr().err
        assert stopped.value.code != 0 and len(err.strip().splitlines()) == 1, err
        assert "cannot put back" in err and "Permission denied" in err and "Traceback" not in err, err
    assert (replaced_path(out) / "data.txt").read_text() == "weeks of work" and not out.exists()
