"""The weights bundle: round trip, and every way a weights file is refused (one line naming file and array)."""

from __future__ import annotations

import dataclasses
import io
import json
import zipfile
from pathlib import Path

import numpy as np
import onnx
import pytest
from onnx import TensorProto, external_data_helper, helper, numpy_helper

from gripkit.control.bundle.checks import check_agent_order, check_bundle
from gripkit.control.bundle.contents import PAPER_CONSTANTS
from gripkit.control.bundle.demo_encoder import demo_encoder_onnx
from gripkit.control.bundle.demo_weights import init_weights
from gripkit.control.bundle.weights import load_weights, save_weights
from gripkit.errors import ConfigError


@pytest.fixture(scope="module")
def valid_arrays(tmp_path_factory) -> dict[str, dict[str, np.ndarray]]:
    """The raw arrays of a valid file of each kind, as written by save_weights."""
    out = {}
    for kind in ("single", "two-agent"):
        path = save_weights(tmp_path_factory.mktemp(kind) / "w.npz", init_weights(kind))
        with np.load(path, allow_pickle=False) as archive:
            out[kind] = {name: archive[name] for name in archive.files}
    return out


def write(path: Path, arrays: dict[str, np.ndarray]) -> Path:
    with open(path, "wb") as handle:
        np.savez(handle, **arrays)
    return path


def refused(path: Path, *fragments: str) -> str:
    with pytest.raises(ConfigError) as info:
        load_weights(path)
    message = str(info.value)
    assert "\n" not in message
    assert str(path) in message
    for fragment in fragments:
        assert fragment in message, message
    return message


@pytest.mark.parametrize("kind", ["single", "two-agent"])
def test_round_trip_keeps_every_value(tmp_path: Path, kind: str) -> None:
    bundle = init_weights(kind, seed=3)
    loaded = load_weights(save_weights(tmp_path / "w.npz", bundle))
    assert (loaded.kind, loaded.agents, loaded.embedding_size, loaded.horizon) == (
        kind,
        2 if kind == "two-agent" else 1,
        PAPER_CONSTANTS["M"],
        PAPER_CONSTANTS["N"],
    )
    for name in ("dt", "Q_v", "Q_a", "P", "eps", "alpha", "a_max", "v_max", "p_min", "p_max"):
        assert getattr(loaded, name) == getattr(bundle, name)
    for name in ("A_f", "L_q", "C_f", "L_qc"):
        if getattr(bundle, name) is None:
            assert getattr(loaded, name) is None
        else:
            assert np.array_equal(getattr(loaded, name), getattr(bundle, name))
    assert loaded.encoder_onnx == bundle.encoder_onnx
    assert loaded.model_card == bundle.model_card
    assert (loaded.image_size, loaded.norm_mean, loaded.norm_std) == ((224, 224), (0.0,), (0.2,))
    assert str(tmp_path / "w.npz") in loaded.source


def test_paper_constants_in_the_initial_bundle() -> None:
    b = init_weights("two-agent")
    assert (b.P, b.Q_v, b.Q_a, b.eps, b.dt, b.horizon, b.embedding_size) == (5.0, 200.0, 1.0, 1e-4, 0.1, 15, 20)
    assert b.model_card["agent_order"] == ["agent 1", "agent 2"]
    assert "not a trained one" in b.model_card["notes"]
    assert init_weights("two-agent", seed=1).encoder_onnx != b.encoder_onnx  # the seed matters


def test_missing_and_unreadable_files(tmp_path: Path) -> None:
    refused(tmp_path / "missing.npz", "does not exist")
    refused(tmp_path, "is a folder, not a .npz file")
    (tmp_path / "text.npz").write_text("not a zip")
    refused(tmp_path / "text.npz", "not a readable .npz")
    np.save(tmp_path / "one.npy", np.zeros(3))
    refused(tmp_path / "one.npy", "single .npy array")


def test_wrong_kind(tmp_path: Path, valid_arrays) -> None:
    arrays = dict(valid_arrays["single"], kind=np.array("three-agent"))
    refused(write(tmp_path / "w.npz", arrays), "'kind'", "three-agent")
    arrays = dict(valid_arrays["single"], kind=np.array(2))
    refused(write(tmp_path / "w.npz", arrays), "'kind'", "string")


@pytest.mark.parametrize("name", ["L_q", "dt", "encoder_onnx", "model_card"])
def test_missing_required_array(tmp_path: Path, valid_arrays, name: str) -> None:
    arrays = {k: v for k, v in valid_arrays["single"].items() if k != name}
    refused(write(tmp_path / "w.npz", arrays), f"'{name}'", "missing")


