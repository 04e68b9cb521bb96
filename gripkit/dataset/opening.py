"""Opening a dataset for reading, whichever form it has: a folder (`reader`) or an `.h5` pack of one (`packed`)."""

from __future__ import annotations

from pathlib import Path

from gripkit.dataset.links import first_link_leaving
from gripkit.dataset.packed import open_pack
from gripkit.dataset.reader import Dataset, read_dataset_meta
from gripkit.errors import DataError


def open_dataset(root: Path) -> Dataset:
    """Open a dataset folder, or an `.h5` pack of one (`gripkit.dataset.packed`), for reading; a missing
    folder or one that is not a dataset is a `DataError`."""
    root = Path(root)
    if root.is_file() and root.suffix in (".h5", ".hdf5"):
        return open_pack(root)
    if not root.is_dir():
        raise DataError(f"{root}: no such dataset folder or pack")
    leaving = first_link_leaving(root)  # pack, train, replay and info read through the reader: none follows one
    if leaving is not None:
        raise DataError(f"{leaving}; not followed (run the dataset's validation)",
                        settings=("the dataset's validation",))
    return Dataset(root, read_dataset_meta(root))
