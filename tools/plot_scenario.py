#!/usr/bin/env python3
"""Closed-loop runs of the scenario runner (build/pinnpid-sim) as the paper's panels.

    .venv/bin/python tools/plot_scenario.py DIR [DIR ...] [--out FILE.png] [--title TEXT]

Each DIR holds one run: DIR/trajectory.csv and DIR/metrics.json. All DIRs are overlaid (they must
have the same plant and controlled coordinates), one colour per run, labelled by controller:

  (a) controlled states with the reference (dashed), one subplot per controlled coordinate;
  (b) |tracking error| of the controlled coordinates on a log axis (steps whose solver status is
      not a normal stop (converged, iteration/budget limit, frozen) are marked with x);
  (c) applied inputs (zero-order hold);
  (d) gains over time, one subplot per run that has gains, one line per gain.

The figure goes to --out (default DIR/scenario.png of the first DIR). For every MSD run with gains
whose metrics.json has "plant_parameters" (M, D, K), DIR/nyquist.png is written as well: the
Nyquist curves of the frozen-gain loop L_k(s) = (Kp + Ki/s + Kd s) / (M s^2 + D s + K) of each
control step in three time windows, and the signed stability margin over time (min over omega of
|1 + L_k(j omega)|, negated when the frozen closed loop is unstable). If metrics.json has
"frozen_gain_analysis": {"t": [...], "stability_margin": [...]}, that margin is plotted instead of
the recomputed one.

Exit status: 0 on success, 2 on a missing or malformed input file.
"""
from __future__ import annotations

import argparse
import csv
import json
import math
import sys
from dataclasses import dataclass
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.collections import LineCollection  # noqa: E402
from matplotlib.colors import Normalize  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

#: Statuses that mean "nothing went wrong at this step".
# Statuses of a normal step (how the optimiser stopped); anything else is a fault and is marked.
NORMAL_STATUSES = frozenset({"converged", "iteration_limit", "budget_exhausted", "gains_frozen", "manual",
                             "acceptable", "-"})

#: Columns after x*, ref*, u*, gain* in trajectory.csv, in this order.
TRAILING_COLUMNS = ("cost", "iterations", "compute_us", "status")

#: Keys metrics.json must have.
REQUIRED_METRICS = ("scenario", "controller", "plant", "dt", "controlled", "gain_names")

#: Frequency grid of the frozen-gain analysis [rad/s].
OMEGA_MIN, OMEGA_MAX, OMEGA_POINTS = 1e-3, 1e3, 4000

#: Window of the Nyquist panels (real, imaginary).
NYQUIST_XLIM, NYQUIST_YLIM = (-4.0, 2.0), (-3.0, 3.0)


class InputError(Exception):
    """A missing or malformed input file; main() reports it and exits with status 2."""


@dataclass
class Run:
    """One closed-loop run: its directory, trajectory columns, per-row statuses and metrics."""

    directory: Path
    columns: dict[str, np.ndarray]
    statuses: list[str]
    metrics: dict

    @property
    def n(self) -> int:
        """Number of plant states."""
        return count_indexed(self.columns, "x")

    @property
    def m(self) -> int:
        """Number of inputs."""
        return count_indexed(self.columns, "u")

    @property
    def p(self) -> int:
        """Number of gains."""
        return count_indexed(self.columns, "gain")

    @property
    def t(self) -> np.ndarray:
        """Time of each row [s]."""
        return self.columns["t"]

    @property
    def controlled(self) -> list[int]:
        """Indices of the controlled state coordinates."""
        return [int(i) for i in self.metrics["controlled"]]

    @property
    def controller(self) -> str:
        """Controller name from metrics.json."""
        return str(self.metrics["controller"])

    @property
    def plant(self) -> str:
        """Plant name from metrics.json."""
        return str(self.metrics["plant"])

    @property
    def gain_names(self) -> list[str]:
        """One name per gain column."""
        return [str(g) for g in self.metrics["gain_names"]]

    def state(self, i: int) -> np.ndarray:
        """State coordinate i over time."""
        return self.columns[f"x{i}"]

    def reference(self, i: int) -> np.ndarray:
        """Reference of state coordinate i over time."""
        return self.columns[f"ref{i}"]

    def gains(self) -> np.ndarray:
        """Gains as an array of shape (rows, p)."""
        if self.p == 0:
            return np.empty((len(self.t), 0))
        return np.column_stack([self.columns[f"gain{j}"] for j in range(self.p)])