@pytest.mark.parametrize("name", ["C_f", "L_qc", "alpha"])
def test_kind_specific_arrays(tmp_path: Path, valid_arrays, name: str) -> None:
    arrays = {k: v for k, v in valid_arrays["two-agent"].items() if k != name}
    refused(write(tmp_path / "two.npz", arrays), f"'{name}'", "two-agent")
    arrays = dict(valid_arrays["single"], **{name: valid_arrays["two-agent"][name]})
    refused(write(tmp_path / "single.npz", arrays), f"'{name}'", "kind is 'single'")


def test_unknown_array_name(tmp_path: Path, valid_arrays) -> None:
    arrays = dict(valid_arrays["single"], Qv=np.array(200.0))
    refused(write(tmp_path / "w.npz", arrays), "unknown array 'Qv'")


@pytest.mark.parametrize(
    ("name", "value", "fragment"),
    [
        ("A_f", np.zeros((20, 1)), "shape"),
        ("L_q", np.zeros((20, 19)), "shape (20, 19), expected (20, 20)"),
        ("dt", np.array([0.1]), "expected ()"),
        ("horizon", np.array(15.0), "integer"),
        ("encoder_onnx", np.zeros(10, np.float32), "uint8"),
        ("image_size", np.array([224]), "2 integers"),
        ("norm_std", np.array([0.2, 0.2]), "scalar or 3 values"),
        ("A_f", np.array(["x"] * 20), "real numbers"),
    ],
)
def test_wrong_shape_or_dtype(tmp_path: Path, valid_arrays, name: str, value: np.ndarray, fragment: str) -> None:
    arrays = dict(valid_arrays["single"], **{name: value})
    refused(write(tmp_path / "w.npz", arrays), f"'{name}'", fragment)


@pytest.mark.parametrize("name", ["A_f", "L_q", "C_f", "L_qc", "alpha", "dt"])
def test_nan_or_inf_is_refused(tmp_path: Path, valid_arrays, name: str) -> None:
    arrays = dict(valid_arrays["two-agent"])
    value = arrays[name].astype(float).copy()
    value.flat[0] = np.nan if name != "dt" else np.inf
    arrays[name] = value
    refused(write(tmp_path / "w.npz", arrays), f"'{name}'")


@pytest.mark.parametrize(
    ("name", "value"),
    [("dt", 0.0), ("Q_v", -200.0), ("Q_a", 0.0), ("P", -5.0), ("eps", -1e-4), ("horizon", 0), ("v_max", -1.0)],
)
def test_constants_must_be_positive(tmp_path: Path, valid_arrays, name: str, value: float) -> None:
    arrays = dict(valid_arrays["single"], **{name: np.array(value)})
    refused(write(tmp_path / "w.npz", arrays), f"'{name}'", "expected > 0")


@pytest.mark.parametrize(
    ("name", "value", "fragment"),
    [
        ("horizon", np.array(101), "at most 100"),
        ("horizon", np.array(2**63, dtype=np.uint64), "at most 100"),
        ("image_size", np.array([224, 100000]), "1..4096"),
    ],
)
def test_sizes_beyond_what_the_runtime_is_built_for_are_refused(
    tmp_path: Path, valid_arrays, name: str, value: np.ndarray, fragment: str
) -> None:
    """A wrong horizon or image size would otherwise hang or exhaust memory building the MPC or the encoder."""
    arrays = dict(valid_arrays["single"], **{name: value})
    if name == "image_size":
        card = dict(json.loads(str(arrays["model_card"])), image_size=value.tolist())
        arrays["model_card"] = np.array(json.dumps(card))
    refused(write(tmp_path / "w.npz", arrays), f"'{name}'", fragment)
    big = dataclasses.replace(init_weights("single"), A_f=np.zeros(129), L_q=np.zeros((129, 129)))
    with pytest.raises(ConfigError, match="M=129 entries, expected at most 128"):
        check_bundle(big)


def test_a_cost_so_large_it_overflows_is_refused(tmp_path: Path, valid_arrays) -> None:
    arrays = dict(valid_arrays["two-agent"], L_q=np.full((20, 20), 1e200))
    refused(write(tmp_path / "w.npz", arrays), "'L_q'", "overflows")


def test_opening_bounds_must_leave_an_opening(tmp_path: Path, valid_arrays) -> None:
    arrays = dict(valid_arrays["single"], p_min=np.array(50.0), p_max=np.array(40.0))
    refused(write(tmp_path / "w.npz", arrays), "'p_min'", "'p_max'")
    arrays = dict(valid_arrays["single"], p_min=np.array(-1.0))
    refused(write(tmp_path / "w2.npz", arrays), "'p_min'", ">= 0")


