"""Small hostile files are refused by what they declare, before their cost is paid: a weights archive whose
arrays declare gigabytes, a PNG declaring 20000×20000 pixels, symbolic links out of a dataset folder."""

from __future__ import annotations

import io
import os
import shutil
import struct
import subprocess
import sys
import zipfile
import zlib
from pathlib import Path

import numpy as np
import pytest

from gripkit.control.bundle.weights import load_weights
from gripkit.dataset import load_png, open_dataset
from gripkit.dataset.pack import pack_dataset
from gripkit.dataset.png_check import png_problem
from gripkit.errors import ConfigError, DataError
from tests.test_validate import PNG, pristine, problems, root  # noqa: F401 - fixtures

DEMO = Path(__file__).resolve().parents[1] / "gripkit" / "control" / "bundle" / "demo" / "single.npz"


def _bundle_with(path: Path, name: str, write) -> Path:
    """The shipped single-agent bundle with one member replaced by what `write(member)` writes."""
    source = np.load(DEMO, allow_pickle=False)
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as archive:
        for member in source.files:
            with archive.open(f"{member}.npy", "w", force_zip64=True) as out:
                if member == name:
                    write(out)
                else:
                    buffer = io.BytesIO()
                    np.save(buffer, source[member])
                    out.write(buffer.getvalue())
    return path


def _npy_header(shape: tuple[int, ...]) -> bytes:
    header = io.BytesIO()
    np.lib.format.write_array_header_1_0(header, {"descr": "<f8", "fortran_order": False, "shape": shape})
    return header.getvalue()


def test_an_npy_header_declaring_gigabytes_is_refused_before_numpy_allocates(tmp_path: Path) -> None:
    path = _bundle_with(tmp_path / "w.npz", "A_f", lambda out: out.write(_npy_header((2**28,)) + bytes(4096)))
    with pytest.raises(ConfigError, match=r"array 'A_f' declares 2147483648 bytes in its \.npy header, more than "
                                          r"the 4 MiB it may hold \(not read\)"):
        load_weights(path)


def test_a_member_inflating_past_its_cap_is_refused_before_it_is_inflated(tmp_path: Path) -> None:
    def write(out) -> None:
        out.write(_npy_header((2**20,)))
        for _ in range(8):
            out.write(bytes(2**20))  # 8 MiB of zeros: a few kB deflated

    path = _bundle_with(tmp_path / "w.npz", "L_q", write)
    assert path.stat().st_size < DEMO.stat().st_size + 50_000  # the zeros add a few kB
    with pytest.raises(ConfigError, match=r"array 'L_q' declares \d+ bytes unpacked, more than the 4 MiB"):
        load_weights(path)


def test_a_single_npy_is_refused_without_reading_it(tmp_path: Path) -> None:
    path = tmp_path / "w.npz"
    path.write_bytes(_npy_header((2**30,)))
    with pytest.raises(ConfigError, match="is a single .npy array, not a .npz weights bundle"):
        load_weights(path)


def test_the_shipped_bundles_pass_the_guard() -> None:
    assert load_weights(DEMO).kind == "single"


# ---- PNG ------------------------------------------------------------------------------------------------


def _chunk(kind: bytes, body: bytes) -> bytes:
    return struct.pack(">I", len(body)) + kind + body + struct.pack(">I", zlib.crc32(kind + body))


def _png(width: int, height: int, rows: int | None = None) -> bytes:
    """An RGB PNG of black rows (all `height`, or only `rows` of them: short data)."""
    deflate, row = zlib.compressobj(1), bytes(1 + 3 * width)
    body = b"".join([deflate.compress(row) for _ in range(height if rows is None else rows)] + [deflate.flush()])
    header = struct.pack(">IIBBBBB", width, height, 8, 2, 0, 0, 0)
    return b"\x89PNG\r\n\x1a\n" + _chunk(b"IHDR", header) + _chunk(b"IDAT", body) + _chunk(b"IEND", b"")