def count_indexed(columns: dict[str, np.ndarray], prefix: str) -> int:
    """Number of columns prefix0, prefix1, ... (contiguous from 0) in columns."""
    k = 0
    while f"{prefix}{k}" in columns:
        k += 1
    return k


def _expected_header(header: list[str]) -> list[str]:
    """The header trajectory.csv must have, given the counts of x/u/gain columns in header."""
    def count(prefix: str) -> int:
        return sum(1 for h in header if h.startswith(prefix) and h[len(prefix):].isdigit())

    n, m, p = count("x"), count("u"), count("gain")
    return (["t"] + [f"x{i}" for i in range(n)] + [f"ref{i}" for i in range(n)]
            + [f"u{i}" for i in range(m)] + [f"gain{i}" for i in range(p)] + list(TRAILING_COLUMNS))


def read_trajectory(path: Path) -> tuple[dict[str, np.ndarray], list[str]]:
    """Read a runner trajectory.csv.

    Returns the numeric columns by header name (t, x*, ref*, u*, gain*, cost, iterations,
    compute_us; each a float array, "nan" read as NaN) and the status column as a list of strings.
    Raises InputError naming the file, row and column of any defect.
    """
    try:
        with open(path, newline="") as f:
            reader = csv.reader(f)
            numbered = [(reader.line_num, row) for row in reader if any(cell.strip() for cell in row)]
    except OSError as e:
        raise InputError(f"cannot read {path}: {e.strerror or e}") from None
    if not numbered:
        raise InputError(f"{path}: empty file (expected a header line)")
    header = [h.strip() for h in numbered[0][1]]
    expected = _expected_header(header)
    if header != expected:
        missing = [h for h in expected if h not in header]
        extra = [h for h in header if h not in expected]
        detail = []
        if missing:
            detail.append("missing column(s) " + ", ".join(missing))
        if extra:
            detail.append("unexpected column(s) " + ", ".join(extra))
        if not detail:
            detail.append("columns out of order")
        raise InputError(f"{path}: bad header ({'; '.join(detail)}); expected: {','.join(expected)}")
    if count_indexed({h: np.empty(0) for h in header}, "x") == 0:
        raise InputError(f"{path}: no state columns x0, x1, ...")
    data = numbered[1:]
    if not data:
        raise InputError(f"{path}: no data rows")
    numeric = header[:-1]
    values = np.empty((len(data), len(numeric)))
    statuses: list[str] = []
    for r, (line, row) in enumerate(data):
        if len(row) != len(header):
            raise InputError(f"{path}, line {line}: {len(row)} fields, header has {len(header)}")
        for c, cell in enumerate(row[:-1]):
            try:
                values[r, c] = float(cell)
            except ValueError:
                raise InputError(f"{path}, line {line}, column {numeric[c]}: "
                                 f"not a number: {cell!r}") from None
        statuses.append(row[-1].strip())
    columns = {name: values[:, c].copy() for c, name in enumerate(numeric)}
    if not np.all(np.isfinite(columns["t"])):
        raise InputError(f"{path}: column t has non-finite values")
    if np.any(np.diff(columns["t"]) <= 0):
        raise InputError(f"{path}: column t is not strictly increasing")
    return columns, statuses


