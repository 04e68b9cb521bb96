"""The restricted reader of pickled label dicts: numpy's number constructors only, nothing else resolved."""

from __future__ import annotations

import collections
import pickle

import numpy as np
import pytest

from gripkit.collect.letac.pickle_safe import loads_labels
from gripkit.errors import DataError


@pytest.mark.parametrize("protocol", range(pickle.HIGHEST_PROTOCOL + 1))
def test_a_dict_of_numbers_in_every_protocol(protocol: int) -> None:
    labels = np.array({1: np.float32(18.151), "2": np.float64(18.5), 3: 17, 4: None}, dtype=object)
    read = loads_labels(pickle.dumps(labels, protocol=protocol), "x")
    assert read == {1: pytest.approx(18.151, abs=1e-6), 2: 18.5, 3: 17.0, 4: None}


def test_numpy_1_module_names_are_read() -> None:
    """The authors saved their files with numpy 1, whose pickles name numpy.core.multiarray."""
    data = pickle.dumps(np.array({1: np.float32(9.5)}, dtype=object), protocol=2)
    assert b"numpy._core.multiarray\n" in data  # protocol 2 spells globals as text lines
    old = data.replace(b"numpy._core.multiarray\n", b"numpy.core.multiarray\n")
    assert loads_labels(old, "x") == {1: 9.5}


@pytest.mark.parametrize(
    ("payload", "name"),
    [
        (b"cbuiltins\neval\n(V__import__('os').system('true')\ntR.", "builtins.eval"),
        (b"csubprocess\ncall\n((Vtrue\nltR.", "subprocess.call"),
        (pickle.dumps(collections.OrderedDict({1: 2.0}), protocol=2), "collections.OrderedDict"),
        (b"cnumpy\nload\n(Vx.npy\ntR.", "numpy.load"),
    ],
)
def test_every_other_name_is_refused(payload: bytes, name: str) -> None:
    with pytest.raises(DataError, match=f"x: pickle refused: it would call {name} "):
        loads_labels(payload, "x")


def test_a_persistent_reference_is_refused() -> None:
    with pytest.raises(DataError, match="it refers to an external object"):
        loads_labels(b"Pabc\n.", "x")


@pytest.mark.parametrize(
    ("value", "message"),
    [
        ([1.0, 2.0], "holds a list, not a dict of trial labels"),
        ({True: 9.5}, "key True is not a trial number"),
        ({1: True}, "trial 1: bool True is not an opening in mm"),
        ({1: [9.5]}, "trial 1: list"),
        ({1: float("inf")}, "trial 1: inf is not an opening in mm"),
    ],
)
def test_only_trial_numbers_to_openings(value: object, message: str) -> None:
    with pytest.raises(DataError, match=message.replace("[", r"\[")):
        loads_labels(pickle.dumps(value), "x")
