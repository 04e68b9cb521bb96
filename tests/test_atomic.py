"""gripkit.files.atomic on real files: the new bytes appear whole or not at all, an existing file is replaced only when
asked, a failure is one line naming the file, and nothing temporary is left behind."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from gripkit.errors import DataError, UsageError
from gripkit.files.atomic import atomic_path, is_temporary, temporary_path, write_bytes, write_text


def test_writes_bytes_and_text_and_leaves_only_the_file(tmp_path: Path) -> None:
    assert write_bytes(tmp_path / "a.bin", b"\x00\x01") == tmp_path / "a.bin"
    write_text(tmp_path / "b.txt", "grip ü\n")
    assert (tmp_path / "a.bin").read_bytes() == b"\x00\x01"
    assert (tmp_path / "b.txt").read_bytes() == "grip ü\n".encode()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.bin", "b.txt"]


def test_an_existing_file_is_refused_unless_overwrite_is_asked(tmp_path: Path) -> None:
    path = tmp_path / "weights.npz"
    path.write_bytes(b"weeks of work")
    with pytest.raises(DataError) as refused:
        write_bytes(path, b"new")
    assert str(refused.value) == f"cannot write {path}: it already exists (not replaced)"
    assert path.read_bytes() == b"weeks of work" and sorted(p.name for p in tmp_path.iterdir()) == ["weights.npz"]
    write_bytes(path, b"new", overwrite=True)
    assert path.read_bytes() == b"new"


def test_a_dangling_symlink_counts_as_existing(tmp_path: Path) -> None:
    (tmp_path / "link").symlink_to(tmp_path / "nowhere")
    with pytest.raises(DataError, match="already exists"):
        write_text(tmp_path / "link", "x")
    assert not (tmp_path / "nowhere").exists()


def test_a_failed_write_is_one_line_of_the_callers_error_and_leaves_nothing(tmp_path: Path) -> None:
    (tmp_path / "folder").mkdir()
    with pytest.raises(UsageError) as caught:
        write_text(tmp_path / "folder", "x", overwrite=True, error=UsageError)
    assert str(caught.value) == f"cannot write {tmp_path / 'folder'}: Is a directory"
    with pytest.raises(DataError) as missing:
        write_text(tmp_path / "no" / "file", "x")
    assert str(missing.value) == f"cannot write {tmp_path / 'no' / 'file'}: No such file or directory"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["folder"]


@pytest.mark.skipif(not Path("/dev/full").exists(), reason="needs /dev/full")
def test_a_full_disk_keeps_the_old_file(tmp_path: Path) -> None:
    path = tmp_path / "dataset.json"
    path.write_text("old")
    with pytest.raises(DataError, match=f"cannot write {path}: No space left on device"), \
            atomic_path(path, overwrite=True) as tmp:
        tmp.write_text("half")
        with open("/dev/full", "wb") as full:
            full.write(b"x" * 65536)
            full.flush()
    assert path.read_text() == "old" and sorted(p.name for p in tmp_path.iterdir()) == ["dataset.json"]


def test_a_stop_inside_the_body_removes_the_temporary_file_and_keeps_the_old_one(tmp_path: Path) -> None:
    path = tmp_path / "pack.h5"
    path.write_text("old")
    with pytest.raises(KeyboardInterrupt), atomic_path(path, overwrite=True) as tmp:
        tmp.write_text("half")
        raise KeyboardInterrupt
    assert path.read_text() == "old" and sorted(p.name for p in tmp_path.iterdir()) == ["pack.h5"]


def test_a_file_that_appears_meanwhile_is_not_replaced(tmp_path: Path) -> None:
    path = tmp_path / "rm.hdf5"
    with pytest.raises(DataError, match="already exists"), atomic_path(path) as tmp:
        tmp.write_text("ours")
        path.write_text("another writer's")  # created while ours was being written
    assert path.read_text() == "another writer's" and sorted(p.name for p in tmp_path.iterdir()) == ["rm.hdf5"]


def test_a_killed_writers_leftover_is_recognised_and_replaced(tmp_path: Path) -> None:
    path = tmp_path / "trial.json"
    leftover = temporary_path(path)
    assert leftover == tmp_path / ".trial.json.tmp" and is_temporary(leftover.name)
    assert not is_temporary("trial.json") and not is_temporary(".sub_1.partial") and not is_temporary("a.tmp")
    leftover.write_text("half of a killed write")
    write_text(path, "{}\n")
    assert path.read_text() == "{}\n" and not leftover.exists()


def test_the_new_file_has_the_umask_mode_of_a_plain_write(tmp_path: Path) -> None:
    write_text(tmp_path / "ours", "x")
    (tmp_path / "plain").write_text("x")
    assert os.stat(tmp_path / "ours").st_mode == os.stat(tmp_path / "plain").st_mode