def read_metrics(path: Path) -> dict:
    """Read a runner metrics.json and check the keys this tool relies on; raises InputError."""
    try:
        metrics = json.loads(Path(path).read_text())
    except OSError as e:
        raise InputError(f"cannot read {path}: {e.strerror or e}") from None
    except json.JSONDecodeError as e:
        raise InputError(f"{path}: invalid JSON: {e}") from None
    if not isinstance(metrics, dict):
        raise InputError(f"{path}: expected a JSON object")
    missing = [k for k in REQUIRED_METRICS if k not in metrics]
    if missing:
        raise InputError(f"{path}: missing key(s) {', '.join(missing)}")
    if not isinstance(metrics["controlled"], list) or not metrics["controlled"] \
            or not all(isinstance(i, int) and not isinstance(i, bool) for i in metrics["controlled"]):
        raise InputError(f"{path}: \"controlled\" must be a non-empty list of state indices")
    if not isinstance(metrics["gain_names"], list):
        raise InputError(f"{path}: \"gain_names\" must be a list of strings")
    return metrics


def load_run(directory: Path) -> Run:
    """Read DIR/trajectory.csv and DIR/metrics.json and check that they agree."""
    directory = Path(directory)
    if not directory.is_dir():
        raise InputError(f"{directory}: not a directory")
    columns, statuses = read_trajectory(directory / "trajectory.csv")
    metrics = read_metrics(directory / "metrics.json")
    run = Run(directory, columns, statuses, metrics)
    bad = [i for i in run.controlled if not 0 <= i < run.n]
    if bad:
        raise InputError(f"{directory / 'metrics.json'}: controlled index {bad[0]} outside the "
                         f"{run.n} state columns of trajectory.csv")
    if len(run.gain_names) != run.p:
        raise InputError(f"{directory}: metrics.json names {len(run.gain_names)} gains, "
                         f"trajectory.csv has {run.p} gain columns")
    return run


def state_name(run: Run, i: int) -> str:
    """Display name of state coordinate i: the plant registration's (metrics.json), else x<i>."""
    names = run.metrics.get("state_names", [])
    return names[i] if i < len(names) else f"x{i}"


def run_labels(runs: list[Run]) -> list[str]:
    """Legend label per run: the controller name, where names repeat with the adaptive controller's
    preset where that tells the runs apart, else with the directory name."""
    names = [r.controller for r in runs]
    presets = [r.metrics.get("settings", {}).get("preset", "") for r in runs]

    def label(name: str, preset: str, r: Run) -> str:
        if names.count(name) == 1:
            return name
        if preset and list(zip(names, presets)).count((name, preset)) == 1:
            return f"{name} ({preset})"
        return f"{name} ({r.directory.name})"

    return [label(name, preset, r) for name, preset, r in zip(names, presets, runs)]


def _same(a: np.ndarray, b: np.ndarray) -> bool:
    """Whether two series are equal (same length, NaN equal to NaN)."""
    return a.shape == b.shape and bool(np.allclose(a, b, equal_nan=True))


