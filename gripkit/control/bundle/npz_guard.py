"""What a weights archive declares, checked before numpy reads a byte of its arrays.

numpy allocates an array from the shape in its .npy header and a zip member's inflated size is whatever its
header says, so a 2 MB file could make `np.load` ask for gigabytes (2 GB measured) before the bundle's
checks saw it. Here every member's declared size and its .npy header (shape × item size) are compared with
what a bundle can need; only then does `load_weights` read the arrays.
"""

from __future__ import annotations

import math
import zipfile
from pathlib import Path

import numpy as np

from gripkit.errors import ConfigError, one_line

MAX_ENCODER_BYTES = 512 * 2**20
"""The ONNX encoder: a ResNet-152 exported in float32 is about 240 MB; twice that is the most accepted."""
MAX_ARRAY_BYTES = 4 * 2**20
"""Any other array: the largest is L_q at the largest embedding (128×128 float64, 128 kB) or the model card."""
_HEADER_BYTES = 64 * 1024
"""Room for a .npy header beside its data (numpy's own header limit is 10 kB)."""
NPY_MAGIC = b"\x93NUMPY"


def check_archive(path: Path, where: str) -> None:
    """Refuse (`ConfigError`) a single .npy, or an archive one of whose members declares more than its cap."""
    with open(path, "rb") as handle:
        if handle.read(len(NPY_MAGIC)) == NPY_MAGIC:
            raise ConfigError(f"{where} is a single .npy array, not a .npz weights bundle")
    try:
        archive = zipfile.ZipFile(path)
    except (OSError, zipfile.BadZipFile, ValueError) as exc:
        raise ConfigError(f"{where} is not a readable .npz archive ({one_line(exc)})") from None
    with archive:
        for info in archive.infolist():
            name = info.filename.removesuffix(".npy")
            cap = MAX_ENCODER_BYTES if name == "encoder_onnx" else MAX_ARRAY_BYTES
            if info.file_size > cap + _HEADER_BYTES:
                raise ConfigError(
                    f"{where}: array '{name}' declares {info.file_size} bytes unpacked, more than the "
                    f"{_mib(cap)} it may hold (not read)"
                )
            declared = _declared_bytes(archive, info, name, where)
            if declared > cap:
                raise ConfigError(
                    f"{where}: array '{name}' declares {declared} bytes in its .npy header, more than the "
                    f"{_mib(cap)} it may hold (not read)"
                )


def _declared_bytes(archive: zipfile.ZipFile, info: zipfile.ZipInfo, name: str, where: str) -> int:
    """Shape × item size from a member's .npy header (read alone); 0 for a member that is not .npy."""
    try:
        with archive.open(info) as member:
            if member.read(len(NPY_MAGIC)) != NPY_MAGIC:
                return 0  # not an array: load_weights refuses it by name
            version = tuple(member.read(2))
            if version == (1, 0):
                shape, _, dtype = np.lib.format.read_array_header_1_0(member)
            elif version == (2, 0):
                shape, _, dtype = np.lib.format.read_array_header_2_0(member)
            else:
                raise ConfigError(f"{where}: array '{name}' is in .npy format version {version}, not 1.0 or 2.0")
    except ConfigError:
        raise
    except Exception as exc:  # noqa: BLE001 - zip, zlib and the header parser raise unrelated types
        raise ConfigError(f"{where}: array '{name}' cannot be read ({one_line(exc)})") from None
    return math.prod(shape) * max(dtype.itemsize, 1)


def _mib(size: int) -> str:
    return f"{size // 2**20} MiB"
