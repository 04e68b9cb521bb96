"""Dataset writer throughput: sustained image pairs/s to disk, and how long `add_pair` holds up its caller.

Frames are 320x240 RGB with tactile-like content (teal gel, a 7x9 marker grid moved by a contact, three-light
shading, sensor noise), different every frame. Two runs on a temporary dataset beside /tmp:
- flat out: trials of 4 sub-trials x 25 pairs as fast as the writer takes them (PNG, fsync, commit, index);
- at the rig's pace (2 sensors x 25 fps = 25 pairs/s): the caller's stall per `add_pair`.

    .venv/bin/python benches/bench_writer.py [--seconds 4]
"""

from __future__ import annotations

import argparse
import os
import resource
import shutil
import statistics
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import cv2
import numpy as np

from gripkit.dataset import DatasetWriter, FrameRecord, encode_png
from gripkit.dataset.protocol import load_protocol, sub_trial_active_agent

RIG_PAIRS_PER_S = 25.0
TARGET_PAIRS_PER_S = 200.0
W, H = 320, 240
RIG = {
    "simulated": True,
    "safe_state": "hold",
    "agents": [
        {"agent": a, "gripper": {"name": f"g{a}", "model": "2F-85", "serial": f"B{a}"},
         "sensor": {"serial": f"S{a}", "frame_size": [W, H]}}
        for a in (1, 2)
    ],
}


def tactile_frames(count: int, seed: int) -> list[np.ndarray]:
    """Frames that compress like real Mini frames: smooth gel, dark markers, a moving contact, noise."""
    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[0:H, 0:W].astype(np.float32)
    vignette = 1.0 - 0.35 * (((xx - W / 2) / W) ** 2 + ((yy - H / 2) / H) ** 2)
    base = np.stack([72 * vignette, 105 * vignette, 112 * vignette], axis=-1) * rng.uniform(0.9, 1.1, 3)
    frames = []
    for k in range(count):
        cx, cy, depth = W / 2 + 40 * np.sin(k / 7), H / 2 + 25 * np.cos(k / 5), 0.5 + 0.5 * np.sin(k / 3) ** 2
        height = depth * np.exp(-((xx - cx) ** 2 + (yy - cy) ** 2) / (2 * 45.0**2))
        gy, gx = np.gradient(height)
        shading = np.stack([900 * gx, 900 * (-0.5 * gx + 0.87 * gy), -900 * gy], axis=-1) + 40 * height[..., None]
        image = base + shading
        image = np.clip(image, 0, 255).astype(np.uint8)
        pull = 12 * height  # markers dilate away from the contact centre
        for row in range(7):
            for col in range(9):
                mx, my = 25 + 33 * col, 19 + 33 * row
                shift = pull[my, mx]
                centre = (round(mx + shift * np.sign(mx - cx)), round(my + shift * np.sign(my - cy)))
                cv2.circle(image, centre, 8, (35, 45, 40), -1, lineType=cv2.LINE_AA)
        noisy = image + rng.normal(0, 5, image.shape)
        frames.append(np.clip(noisy, 0, 255).astype(np.uint8))
    return frames


def record(index: int, openings: tuple[float, float], t: float) -> FrameRecord:
    return FrameRecord(
        index=index, sensor_timestamps_s=(t, t), sensor_counters=(index, index), commanded_opening_mm=openings,
        measured_opening_mm=openings, velocity_mm_s=(0.0, 1.0), object=("contact_closing", "moving"),
        fault=(0, 0), current_ma=(100.0, 90.0), slip=(False, False),
    )