def test_a_png_declaring_20000_by_20000_is_refused_by_its_header(tmp_path: Path) -> None:
    path = tmp_path / "big.png"
    path.write_bytes(_png(20000, 20000, rows=1))
    with pytest.raises(DataError, match=r"PNG declares 20000x20000 pixels, more than the 1280x960 any tactile"):
        load_png(path)


def test_frames_up_to_the_cap_still_decode(tmp_path: Path) -> None:
    path = tmp_path / "ok.png"
    path.write_bytes(_png(1280, 960))
    assert load_png(path).shape == (960, 1280, 3)
    assert png_problem(_png(320, 240)) is None
    short = png_problem(_png(320, 240, rows=100))
    assert short == "damaged PNG (image data holds 96100 bytes, its header needs 230640)"


def test_validate_refuses_a_real_20000_square_png_in_bounded_memory(root: Path) -> None:  # noqa: F811
    (root / PNG).write_bytes(_png(20000, 20000))  # 5 MB on disk, 1.2 GB decoded
    code = (
        "import sys\n"
        "from gripkit.dataset.validate import validate_dataset\n"
        "print(*validate_dataset(sys.argv[1]), sep='\\n')\n"
        # VmHWM, not ru_maxrss: Linux carries the forking parent's peak into ru_maxrss across exec
        "print(next(int(l.split()[1]) for l in open('/proc/self/status') if l.startswith('VmHWM')) // 1024)\n"
    )
    result = subprocess.run([sys.executable, "-c", code, str(root)], capture_output=True, text=True, timeout=120)
    *found, peak_mb = result.stdout.splitlines()
    assert found == [f"{PNG}: PNG declares 20000x20000 pixels, more than the 1280x960 any tactile frame has "
                     "(not decoded)"], result.stderr
    assert int(peak_mb) < 400, f"peak {peak_mb} MB"  # 2.4 GB before the header check


# ---- symbolic links -------------------------------------------------------------------------------------


@pytest.fixture
def outside(tmp_path: Path) -> Path:
    secret = tmp_path / "elsewhere"
    secret.mkdir()
    return secret


def test_a_frame_linked_outside_the_dataset_is_a_problem_and_is_not_packed(root: Path, outside: Path) -> None:  # noqa: F811
    target = outside / "frame.png"
    target.write_bytes((root / PNG).read_bytes())  # a valid image: only the link is wrong
    (root / PNG).unlink()
    os.symlink(target, root / PNG)
    assert problems(root) == [f"{PNG}: symbolic link to {target}, outside the dataset folder (not followed)"]
    with pytest.raises(DataError, match="symbolic link to .* outside the dataset folder"):
        pack_dataset(root, outside / "ds.h5")
    assert sorted(p.name for p in outside.iterdir()) == ["frame.png"]
    with pytest.raises(DataError, match=r"is a symbolic link to .*, outside the dataset folder .*; not followed"):
        open_dataset(root)  # what training, replay and `dataset info` read through


def test_a_folder_linked_outside_is_named_and_not_walked(root: Path, outside: Path) -> None:  # noqa: F811
    os.symlink(outside, root / "trial_009")
    (outside / "trial.json").write_text("{}")
    assert problems(root) == ["trial_009: symbolic link to " f"{outside}, outside the dataset folder (not followed)"]


def test_a_link_that_stays_inside_the_dataset_is_left_to_the_other_checks(root: Path) -> None:  # noqa: F811
    """A frame that is a link to another file of the dataset (here its dataset.json, not an image) is not refused
    as a link: it is judged as the file it names, exactly as a copy of that file would be."""
    frame = root / PNG
    frame.unlink()
    os.symlink(os.path.relpath(root / "dataset.json", frame.parent), frame)
    through_the_link = problems(root)
    assert all("symbolic link" not in p for p in through_the_link)
    assert any(p.startswith(PNG) for p in through_the_link), through_the_link  # not an image: the PNG check says so
    assert open_dataset(root).meta["format"] == "gripkit-slippage"
    frame.unlink()
    shutil.copyfile(root / "dataset.json", frame)
    assert problems(root) == through_the_link
