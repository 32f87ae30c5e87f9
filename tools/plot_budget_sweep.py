#!/usr/bin/env python3
"""Tracking IAE against the per-step compute budget, from a budget-sweep JSON of the runner.

    .venv/bin/python tools/plot_budget_sweep.py SWEEP.json [--out FILE.png] [--logy]

SWEEP.json: {"scenario": "...", "points": [{"controller": "adaptive", "budget_ms": 0.5,
"iae": [one value per controlled coordinate]}, ...]}. Each point's tracking IAE is the sum of its
"iae" list; one line with markers per controller (in order of first appearance), budget on a log
axis. Points with a non-finite IAE (a diverged run) cannot be drawn; they are marked at the top
edge of the axes with a triangle and counted in the legend.

The figure goes to --out (default: SWEEP.png next to SWEEP.json). Exit status: 0 on success, 2 on
a missing or malformed input file.
"""
from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402
from matplotlib.ticker import FixedLocator, FuncFormatter, NullFormatter  # noqa: E402

PROG = "plot_budget_sweep.py"


class InputError(Exception):
    """A missing or malformed input file; main() reports it and exits with status 2."""


def _number(value: object) -> bool:
    """Whether a JSON value is a number (not a bool)."""
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def read_sweep(path: Path) -> tuple[str, dict[str, tuple[np.ndarray, np.ndarray]]]:
    """Read SWEEP.json.

    Returns the scenario name and, per controller in order of first appearance, the budgets [ms]
    sorted ascending and the matching total IAE (sum over controlled coordinates; NaN or inf kept).
    Raises InputError naming the file and point of any defect.
    """
    try:
        sweep = json.loads(Path(path).read_text())
    except OSError as e:
        raise InputError(f"cannot read {path}: {e.strerror or e}") from None
    except json.JSONDecodeError as e:
        raise InputError(f"{path}: invalid JSON: {e}") from None
    if not isinstance(sweep, dict):
        raise InputError(f"{path}: expected a JSON object")
    points = sweep.get("points")
    if not isinstance(points, list) or not points:
        raise InputError(f"{path}: missing or empty \"points\" list")
    collected: dict[str, list[tuple[float, float]]] = {}
    for k, point in enumerate(points):
        where = f"{path}, points[{k}]"
        if not isinstance(point, dict):
            raise InputError(f"{where}: expected an object")
        missing = [key for key in ("controller", "budget_ms", "iae") if key not in point]
        if missing:
            raise InputError(f"{where}: missing key(s) {', '.join(missing)}")
        budget, iae = point["budget_ms"], point["iae"]
        if not _number(budget) or not math.isfinite(budget) or budget <= 0:
            raise InputError(f"{where}: budget_ms must be a positive number (log axis), got {budget!r}")
        if _number(iae):
            iae = [iae]
        # json.loads reads NaN and Infinity as floats; null stands for a missing value.
        if not isinstance(iae, list) or not iae or not all(_number(v) or v is None for v in iae):
            raise InputError(f"{where}: iae must be a non-empty list of numbers, got {iae!r}")
        total = math.nan if any(v is None for v in iae) else float(sum(iae))
        collected.setdefault(str(point["controller"]), []).append((float(budget), total))
    series = {}
    for controller, pairs in collected.items():
        pairs.sort(key=lambda pair: pair[0])
        series[controller] = (np.array([b for b, _ in pairs]), np.array([v for _, v in pairs]))
    return str(sweep.get("scenario", Path(path).stem)), series


def plot_sweep(scenario: str, series: dict[str, tuple[np.ndarray, np.ndarray]],
               logy: bool = False) -> Figure:
    """Total tracking IAE against budget, one line per controller."""
    fig, ax = plt.subplots(figsize=(7, 4.5))
    diverged: dict[str, np.ndarray] = {}
    for k, (controller, (budget, iae)) in enumerate(series.items()):
        colour = f"C{k % 10}"
        finite = np.isfinite(iae)
        label = controller
        if not finite.all():
            label += f" ({int((~finite).sum())} non-finite)"
            diverged[colour] = budget[~finite]
        # Non-finite points break the line, so a diverged budget is not bridged.
        ax.plot(budget, np.where(finite, iae, np.nan), "-o", color=colour, ms=5, lw=1.3, label=label)
    ax.set_xscale("log")
    budgets = sorted({float(b) for budget, _ in series.values() for b in budget})
    if len(budgets) <= 10:  # tick the swept budgets themselves, in plain numbers
        ax.xaxis.set_major_locator(FixedLocator(budgets))
        ax.xaxis.set_major_formatter(FuncFormatter(lambda value, _: f"{value:g}"))
        ax.xaxis.set_minor_formatter(NullFormatter())
    if logy:
        ax.set_yscale("log")
    for colour, budget in diverged.items():
        ax.plot(budget, np.ones_like(budget), "^", color=colour, ms=8, clip_on=False,
                transform=ax.get_xaxis_transform())
    ax.set_xlabel("per-step compute budget [ms]")
    ax.set_ylabel("tracking IAE (sum over controlled coordinates)")
    ax.set_title(f"{scenario}: tracking IAE against budget")
    ax.grid(True, which="major", alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    return fig


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    """Command-line arguments."""
    parser = argparse.ArgumentParser(prog=PROG, description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("sweep", type=Path, metavar="SWEEP.json")
    parser.add_argument("--out", type=Path, help="PNG to write (default: SWEEP.png next to SWEEP.json)")
    parser.add_argument("--logy", action="store_true", help="log IAE axis")
    return parser.parse_args(argv)


def main(argv: list[str] | None = None) -> int:
    """Plot the sweep; returns the exit status (2 on bad input)."""
    args = parse_args(argv)
    try:
        scenario, series = read_sweep(args.sweep)
        fig = plot_sweep(scenario, series, args.logy)
        out = args.out or args.sweep.with_suffix(".png")
        fig.savefig(out, dpi=120)
        plt.close(fig)
    except InputError as e:
        print(f"{PROG}: error: {e}", file=sys.stderr)
        return 2
    except OSError as e:
        print(f"{PROG}: error: cannot write {e.filename}: {e.strerror}", file=sys.stderr)
        return 2
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
