"""Which training settings generalise: each configuration trained over a few seeds (each seed another split by
trial and other initial weights), judged on its held-out trials against the better naive baseline.

    .venv/bin/python benches/train_table.py letac --kind single --seeds 0,1,2 \\
        "defaults:" "px64:image_px=64" "diff:input=difference,image_px=64"

A configuration is NAME:key=value,... over `TrainConfig`'s settings (the same names as config.toml). Each run
is the trainer's own (`gripkit.train.trainer.train`), with the checkpoint in a temporary folder; one JSON line
per run goes to --jsonl, and the table (medians over seeds, the range in brackets) to stdout, in markdown.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from gripkit.train.metrics import verdict
from gripkit.train.settings import TrainConfig, declared
from gripkit.train.trainer import train


def parse(spec: str) -> tuple[str, dict]:
    name, _, rest = spec.partition(":")
    kinds = {spec.name: spec.kind for spec in declared()}
    values = {}
    for item in filter(None, rest.split(",")):
        key, _, text = item.partition("=")
        kind = kinds[key]
        values[key] = (text == "true") if kind is bool else kind(text)
    return name, values


def one(datasets: list[Path], values: dict, seed: int) -> dict:
    config = TrainConfig(**{**values, "seed": seed})
    with tempfile.TemporaryDirectory() as tmp:
        started = time.perf_counter()
        run = train(datasets, config, checkpoints=Path(tmp) / "checkpoints", log=lambda record: None)
        seconds = time.perf_counter() - started
    judged = verdict(run.metrics)
    return {
        "seed": seed, "model_mm": judged.overall.model_mm, "baseline_mm": judged.overall.baseline_mm,
        "ratio": judged.overall.ratio, "not_better": [j.scope for j in judged.materials if j.model_mm >= j.baseline_mm],
        "materials": {j.scope: round(j.ratio, 3) for j in judged.materials}, "epochs": len(run.history),
        "exported_epoch": run.exported_epoch, "seconds": seconds,
        "s_per_epoch": statistics.median(r.seconds for r in run.history),
        "curve": [round(r.val_error_mm, 4) for r in run.history],
    }


def cell(values: list[float], fmt: str = "{:.3f}") -> str:
    if len(values) == 1:
        return fmt.format(values[0])
    return f"{fmt.format(statistics.median(values))} [{fmt.format(min(values))}–{fmt.format(max(values))}]"


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("data", nargs="+", type=Path, help="Datasets, then configurations NAME:key=value,...")
    parser.add_argument("--seeds", default="0,1,2")
    parser.add_argument("--jsonl", type=Path, default=Path("train_table.jsonl"))
    parser.add_argument("--set", default="", help="key=value,... applied to every configuration")
    args = parser.parse_intermixed_args()
    datasets = [p for p in args.data if ":" not in str(p)]
    specs = [str(p) for p in args.data if ":" in str(p)]
    common = parse(f"common:{args.set}")[1]
    seeds = [int(s) for s in args.seeds.split(",")]
    print(f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores; data {', '.join(map(str, datasets))}; "
          f"seeds {seeds}; common {common}\n")
    print("| configuration | model MAE mm | better baseline mm | model / better | materials not better | "
          "exported epoch | s/epoch |")
    print("|---|---|---|---|---|---|---|")
    for spec in specs:
        name, values = parse(spec)
        runs = []
        for seed in seeds:
            result = one(datasets, {**common, **values}, seed)
            result.update(configuration=name, settings={**common, **values})
            with open(args.jsonl, "a", encoding="utf-8") as handle:
                handle.write(json.dumps(result) + "\n")
            runs.append(result)
        columns = [
            cell([r["model_mm"] for r in runs]), cell([r["baseline_mm"] for r in runs]),
            cell([r["ratio"] for r in runs], "{:.2f}"), cell([len(r["not_better"]) for r in runs], "{:.0f}"),
            cell([r["exported_epoch"] for r in runs], "{:.0f}"), cell([r["s_per_epoch"] for r in runs], "{:.2f}"),
        ]
        print(f"| {name} | " + " | ".join(columns) + " |", flush=True)


if __name__ == "__main__":
    main()
