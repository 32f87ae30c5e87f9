#!/usr/bin/env python3
"""How the adaptive controller's bars move with the sensor noise's realisation (docs/results.md).

    PYTHONPATH=build/python .venv/bin/python tools/seed_spread.py --scenario two-tank-levels
        [--seeds 1-8] [--window 50] [--deterministic 100] [--set KEY=VALUE ...]

For each seed it runs the adaptive controller (the `offset-free` preset with the --set keys, as
tools/control_bars.py takes them; deterministic, N iterations per step), the paper's fixed PID
and the grid-tuned fixed PID on the same noise, and prints, over the last WINDOW seconds of the
run (the last segment's end) and the controlled coordinates:
  - the adaptive controller's IAE over the tuned PID's (the IAE bar);
  - the mean |e| of each controller (e = reference - true state);
  - the adaptive controller's mean e, and the mean of its estimate's error (estimate - true
    state): an offset the estimate does not see shows as e and the estimate's error of opposite
    signs and about equal size.
The last line gives how many seeds meet the IAE bar and the means over the seeds.
"""
from __future__ import annotations

import argparse
import statistics
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

sys.path.insert(0, str(Path(__file__).resolve().parent))
from control_bars import parse_settings, pinnpid  # noqa: E402  (the tool beside this one; it checks the import)


@dataclass(frozen=True)
class SeedRow:
    seed: int
    iae_ratio: float        # adaptive IAE / tuned PID IAE
    adaptive_error: float   # mean |e| over the window
    fixed_error: float
    tuned_error: float
    signed_error: float     # the adaptive controller's mean e
    estimate_error: float   # the adaptive controller's mean (estimate - x)


def window_mean(run: dict[str, Any], values: np.ndarray, seconds: float) -> float:
    """Mean of `values` (rows x states) over the run's last `seconds` and its controlled coordinates."""
    t = np.asarray(run["t"])
    controlled = [c["index"] for c in run["metrics"]["coordinates"]]
    rows = (t >= t[-1] - seconds - 1e-9) & np.isfinite(values[:, controlled]).all(axis=1)
    return float(np.mean(values[np.ix_(rows, controlled)]))


def error(run: dict[str, Any]) -> np.ndarray:
    return np.asarray(run["reference"]) - np.asarray(run["x"])


def iae(run: dict[str, Any]) -> float:
    return sum(c["iae"] for c in run["metrics"]["coordinates"])


def seed_row(scenario: str, seed: int, window: float, iterations: int, options: dict[str, Any]) -> SeedRow:
    adaptive = pinnpid.run_scenario(scenario, "adaptive", seed=seed, deterministic=True,
                                    max_iterations=iterations, **options)
    fixed = pinnpid.run_scenario(scenario, "fixed", seed=seed)
    tuned = pinnpid.run_scenario(scenario, "tuned", seed=seed)
    estimate_error = np.asarray(adaptive["estimate"]) - np.asarray(adaptive["x"])
    return SeedRow(seed, iae(adaptive) / iae(tuned),
                   window_mean(adaptive, np.abs(error(adaptive)), window),
                   window_mean(fixed, np.abs(error(fixed)), window),
                   window_mean(tuned, np.abs(error(tuned)), window),
                   window_mean(adaptive, error(adaptive), window),
                   window_mean(adaptive, estimate_error, window))


def parse_seeds(text: str) -> list[int]:
    first, _, last = text.partition("-")
    return list(range(int(first), int(last or first) + 1))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--scenario", required=True, choices=pinnpid.scenario_names())
    parser.add_argument("--seeds", default="1-8", help="FIRST-LAST (default 1-8)")
    parser.add_argument("--window", type=float, default=50.0, help="seconds at the run's end (default 50)")
    parser.add_argument("--deterministic", type=int, default=100, metavar="N",
                        help="iterations per step of the adaptive controller (default 100)")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                        help="run_scenario keys for the adaptive controller")
    args = parser.parse_args(argv)
    options = parse_settings(args.set)
    rows = [seed_row(args.scenario, seed, args.window, args.deterministic, options)
            for seed in tqdm(parse_seeds(args.seeds), desc=args.scenario, leave=False)]
    print(f"{args.scenario}, settings {options or 'defaults'}, last {args.window:g} s")
    print("| seed | IAE / tuned | mean abs e | fixed | tuned | mean e | mean estimate - x |")
    print("| --- | --- | --- | --- | --- | --- | --- |")
    for r in rows:
        print(f"| {r.seed} | {r.iae_ratio:.3f} | {r.adaptive_error:.3g} | {r.fixed_error:.3g} | {r.tuned_error:.3g} "
              f"| {r.signed_error:+.3g} | {r.estimate_error:+.3g} |")
    met = sum(r.iae_ratio <= 1.0 for r in rows)
    print(f"IAE bar met on {met} of {len(rows)} seeds ({min(r.iae_ratio for r in rows):.3f}-"
          f"{max(r.iae_ratio for r in rows):.3f}); mean abs e over the seeds: adaptive "
          f"{statistics.fmean(r.adaptive_error for r in rows):.3g}, fixed {statistics.fmean(r.fixed_error for r in rows):.3g}, "
          f"tuned {statistics.fmean(r.tuned_error for r in rows):.3g}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
