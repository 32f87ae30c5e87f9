#!/usr/bin/env python3
"""Validation error against wall time of a training run, from its JSON report (or history.jsonl).

    .venv/bin/python tools/plot_training.py models/manipulator.json [--out curve.png]

Plots the per-interval and self-loop MAE of the position coordinates on the held-out validation
trajectories (the model-selection set) against the training wall time, with the phase changes
(Adam -> L-BFGS) marked.
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402


def load_history(path: Path) -> tuple[str, list[dict]]:
    if path.suffix == ".jsonl":
        return path.parent.name, [json.loads(line) for line in path.read_text().splitlines() if line.strip()]
    report = json.loads(path.read_text())
    return report.get("system", path.stem), report["history"]


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("report", type=Path)
    parser.add_argument("--out", type=Path, help="PNG to write (default: beside the report)")
    args = parser.parse_args()
    system, history = load_history(args.report)
    minutes = [h["elapsed_s"] / 60.0 for h in history]
    positions = len(history[0]["per_interval_mae"]) // 2
    names = ["alpha", "beta"] if positions == 2 else ["position"]
    fig, ax = plt.subplots(figsize=(7, 4))
    for i, name in enumerate(names):
        ax.semilogy(minutes, [h["per_interval_mae"][i] for h in history], label=f"per-interval MAE {name}")
        ax.semilogy(minutes, [h["self_loop_mae"][i] for h in history], "--", label=f"self-loop MAE {name}")
    for prev, cur, m in zip(history, history[1:], minutes[1:]):
        if prev["phase"] == "adam" and cur["phase"] != "adam":
            ax.axvline(m, color="grey", lw=0.8)
            ax.text(m, ax.get_ylim()[1], " L-BFGS", va="top", fontsize=8, color="grey")
    ax.set_xlabel("training wall time [min]")
    ax.set_ylabel("MAE on validation trajectories")
    ax.set_title(f"{system}: validation error against wall time")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    out = args.out or args.report.with_name(args.report.stem + "_validation.png")
    fig.tight_layout()
    fig.savefig(out, dpi=120)
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
