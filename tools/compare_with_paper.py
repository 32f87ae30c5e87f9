#!/usr/bin/env python3
"""Side-by-side table of a manipulator-regulation run against the paper's numbers.

    .venv/bin/python tools/compare_with_paper.py ADAPTIVE_DIR FIXED_DIR

Each DIR holds the metrics.json that `pinnpid-sim --out DIR` wrote for manipulator-regulation
(with --controller adaptive and fixed). The paper's numbers are from REFERENCE.md section 2.
"""
from __future__ import annotations

import json
import sys
from pathlib import Path

PAPER = {
    "adaptive": {"settling": (5.43, 11.26), "floor": "~1e-2"},
    "fixed": {"settling": (38.39, 36.18), "floor": "-"},
}


def load(directory: str) -> dict:
    path = Path(directory) / "metrics.json"
    if not path.exists():
        raise FileNotFoundError(f"{path} not found (run pinnpid-sim --out {directory} first)")
    metrics = json.loads(path.read_text())
    if metrics.get("scenario") != "manipulator-regulation":
        raise ValueError(f"{path}: scenario {metrics.get('scenario')!r}, expected 'manipulator-regulation'")
    return metrics


def fmt(value: float | None, digits: int = 3) -> str:
    return "not settled" if value is None else f"{value:.{digits}g}"


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    if len(args) != 2:
        print(__doc__, file=sys.stderr)
        return 2
    try:
        runs = {"adaptive": load(args[0]), "fixed": load(args[1])}
    except (OSError, ValueError) as error:
        print(f"compare_with_paper: {error}", file=sys.stderr)
        return 2
    print("\nmanipulator-regulation: x0 = [-2, 1.5, 0, 0] to the upright equilibrium, 40 s, CVODE plant\n")
    print(f"{'controller':<10} {'quantity':<34} {'paper':>14} {'this project':>14}")
    for name, metrics in runs.items():
        alpha, beta = metrics["coordinates"][0], metrics["coordinates"][1]
        paper = PAPER[name]
        rows = [
            ("2 % settling time alpha [s]", f"{paper['settling'][0]:g}", fmt(alpha["settling_time_s"][0])),
            ("2 % settling time beta [s]", f"{paper['settling'][1]:g}", fmt(beta["settling_time_s"][0])),
            ("error floor alpha / beta [rad]", paper["floor"],
             f"{fmt(alpha['steady_state_error'][0], 2)} / {fmt(beta['steady_state_error'][0], 2)}"),
            ("IAE alpha / beta [rad s]", "-", f"{fmt(alpha['iae'])} / {fmt(beta['iae'])}"),
            ("compute per step median / p99 [ms]", "-",
             f"{metrics['compute_us']['median'] / 1e3:.3g} / {metrics['compute_us']['p99'] / 1e3:.3g}"),
        ]
        for quantity, theirs, ours in rows:
            print(f"{name:<10} {quantity:<34} {theirs:>14} {ours:>14}")
    print("\n(the fixed PID settles faster here than in the paper: see the README, 'Closed-loop experiments')")
    return 0


if __name__ == "__main__":
    sys.exit(main())