def plot_scenario(runs: list[Run], title: str | None = None) -> Figure:
    """The panels (a)-(d) of the runs, overlaid, as one figure."""
    first = runs[0]
    for r in runs[1:]:
        if r.controlled != first.controlled or r.n != first.n:
            raise InputError(f"{r.directory}: plant/controlled coordinates differ from {first.directory}"
                             f" ({r.plant} {r.controlled} vs {first.plant} {first.controlled})")
    controlled = first.controlled
    labels = run_labels(runs)
    colours = [f"C{k % 10}" for k in range(len(runs))]
    gain_runs = [k for k, r in enumerate(runs) if r.p > 0]
    ncols = len(controlled)
    m_max = max(r.m for r in runs)
    nrows = 3 + len(gain_runs)
    fig = plt.figure(figsize=(5.5 * ncols + 1.0, 2.6 * nrows + 0.6))
    grid = fig.add_gridspec(nrows, ncols)
    sharex = None

    def axis(row: int, col: int | slice) -> plt.Axes:
        nonlocal sharex
        ax = fig.add_subplot(grid[row, col], sharex=sharex)
        sharex = sharex or ax
        ax.grid(True, alpha=0.3)
        return ax

    # (a) controlled states and references; (b) tracking errors.
    for c, i in enumerate(controlled):
        name = state_name(first, i)
        ax_a, ax_b = axis(0, c), axis(1, c)
        ax_a.plot(first.t, first.reference(i), "k--", lw=1.0, label="reference")
        for r, label, colour in zip(runs, labels, colours):
            if r is not first and not (_same(r.t, first.t) and _same(r.reference(i), first.reference(i))):
                ax_a.plot(r.t, r.reference(i), "--", color=colour, lw=0.8, label=f"reference ({label})")
            ax_a.plot(r.t, r.state(i), color=colour, lw=1.2, label=label)
            err = np.abs(r.state(i) - r.reference(i))
            err = np.where(err > 0, err, np.nan)
            ax_b.semilogy(r.t, err, color=colour, lw=1.0, label=label)
            abnormal = [k for k, s in enumerate(r.statuses) if s not in NORMAL_STATUSES]
            if abnormal:
                ax_b.semilogy(r.t[abnormal], err[abnormal], "x", color=colour, ms=4,
                              label=f"{label}: {len(abnormal)} steps with a fault status")
        ax_a.set_title(f"(a) {name}")
        ax_a.set_ylabel(name)
        ax_b.set_title(f"(b) |{name} - ref|")
        ax_b.set_ylabel(f"|e_{name}|")
        ax_a.legend(fontsize=7)
        ax_b.legend(fontsize=7)

    # (c) inputs: one subplot per input when there are as many as columns, else all in one.
    per_column = m_max == ncols
    input_axes = [axis(2, c) for c in range(ncols)] if per_column else [axis(2, slice(None))]
    for j in range(m_max):
        ax = input_axes[j] if per_column else input_axes[0]
        for r, label, colour in zip(runs, labels, colours):
            if j < r.m:
                style = "-" if per_column or m_max == 1 else ["-", "--", ":", "-."][j % 4]
                tag = label if per_column or m_max == 1 else f"{label} u{j}"
                ax.step(r.t, r.columns[f"u{j}"], where="post", ls=style, color=colour, lw=1.0, label=tag)
        if per_column:
            ax.set_title(f"(c) input u{j}")
            ax.set_ylabel(f"u{j}")
    if not per_column:
        input_axes[0].set_title("(c) inputs")
        input_axes[0].set_ylabel("u")
    for ax in input_axes:
        ax.legend(fontsize=7)

    # (d) gains, one subplot per run with gains.
    for row, k in enumerate(gain_runs, start=3):
        r = runs[k]
        ax = axis(row, slice(None))
        gains = r.gains()
        for j, gname in enumerate(r.gain_names):
            ax.step(r.t, gains[:, j], where="post", color=f"C{j % 10}", lw=1.0, label=gname)
        ax.set_title(f"(d) gains: {labels[k]}")
        ax.set_ylabel("gain")
        ax.legend(fontsize=7, ncol=min(len(r.gain_names), 6))
    for ax in fig.axes:
        if ax.get_subplotspec().is_last_row():
            ax.set_xlabel("t [s]")
    scenarios = sorted({str(r.metrics["scenario"]) for r in runs})
    fig.suptitle(title if title is not None else ", ".join(scenarios))
    fig.tight_layout()
    return fig


def omega_grid() -> np.ndarray:
    """The frequency grid of the frozen-gain analysis: 4000 log-spaced points, 1e-3..1e3 rad/s."""
    return np.logspace(math.log10(OMEGA_MIN), math.log10(OMEGA_MAX), OMEGA_POINTS)


def frozen_loop(gains: np.ndarray, M: float, D: float, K: float, omega: np.ndarray) -> np.ndarray:
    """L_k(j omega) = (Kp + Ki/s + Kd s) / (M s^2 + D s + K) per gain row; shape (rows, omega)."""
    s = 1j * omega[np.newaxis, :]
    kp, ki, kd = (gains[:, j, np.newaxis] for j in range(3))
    return (kp + ki / s + kd * s) / (M * s**2 + D * s + K)


