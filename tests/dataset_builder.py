"""Builds datasets through the real writer for the dataset, validator, packer and CLI tests.

Run as a script (`python tests/dataset_builder.py DIR [--resume]`) it writes trials forever, printing one
line per pair written, so a test can kill it with SIGKILL at a chosen moment.
"""

from __future__ import annotations

import json
import sys
from collections.abc import Callable
from pathlib import Path

import numpy as np

from gripkit.dataset import DatasetWriter, FrameRecord, SubTrialWriter, TrialWriter
from gripkit.dataset.labels import FramePhase, SlipSource, frame_slips
from gripkit.dataset.protocol import Protocol, load_protocol, sub_trial_active_agent

FRAME_H, FRAME_W = 48, 64

RIG = {
    "simulated": True,
    "safe_state": "hold",
    "agents": [
        {
            "agent": 1,
            "gripper": {"name": "gripper1", "model": "2F-85", "serial": "SIM-G1", "limits": {}},
            "sensor": {"serial": "SIM-S1", "frame_size": [FRAME_W, FRAME_H]},
        },
        {
            "agent": 2,
            "gripper": {"name": "gripper2", "model": "2F-85", "serial": "SIM-G2", "limits": {}},
            "sensor": {"serial": "SIM-S2", "frame_size": [FRAME_W, FRAME_H]},
        },
    ],
}

BUILTIN = load_protocol()


def small_protocol(folder: Path, pairs: int = 5) -> Protocol:
    """The built-in routine with fewer pairs per sub-trial, written as a protocol file of its own."""
    text = Path(BUILTIN.source).read_text().replace("pairs_per_sub_trial = 25", f"pairs_per_sub_trial = {pairs}")
    path = folder / "small.toml"
    path.write_text(text)
    return load_protocol(path)


def image(rng: np.random.Generator, agent: int, frame: int) -> np.ndarray:
    """A small textured frame (gradient, a marker grid, a moving blob, noise): different every frame, and a
    sensor's view as the frame check reads one (`collect.frame_check`: the markers hold the view in place)."""
    yy, xx = np.mgrid[0:FRAME_H, 0:FRAME_W]
    blob = 60 * np.exp(-((xx - 10 - frame) ** 2 + (yy - 20 - agent) ** 2) / 40.0)
    markers = ((xx % 8 < 3) & (yy % 8 < 3))[..., None] * -50.0
    base = np.stack([70 + xx, 100 + yy, 110 + blob], axis=-1) + markers
    return np.clip(base + rng.normal(0, 4, base.shape), 0, 255).astype(np.uint8)


def record(
    index: int,
    openings_mm: tuple[float, float],
    *,
    active: int,
    material: str,
    slip_opening_mm: float,
    t0: float = 0.0,
    phase: FramePhase | None = None,
) -> FrameRecord:
    """A frame record whose slip labels follow the layout's rule (an opening step, or `phase`)."""
    phase = phase or (FramePhase.CLOSE if material == "empty" else FramePhase.OPEN)
    return FrameRecord(
        index=index,
        sensor_timestamps_s=(t0 + index * 0.04, t0 + index * 0.04 + 0.001),
        sensor_counters=(index, index),
        commanded_opening_mm=openings_mm,
        measured_opening_mm=openings_mm,
        velocity_mm_s=(0.0, 0.0),
        object=("contact_closing", "contact_closing"),
        fault=(0, 0),
        current_ma=(120.0, 118.0),
        slip=tuple(frame_slips(a, active, phase) for a in (1, 2)),
        phase=phase,
    )


def begin(writer: DatasetWriter, material: str = "wood", seed: int = 1) -> TrialWriter:
    nominal = {"wood": (18.4, 19.6), "foam": (21.5, 23.6), "empty": (40.0, 30.0)}[material]
    return writer.begin_trial(
        material=material,
        sim_object=f"{material}_block" if material != "empty" else "empty",
        seed=seed,
        nominal_initial_width_mm=nominal[0],
        nominal_slip_opening_mm=nominal[1],
        initial_width_mm=nominal[0] + 0.3,
        slip_opening_mm=nominal[1] - 0.1,
        first_active_agent=writer.next_first_active_agent,
    )


def write_sub_trial(
    trial: TrialWriter,
    index: int,
    rng: np.random.Generator,
    *,
    pairs: int | None = None,
    on_pair: Callable[[str], None] | None = None,
) -> SubTrialWriter:
    """Begin sub-trial `index` with the routine's active agent and fill it; return it (not yet committed)."""
    active = sub_trial_active_agent(trial.meta["first_active_agent"], index)
    sub = trial.begin_sub_trial(index, active, trial.meta["slip_opening_mm"])
    fill_sub_trial(trial, sub, rng, pairs=pairs, on_pair=on_pair)
    return sub