def test_indefinite_joint_cost_is_refused(tmp_path: Path, valid_arrays) -> None:
    arrays = dict(valid_arrays["two-agent"], L_qc=3 * valid_arrays["two-agent"]["L_q"], alpha=np.array(0.5))
    message = refused(write(tmp_path / "w.npz", arrays), "'alpha'", "indefinite")
    assert "Q0 − α·Qc" in message
    arrays = dict(valid_arrays["two-agent"], alpha=np.array(-1.5))  # |alpha| > 1 breaks the Q_v block too
    refused(write(tmp_path / "w2.npz", arrays), "'alpha'", "Q0 + α·Qc")
    arrays = dict(valid_arrays["two-agent"], alpha=np.array(1.0), L_qc=valid_arrays["two-agent"]["L_q"])
    load_weights(write(tmp_path / "w3.npz", arrays))  # α = 1 with Qc = Q0 is PSD, on the boundary


def test_pickled_object_array_is_refused(tmp_path: Path, valid_arrays) -> None:
    arrays = dict(valid_arrays["single"], A_f=np.array([{"payload": 1}] * 20, dtype=object))
    path = tmp_path / "w.npz"
    with open(path, "wb") as handle:
        np.savez(handle, **arrays)  # np.savez pickles object arrays; loading must not unpickle
    refused(path, "'A_f'", "pickle is refused")


def write_members(path: Path, arrays: dict[str, np.ndarray], raw: dict[str, bytes]) -> Path:
    """An archive holding `arrays` as .npy members, with some members replaced by (or added as) raw bytes."""
    with zipfile.ZipFile(path, "w") as archive:
        for name, value in arrays.items():
            if name not in raw and f"{name}.npy" not in raw:
                buffer = io.BytesIO()
                np.save(buffer, value)
                archive.writestr(f"{name}.npy", buffer.getvalue())
        for member, data in raw.items():
            archive.writestr(member, data)
    return path


def test_damaged_or_foreign_members_are_refused(tmp_path: Path, valid_arrays) -> None:
    arrays = valid_arrays["single"]
    buffer = io.BytesIO()
    np.save(buffer, arrays["L_q"])
    good = buffer.getvalue()
    cases = {
        "truncated": ({"L_q.npy": good[: len(good) // 2]}, "'L_q' cannot be read", "EOF"),
        "broken header": ({"L_q.npy": good[:10] + b"garbage" + good[17:]}, "'L_q' cannot be read"),
        "not .npy": ({"L_q": b"hello"}, "member 'L_q' is not a .npy array"),
    }
    for label, (raw, *fragments) in cases.items():
        message = refused(write_members(tmp_path / f"{label}.npz", arrays, raw), *fragments)
        assert "pickle" not in message, label


def test_embedding_size_must_match_the_encoder(tmp_path: Path, valid_arrays) -> None:
    encoder = np.frombuffer(demo_encoder_onnx(19), dtype=np.uint8)
    arrays = dict(valid_arrays["single"], encoder_onnx=encoder)
    refused(write(tmp_path / "w.npz", arrays), "'encoder_onnx'", "size 19", "M=20")


def tiny_encoder(height: int | str, width: int | str, size: int = 20, *, dtype: int = TensorProto.FLOAT) -> bytes:
    """A valid ONNX encoder (B, 3, height, width) → (B, size): global average pool, then a linear map."""
    weights = np.zeros((3, size), np.float32)
    graph = helper.make_graph(
        [
            helper.make_node("GlobalAveragePool", ["image"], ["pooled"]),
            helper.make_node("Flatten", ["pooled"], ["flat"], axis=1),
            helper.make_node("MatMul", ["flat", "w"], ["embedding"]),
        ],
        "tiny",
        [helper.make_tensor_value_info("image", dtype, ["batch", 3, height, width])],
        [helper.make_tensor_value_info("embedding", TensorProto.FLOAT, ["batch", size])],
        initializer=[numpy_helper.from_array(weights, "w")],
    )
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)])
    model.ir_version = 8
    return model.SerializeToString()


def test_encoder_input_must_be_what_the_bundle_feeds(tmp_path: Path, valid_arrays) -> None:
    """The runtime feeds float32 images of the bundle's image_size: a model made for another size or type
    is refused on load, not on the first frame."""
    def with_encoder(model: bytes) -> dict[str, np.ndarray]:
        return dict(valid_arrays["single"], encoder_onnx=np.frombuffer(model, dtype=np.uint8))

    refused(write(tmp_path / "size.npz", with_encoder(tiny_encoder(200, 200))), "'encoder_onnx'", "200x200", "224x224")
    refused(write(tmp_path / "width.npz", with_encoder(tiny_encoder("h", 160))), "anyx160", "224x224")
    refused(write(tmp_path / "type.npz", with_encoder(tiny_encoder(224, 224, dtype=TensorProto.DOUBLE))), "DOUBLE")
    loaded = load_weights(write(tmp_path / "free.npz", with_encoder(tiny_encoder("h", "w"))))  # any size: fine
    assert loaded.image_size == (224, 224)


