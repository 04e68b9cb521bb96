"""Exports of a recorded dataset into the formats other training stacks read; the dataset is read through the
one reader, and each export is written beside its final place and renamed there only when complete.

    formats    the formats' names
    episodes   the sub-trials as episodes: the signals both formats carry, in the rig's terms
    staging    the output folder or file: refused if it exists (unless forced), written atomically
    written    what an export wrote
    robomimic  robomimic's HDF5 layout (h5py)
    lerobot    a LeRobotDataset v3.0, written with LeRobot's own dataset API (the `export` extra)
"""