def frozen_closed_loop_stable(gains: np.ndarray, M: float, D: float, K: float) -> np.ndarray:
    """Routh-Hurwitz test of M s^3 + (D + Kd) s^2 + (K + Kp) s + Ki per gain row.

    Stable when all coefficients are positive and (D + Kd)(K + Kp) > M Ki. With Ki exactly 0 the
    loop has no integrator (the s = 0 root of the cubic is an artefact of multiplying by s), so
    the quadratic M s^2 + (D + Kd) s + (K + Kp) is tested instead.
    """
    kp, ki, kd = gains[:, 0], gains[:, 1], gains[:, 2]
    a2, a1 = D + kd, K + kp
    cubic = (M > 0) & (a2 > 0) & (a1 > 0) & (ki > 0) & (a2 * a1 > M * ki)
    quadratic = (M > 0) & (a2 > 0) & (a1 > 0)
    return np.where(ki == 0, quadratic, cubic)


def stability_margin(gains: np.ndarray, M: float, D: float, K: float,
                     omega: np.ndarray | None = None) -> np.ndarray:
    """Signed distance of each frozen-gain Nyquist curve to -1.

    min over omega of |1 + L_k(j omega)|, negated where the frozen closed loop is unstable.
    """
    omega = omega_grid() if omega is None else omega
    distance = np.min(np.abs(1.0 + frozen_loop(gains, M, D, K, omega)), axis=1)
    return np.where(frozen_closed_loop_stable(gains, M, D, K), distance, -distance)


def time_windows(t_end: float, t_start: float = 0.0, count: int = 3) -> list[tuple[float, float]]:
    """count equal windows covering [t_start, t_end] (for 0..60 s: [0,20), [20,40), [40,60])."""
    edges = np.linspace(t_start, t_end, count + 1)
    return [(float(a), float(b)) for a, b in zip(edges[:-1], edges[1:])]


def plant_parameters(run: Run) -> tuple[float, float, float]:
    """M, D, K of an MSD run from metrics.json "plant_parameters"; raises InputError."""
    params = run.metrics["plant_parameters"]
    try:
        return float(params["M"]), float(params["D"]), float(params["K"])
    except (TypeError, KeyError, ValueError):
        raise InputError(f"{run.directory / 'metrics.json'}: \"plant_parameters\" needs numbers M, D, K") \
            from None


def recorded_margin(run: Run) -> tuple[np.ndarray, np.ndarray] | None:
    """(t, stability_margin) from metrics.json "frozen_gain_analysis", or None if absent."""
    analysis = run.metrics.get("frozen_gain_analysis")
    if analysis is None:
        return None
    try:
        t = np.asarray(analysis["t"], dtype=float)
        margin = np.asarray(analysis["stability_margin"], dtype=float)
    except (TypeError, KeyError, ValueError):
        raise InputError(f"{run.directory / 'metrics.json'}: \"frozen_gain_analysis\" needs number lists "
                         "\"t\" and \"stability_margin\"") from None
    if t.ndim != 1 or t.shape != margin.shape:
        raise InputError(f"{run.directory / 'metrics.json'}: \"frozen_gain_analysis\" t and "
                         "stability_margin differ in length")
    return t, margin


