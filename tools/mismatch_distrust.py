#!/usr/bin/env python3
"""The estimator's model distrust on the mismatch experiment's models (docs/mismatch.md).

    PYTHONPATH=build/python .venv/bin/python tools/mismatch_distrust.py [--share 0.5]
        [--out results/mismatch] [--plants manipulator,dc-motor,two-tank]

For every directory that tools/mismatch_experiment.py left under --out (its cached models), the
adaptive controller with the `offset-free` preset closes the loop on the real plant as in the
experiment's tables (`closed_loop`: deterministic, 100 iterations per step), without and with
`model_distrust=SHARE` (StateEstimatorSettings::model_distrust_share), and prints per model the
IAE and input total variation of both and their ratio. Nothing is cached or written.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from tqdm import tqdm

sys.path.insert(0, str(Path(__file__).resolve().parent))
import mismatch_experiment as experiment  # noqa: E402  (the tool beside this one)


def compare(case: experiment.Mismatch, models: list[Path], share: float) -> list[str]:
    """Markdown rows: model, IAE and input TV without and with the distrust, and the IAE ratio."""
    rows = []
    for model in tqdm(models, desc=f"{case.plant} {models[0].parent.parent.name}", leave=False):
        metrics = [experiment.loop_metrics(experiment.closed_loop(
            case, "adaptive", model=str(model), plant_parameters=case.real_parameters(), preset="offset-free",
            model_distrust=s)) for s in (0.0, share)]
        (iae, tv), (iae_d, tv_d) = ((m["iae"], m["input_total_variation"]) for m in metrics)
        rows.append(f"| {model.stem} | {iae:.3g} | {tv:.3g} | {iae_d:.3g} | {tv_d:.3g} | {iae_d / iae:.2f} |")
    return rows


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--share", type=float, default=0.5, help="model_distrust_share (default 0.5)")
    parser.add_argument("--out", type=Path, default=Path("results/mismatch"), help="the experiment's --out")
    parser.add_argument("--plants", default=",".join(experiment.DEFAULT_PLANTS))
    args = parser.parse_args(argv)
    if not 0.0 < args.share < 1.0:
        parser.error("--share must lie in (0, 1)")
    found = False
    for plant in args.plants.split(","):
        case = experiment.MISMATCH[plant]
        for run in sorted((args.out / plant).glob("*/models")):
            models = sorted(run.glob("*.pinn"))
            if not models:
                continue
            found = True
            print(f"\n{plant}, {run.parent.name} (offset-free; IAE / input TV, without and with "
                  f"model_distrust={args.share})\n")
            print("| model | IAE | input TV | IAE, distrust | input TV, distrust | IAE ratio |")
            print("| --- | --- | --- | --- | --- | --- |")
            print("\n".join(compare(case, models, args.share)), flush=True)
    if not found:
        print(f"no cached models under {args.out}: run tools/mismatch_experiment.py first", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