def test_an_encoder_with_external_data_is_refused(tmp_path: Path, valid_arrays, monkeypatch) -> None:
    """Weights read from a file in whatever folder gripkit runs in are not the weights in the bundle."""
    monkeypatch.chdir(tmp_path)
    (tmp_path / "encoder.bin").write_bytes(bytes(240))  # present: onnx's checker and onnxruntime would read it
    model = onnx.load_model_from_string(tiny_encoder(224, 224))
    tensor = model.graph.initializer[0]
    external_data_helper.set_external_data(tensor, location="encoder.bin", offset=0, length=240)
    tensor.ClearField("raw_data")
    tensor.data_location = TensorProto.EXTERNAL
    arrays = dict(valid_arrays["single"], encoder_onnx=np.frombuffer(model.SerializeToString(), dtype=np.uint8))
    refused(write(tmp_path / "w.npz", arrays), "'encoder_onnx'", "tensor 'w'", "external data file")


def test_invalid_onnx_is_refused(tmp_path: Path, valid_arrays) -> None:
    arrays = dict(valid_arrays["single"], encoder_onnx=np.frombuffer(b"not an onnx model", dtype=np.uint8))
    refused(write(tmp_path / "w.npz", arrays), "'encoder_onnx'", "not a valid ONNX model")


@pytest.mark.parametrize(
    ("change", "fragment"),
    [
        (lambda card: card.pop("training_data_hash"), "lacks 'training_data_hash'"),
        (lambda card: card.update(agent_order=["left"]), "agent_order"),
        (lambda card: card.update(sensor_serials=["A1B2-C3D4"]), "sensor_serials"),
        (lambda card: card.update(sensor_serials=["A1B2-C3D4", "A1B2-C3D4"]), "distinct serial"),
        (lambda card: card.update(image_size=[320, 240]), "image_size"),
        (lambda card: card.update(image_size=224), "image_size"),
        (lambda card: card.update(normalisation={"mean": 0.0, "std": {"r": 0.2}}), "normalisation"),
        (lambda card: card.update(normalisation=[0.0, 0.2]), "normalisation"),
        (lambda card: card.update(normalisation={"mean": [0.485], "std": [0.229]}), "normalisation"),
    ],
)
def test_model_card_is_checked(tmp_path: Path, valid_arrays, change, fragment: str) -> None:
    card = json.loads(str(valid_arrays["two-agent"]["model_card"]))
    change(card)
    arrays = dict(valid_arrays["two-agent"], model_card=np.array(json.dumps(card)))
    refused(write(tmp_path / "w.npz", arrays), "'model_card'", fragment)
    arrays = dict(valid_arrays["two-agent"], model_card=np.array("{not json"))
    refused(write(tmp_path / "bad.npz", arrays), "'model_card'", "not valid JSON")


def test_serials_may_be_listed(tmp_path: Path) -> None:
    bundle = init_weights("two-agent")
    card = dict(bundle.model_card, sensor_serials=["AB12-CD34", "EF56-GH78"])
    loaded = load_weights(save_weights(tmp_path / "w.npz", dataclasses.replace(bundle, model_card=card)))
    assert loaded.model_card["sensor_serials"] == ["AB12-CD34", "EF56-GH78"]


def test_save_refuses_an_invalid_bundle(tmp_path: Path) -> None:
    bundle = dataclasses.replace(init_weights("single"), Q_v=-1.0)
    with pytest.raises(ConfigError, match="'Q_v'"):
        save_weights(tmp_path / "w.npz", bundle)
    assert not (tmp_path / "w.npz").exists()
    with pytest.raises(ConfigError, match="'A_f'"):
        check_bundle(dataclasses.replace(init_weights("single"), A_f=np.full(20, np.nan)))
    with pytest.raises(ConfigError, match="kind"):
        init_weights("three-agent")


def test_the_agent_order_of_two_agent_weights_is_checked_against_the_rig_sensors() -> None:
    two = init_weights("two-agent")
    trained = dataclasses.replace(two, model_card={**two.model_card, "sensor_serials": ["GS-A", "GS-B"]})
    assert check_agent_order(trained, ["GS-A", "GS-B"]) is None
    assert check_agent_order(two, ["GS-B", "GS-A"]) is None, "weights that name no sensors: nothing to check"
    with pytest.raises(ConfigError, match="agent 1 = sensor GS-A and agent 2 = GS-B, but the rig has agent 1 = GS-B"):
        check_agent_order(trained, ["GS-B", "GS-A"])
    warning = check_agent_order(trained, ["GS-C", "GS-D"])
    assert warning is not None and "trained with sensors GS-A, GS-B; this rig has GS-C, GS-D" in warning
