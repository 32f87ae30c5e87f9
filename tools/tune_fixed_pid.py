#!/usr/bin/env python3
"""The fixed-PID baseline a practitioner would tune: a grid search of fixed gains on the plant.

    .venv/bin/python tools/tune_fixed_pid.py [--scenario NAME ...] [--check]

For each tuning scenario it runs the fixed PID (the adaptive controller's own PID law with its
gains frozen: trapezoidal integral of the measured error, backward-difference derivative,
conditional anti-windup, the input box) on the CVODE plant for every point of the grid below
and prints the best gains by IAE (summed over the controlled coordinates). Those are committed
as `tuned_gains` in `cpp/src/scenarios/scenario.cpp` (controller `tuned` of pinnpid-sim);
`--check` recomputes the grid and exits 1 if a committed vector is no longer its best point.

The grid (the gains of the paper's fixed PID lie on it): the manipulator uses one (Kp, Ki, Kd)
on both joints, as a practitioner tuning one loop type would; the MSD has one loop. Each
scenario is tuned on itself, with its own sensor noise and seed: the most favourable fixed-PID
baseline, not a tuning that has to generalise. msd-servo's gains serve the other MSD scenarios
(their fixed PID runs the same servo task).
"""
from __future__ import annotations

import argparse
import itertools
import sys
from dataclasses import dataclass

import numpy as np

try:
    import pinnpid
except ImportError as error:  # pragma: no cover - the message is the point
    sys.exit(f"tune_fixed_pid.py needs the pinnpid module (tools/setup.sh builds it): {error}")

try:
    from tqdm import tqdm
except ImportError:  # pragma: no cover
    def tqdm(iterable, **_kwargs):  # type: ignore[no-redef]
        return iterable


@dataclass(frozen=True)
class Grid:
    """Values per gain; `shared` scenarios use one (Kp, Ki, Kd) for every input."""

    kp: tuple[float, ...]
    ki: tuple[float, ...]
    kd: tuple[float, ...]
    inputs: int

    def points(self) -> list[np.ndarray]:
        """Gain vectors in the scenario's order [Kp..., Ki..., Kd...]."""
        return [np.repeat([kp, ki, kd], self.inputs) for kp, ki, kd in itertools.product(self.kp, self.ki, self.kd)]


MANIPULATOR = Grid(kp=(0.5, 1.0, 1.5, 2.0, 2.5, 3.0), ki=(0.0, 0.1, 0.2, 0.3, 0.5, 0.8),
                   kd=(0.0, 0.1, 0.2, 0.4, 0.8, 1.6), inputs=2)
MSD = Grid(kp=(0.5, 1.0, 1.2, 2.0, 3.0, 5.0), ki=(0.0, 0.25, 0.5, 1.0, 2.0, 3.0), kd=(0.0, 0.5, 1.2, 2.0, 3.0, 5.0),
           inputs=1)
TUNED_ON: dict[str, Grid] = {
    "manipulator-regulation": MANIPULATOR,
    "manipulator-servo": MANIPULATOR,
    "msd-servo": MSD,
}


def iae(scenario: str, controller: str, gains: np.ndarray | None = None) -> float:
    """IAE summed over the controlled coordinates of one fixed-gain run."""
    options = {} if gains is None else {"gains": gains}
    metrics = pinnpid.run_scenario(scenario, controller, **options)["metrics"]
    return float(sum(c["iae"] for c in metrics["coordinates"]))


def committed_gains(scenario: str) -> np.ndarray:
    """The `tuned_gains` of the scenario registry, as the `tuned` controller applies them."""
    return np.asarray(pinnpid.run_scenario(scenario, "tuned")["gains"][0])


def tune(scenario: str, grid: Grid) -> tuple[np.ndarray, float]:
    """The grid point of lowest IAE (the first of equal ones, in grid order)."""
    best, best_iae = None, float("inf")
    for gains in tqdm(grid.points(), desc=scenario, leave=False, disable=None):
        value = iae(scenario, "fixed", gains)
        if value < best_iae:
            best, best_iae = gains, value
    assert best is not None
    return best, best_iae


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--scenario", action="append", choices=sorted(TUNED_ON), help="default: all")
    parser.add_argument("--check", action="store_true", help="exit 1 if a committed tuned_gains is not the grid's best")
    args = parser.parse_args()
    stale = []
    for scenario in args.scenario or list(TUNED_ON):
        grid = TUNED_ON[scenario]
        best, best_iae = tune(scenario, grid)
        paper = iae(scenario, "fixed")
        committed = committed_gains(scenario)
        print(f"{scenario}: {len(grid.points())} points; best gains {np.array2string(best, separator=', ')} "
              f"IAE {best_iae:.4f} ({best_iae / paper:.3f} x the paper's fixed PID, {paper:.4f}); "
              f"committed {np.array2string(committed, separator=', ')}")
        if not np.array_equal(committed, best):
            stale.append(scenario)
    if args.check and stale:
        print(f"tuned_gains out of date for {', '.join(stale)}: copy the best gains above into "
              "cpp/src/scenarios/scenario.cpp", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