def fill_sub_trial(
    trial: TrialWriter,
    sub: SubTrialWriter,
    rng: np.random.Generator,
    *,
    pairs: int | None = None,
    on_pair: Callable[[str], None] | None = None,
) -> None:
    """Add the pairs of a sub-trial the way the routine does: the active gripper opens step by step."""
    meta = trial.meta
    steps = trial.dataset.protocol.pairs_per_sub_trial
    initial, slip = meta["initial_width_mm"], meta["slip_opening_mm"]
    for frame, opening in enumerate(np.linspace(initial, slip, steps)[: steps if pairs is None else pairs]):
        openings = [initial, initial]
        openings[sub.active_agent - 1] = float(opening)
        sub.add_pair(
            (image(rng, 1, frame), image(rng, 2, frame)),
            record(frame, (openings[0], openings[1]), active=sub.active_agent, material=meta["material"],
                   slip_opening_mm=slip, t0=sub.index * 10.0),
        )
        if on_pair is not None:
            on_pair(f"{trial.name} {sub.index} {frame}")


MM_PER_COUNT = (85.0 / 227, 85.0 / 227)


def commit_sub_trial(trial: TrialWriter, sub: SubTrialWriter) -> Path:
    """Commit: the writer labels the sub-trial from its widest opening step (the slippage opening)."""
    return sub.commit(mm_per_count=MM_PER_COUNT, source=SlipSource.ROUTINE)


def write_trial(
    writer: DatasetWriter, material: str = "wood", seed: int = 1, on_pair: Callable[[str], None] | None = None
) -> str:
    """One complete trial through the writer: references, every sub-trial, committed labels."""
    rng = np.random.default_rng(seed)
    trial = begin(writer, material, seed)
    for agent in (1, 2):
        trial.write_reference(agent, image(rng, agent, 0))
    for index in range(1, writer.protocol.sub_trials + 1):
        commit_sub_trial(trial, write_sub_trial(trial, index, rng, on_pair=on_pair))
    trial.finish("complete")
    return trial.name


FORMAT_3_KEYS = ("target_margin_counts", "mm_per_count", "slip_opening_source")


def downgrade_to_v2(root: Path) -> None:
    """Rewrite a format-3 dataset's JSON as format 2 wrote it: S as every frame's target, no phases, no margin,
    slip flags from the slippage opening (a gripkit dataset of opening steps only)."""
    meta = json.loads((root / "dataset.json").read_text())
    meta["version"] = 2
    (root / "dataset.json").write_text(json.dumps(meta))
    for path in root.glob("trial_*/sub_*/frames.json"):
        frames = json.loads(path.read_text())
        empty = frames.get("target_rule") == "empty_displacement"
        slip = None if frames["labels_mm"] is None else frames["labels_mm"][str(frames["active_agent"])]
        for key in FORMAT_3_KEYS:
            frames.pop(key, None)
        if frames["status"] == "complete" and not empty:
            frames["target_rule"] = "slippage_opening"
        for frame in frames["frames"]:
            frame.pop("phase", None)
            if "target_mm" in frame and slip is not None:
                frame["target_mm"] = [slip, slip]
            openings = frame["measured_opening_mm"]
            frame["slip"] = [a == frames["active_agent"] and slip is not None and openings[a - 1] >= slip - 0.05
                             for a in (1, 2)]
        path.write_text(json.dumps(frames))


def downgrade_to_v1(root: Path) -> None:
    """Rewrite a format-3 dataset's JSON as format 1 wrote it: each gripper's own last opening as its label
    (also for `empty` and interrupted sub-trials), no target rule and no per-frame targets."""
    downgrade_to_v2(root)
    meta = json.loads((root / "dataset.json").read_text())
    meta["version"] = 1
    (root / "dataset.json").write_text(json.dumps(meta))
    for path in root.glob("trial_*/sub_*/frames.json"):
        frames = json.loads(path.read_text())
        last = frames["frames"][-1]["measured_opening_mm"] if frames["frames"] else None
        frames["labels_mm"] = None if last is None else {str(a): round(v, 2) for a, v in enumerate(last, start=1)}
        for key in ("target_rule", "empty_target_displacement_mm"):
            frames.pop(key, None)
        for frame in frames["frames"]:
            frame.pop("target_mm", None)
        path.write_text(json.dumps(frames))


def _write_forever(root: Path, resume: bool) -> None:
    protocol = small_protocol(root.parent, pairs=25)
    open_writer = DatasetWriter.resume if resume else DatasetWriter.create
    writer = open_writer(root, rig=RIG, protocol=protocol)
    while True:
        write_trial(writer, "wood", seed=writer.next_trial_number, on_pair=lambda line: print(line, flush=True))


if __name__ == "__main__":
    _write_forever(Path(sys.argv[1]), resume="--resume" in sys.argv[2:])