def plot_nyquist(run: Run, label: str) -> Figure:
    """Frozen-gain Nyquist curves in three time windows and the stability margin over time."""
    M, D, K = plant_parameters(run)
    gains = run.gains()[:, :3]
    steps = np.all(np.isfinite(gains), axis=1)
    t, gains = run.t[steps], gains[steps]
    omega = omega_grid()
    loop = frozen_loop(gains, M, D, K, omega)
    fig, axes = plt.subplots(1, 4, figsize=(20, 5), gridspec_kw={"width_ratios": [1, 1, 1, 1.35]})
    for ax, (t0, t1) in zip(axes[:3], time_windows(float(run.t[-1]), float(run.t[0]))):
        last = t1 >= run.t[-1]
        in_window = (t >= t0) & ((t <= t1) if last else (t < t1))
        norm = Normalize(t0, t1)
        segments = []
        for k in np.flatnonzero(in_window):
            # omega > 0 and its mirror image (omega < 0) as separate segments, so that no line
            # joins the two ends near omega = 0, where an integrator sends |L| to infinity.
            curve = loop[k]
            segments.append(np.column_stack([curve.real, curve.imag]))
            segments.append(np.column_stack([curve.real, -curve.imag]))
        lines = LineCollection(segments, cmap="viridis", norm=norm, linewidths=0.6, alpha=0.8)
        lines.set_array(np.repeat(t[in_window], 2))
        ax.add_collection(lines)
        ax.plot([-1.0], [0.0], "r+", ms=12, mew=2, label="-1")
        ax.axhline(0.0, color="grey", lw=0.5)
        ax.axvline(0.0, color="grey", lw=0.5)
        ax.set_xlim(*NYQUIST_XLIM)
        ax.set_ylim(*NYQUIST_YLIM)
        ax.set_aspect("equal")
        ax.set_xlabel("Re L(j omega)")
        ax.set_ylabel("Im L(j omega)")
        bracket = "]" if last else ")"
        ax.set_title(f"t in [{t0:g}, {t1:g}{bracket} s: {int(in_window.sum())} steps")
        ax.legend(loc="upper left", fontsize=8)
        fig.colorbar(lines, ax=ax, label="t [s]", shrink=0.8)
    ax = axes[3]
    recorded = recorded_margin(run)
    if recorded is not None:
        mt, margin = recorded
        source = "from metrics.json"
    else:
        mt, margin = t, stability_margin(gains, M, D, K, omega)
        source = "recomputed"
    ax.plot(mt, margin, "C0", lw=1.2, label=f"signed margin ({source})")
    ax.axhline(0.0, color="r", lw=0.8)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("min |1 + L(j omega)|  (< 0: unstable)")
    ax.set_title("stability margin of the frozen-gain loop")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    fig.suptitle(f"{run.metrics['scenario']}, {label}: frozen-gain Nyquist (M={M:g}, D={D:g}, K={K:g})")
    fig.tight_layout()
    return fig


def wants_nyquist(run: Run) -> bool:
    """Whether a run gets a nyquist.png: a run with gains on a plant M s^2 + D s + K (plant_parameters)."""
    return run.p > 0 and "plant_parameters" in run.metrics


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    """Command-line arguments."""
    parser = argparse.ArgumentParser(prog="plot_scenario.py", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("dirs", type=Path, nargs="+", metavar="DIR", help="run directory")
    parser.add_argument("--out", type=Path, help="PNG to write (default: DIR/scenario.png of the first DIR)")
    parser.add_argument("--title", help="figure title (default: the scenario name)")
    return parser.parse_args(argv)


def main(argv: list[str] | None = None) -> int:
    """Plot the runs; returns the exit status (2 on bad input)."""
    args = parse_args(argv)
    prog = "plot_scenario.py"
    try:
        runs = [load_run(d) for d in args.dirs]
        fig = plot_scenario(runs, args.title)
        out = args.out or args.dirs[0] / "scenario.png"
        fig.savefig(out, dpi=120)
        plt.close(fig)
        print(f"wrote {out}")
        for run, label in zip(runs, run_labels(runs)):
            if not wants_nyquist(run):
                continue
            if run.p < 3:
                print(f"{prog}: {run.directory}: {run.p} gains, Nyquist needs Kp, Ki, Kd; skipped",
                      file=sys.stderr)
                continue
            fig = plot_nyquist(run, label)
            nyquist = run.directory / "nyquist.png"
            fig.savefig(nyquist, dpi=110)
            plt.close(fig)
            print(f"wrote {nyquist}")
    except InputError as e:
        print(f"{prog}: error: {e}", file=sys.stderr)
        return 2
    except OSError as e:
        print(f"{prog}: error: cannot write {e.filename}: {e.strerror}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