def run(root: Path, frames: list[list[np.ndarray]], seconds: float, pace_pairs_per_s: float | None) -> dict:
    protocol = load_protocol()
    writer = DatasetWriter.create(root, rig=RIG, protocol=protocol)
    stalls: list[float] = []
    pairs = 0
    start = time.perf_counter()
    rss_start = None
    while time.perf_counter() - start < seconds:
        trial = writer.begin_trial(
            material="wood", sim_object="wood_block", seed=1, nominal_initial_width_mm=18.4,
            nominal_slip_opening_mm=19.6, initial_width_mm=18.4, slip_opening_mm=19.6,
            first_active_agent=writer.next_first_active_agent,
        )
        for agent in (1, 2):
            trial.write_reference(agent, frames[agent - 1][0])
        for index in range(1, protocol.sub_trials + 1):
            active = sub_trial_active_agent(trial.meta["first_active_agent"], index)
            sub = trial.begin_sub_trial(index, active, 19.6)
            for frame in range(protocol.pairs_per_sub_trial):
                if pace_pairs_per_s is not None:
                    due = start + pairs / pace_pairs_per_s
                    time.sleep(max(0.0, due - time.perf_counter()))
                opening = 18.4 + 1.2 * frame / (protocol.pairs_per_sub_trial - 1)
                openings = (opening, 18.4) if active == 1 else (18.4, opening)
                k = (pairs * 7) % len(frames[0])
                t0 = time.perf_counter()
                sub.add_pair((frames[0][k], frames[1][k]), record(frame, openings, t0))
                stalls.append(time.perf_counter() - t0)
                pairs += 1
            sub.commit()
        trial.finish("complete")
        if rss_start is None:
            rss_start = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    elapsed = time.perf_counter() - start
    pngs = [p.stat().st_size for p in root.rglob("*.png")]
    return {
        "pairs": pairs,
        "pairs_per_s": pairs / elapsed,
        "stall_median_ms": statistics.median(stalls) * 1e3,
        "stall_p99_ms": float(np.percentile(stalls, 99)) * 1e3,
        "kb_per_image": sum(pngs) / len(pngs) / 1e3,
        "rss_growth_mb": (resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - (rss_start or 0)) / 1e3,
    }


def encoder_ceiling(frames: list[list[np.ndarray]], seconds: float = 1.5) -> float:
    """Pairs/s that the PNG encoder alone reaches on two threads now: the most the writer could do."""
    with ThreadPoolExecutor(max_workers=2) as pool:
        start, pairs = time.perf_counter(), 0
        while time.perf_counter() - start < seconds:
            list(pool.map(encode_png, [frames[k % 2][pairs % len(frames[0])] for k in range(40)]))
            pairs += 20
        return pairs / (time.perf_counter() - start)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=4.0, help="duration of the flat-out run")
    args = parser.parse_args()
    frames = [tactile_frames(48, seed=1), tactile_frames(48, seed=2)]
    folder = Path(tempfile.mkdtemp(prefix="gripkit-bench-"))
    try:
        ceiling = encoder_ceiling(frames)
        flat = run(folder / "flat", frames, args.seconds, None)
        paced = run(folder / "paced", frames, 2.0, RIG_PAIRS_PER_S)
    finally:
        shutil.rmtree(folder)
    print(f"writer, {W}x{H} RGB tactile-like pairs, lossless PNG, fsynced, 4 x 25 pairs per trial")
    print(
        f"  sustained: {flat['pairs_per_s']:.0f} pairs/s over {flat['pairs']} pairs "
        f"(target >= {TARGET_PAIRS_PER_S:.0f}; the rig needs 2 x 25 fps = {RIG_PAIRS_PER_S:.0f} pairs/s: "
        f"{flat['pairs_per_s'] / RIG_PAIRS_PER_S:.1f}x headroom)"
    )
    print(
        f"  PNG encoder alone on 2 threads, measured beside it: {ceiling:.0f} pairs/s "
        f"(the writer reaches {flat['pairs_per_s'] / ceiling:.0%} of it; load average {os.getloadavg()[0]:.1f} "
        f"on {os.cpu_count()} cores)"
    )
    print(
        f"  add_pair stall flat out (queue full, back-pressure): median {flat['stall_median_ms']:.3f} ms, "
        f"p99 {flat['stall_p99_ms']:.3f} ms"
    )
    print(
        f"  add_pair stall at the rig's 25 pairs/s: median {paced['stall_median_ms']:.3f} ms, "
        f"p99 {paced['stall_p99_ms']:.3f} ms ({paced['pairs']} pairs)"
    )
    print(
        f"  {flat['kb_per_image']:.0f} kB per PNG (raw {W * H * 3 / 1e3:.0f} kB); "
        f"peak RSS growth after the first trial {flat['rss_growth_mb']:.1f} MB"
    )


if __name__ == "__main__":
    main()
