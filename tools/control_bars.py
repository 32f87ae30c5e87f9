#!/usr/bin/env python3
"""The bars the adaptive controller must meet against the PIDs it would replace (issue 15).

    .venv/bin/python tools/control_bars.py [--budget-us 20000] [--check] [--json FILE] [--seed N]
                                           [--set KEY=VALUE ...] [--deterministic N] [--mpc-deterministic]
    .venv/bin/python tools/control_bars.py --table LABEL=FILE.json ... [--detail LABEL]  # docs/results.md's table
    .venv/bin/python tools/control_bars.py --write-mpc-baselines FILE [--case C] [--seed N]  # MpcBaselines

For every case of the scenario registrations (`registered_cases`) it runs the adaptive controller (its settings: ADAPTIVE, changed by
--set), the paper's fixed PID (`fixed`), the grid-tuned fixed PID (`tuned`,
tools/tune_fixed_pid.py) and the exact-model MPC (`nominal-mpc`) on the CVODE plant, and checks
  - IAE (summed over the controlled coordinates) <= the tuned fixed PID's;
  - late error (mean |e| over the last 5 s of each segment, per coordinate) <= the paper's
    fixed PID's, or below FLOOR (1e-5 of the state box's width: there
    the comparison is between rounding-level numbers);
  - input total variation (per input) <= 1.5 x the paper's fixed PID's;
  - 2 % settling time (per segment and coordinate that the fixed PID settles) <= the fixed
    PID's, and <= 1.2 x the exact-model MPC's where it settles;
  - with the Routh-Hurwitz barrier: the frozen-gain margin > 0 at every step.
It prints one table per case and, with --check, exits 1 if a bar fails. --deterministic N runs
the adaptive controller with N iterations per step instead of the time budget, and the MPC with
MPC_ITERATIONS Ipopt iterations per step (for exploring settings quickly and for ctest, where no
clock may decide a bar: at the 20 ms budget Ipopt stops on its time limit in most steps, on
the manipulator in every one after 2-9 iterations, so the MPC's settling times move with the
machine's speed and load: docs/results.md; the bars are meant at the budget). --set takes run_scenario keys
(`--set input_rate=30 --set estimator=1,0,0.3 --set bias_from_measurements=true`). --seed N
runs every controller on another sensor-noise realisation (`--set seed=N` would change the
adaptive controller's alone, and the bars would compare runs on different noise).
"""
from __future__ import annotations

import argparse
import hashlib
import json
import math
import os
import statistics
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

try:
    import pinnpid
except ImportError as error:  # pragma: no cover - the message is the point
    sys.exit(f"control_bars.py needs the pinnpid module (tools/setup.sh builds it): {error}")


@dataclass(frozen=True)
class Case:
    scenario: str
    x0: tuple[float, ...] | None = None

    @property
    def label(self) -> str:
        return self.scenario + ("" if self.x0 is None else " from [" + ", ".join(f"{v:g}" for v in self.x0) + "]")


def registered_cases() -> list[Case]:
    """Every scenario whose registration asks for the bars, from its x0 and from each of its
    `bar_initial_states` (pinnpid.scenario_info)."""
    cases = []
    for name in pinnpid.scenario_names():
        info = pinnpid.scenario_info(name)
        if info["control_bars"]:
            cases.append(Case(name))
            cases.extend(Case(name, tuple(float(v) for v in x0)) for x0 in info["bar_initial_states"])
    return cases


CASES = registered_cases()

# The adaptive controller's settings under test (run_scenario keys); empty: the defaults.
ADAPTIVE: dict[str, Any] = {}

TV_FACTOR = 1.5
MPC_SETTLING_FACTOR = 1.2
FLOOR_FRACTION = 1e-5  # of the state box's width, per coordinate (see the module docstring)
MPC_ITERATIONS = 10  # Ipopt's per step in a deterministic run (see the module docstring)
MPC_OPTIONS: dict[str, Any] = {"deterministic": True, "max_iterations": MPC_ITERATIONS}
# ctest's ControlBars.ExactModelMpcBaselines writes the file this names for the bars' tests.
MPC_BASELINES_ENV = "PINNPID_BARS_MPC_BASELINES"


@dataclass
class Bar:
    what: str
    value: float
    bound: float
    ok: bool


@dataclass
class CaseResult:
    case: Case
    bars: list[Bar] = field(default_factory=list)
    median_iterations: float = 0.0  # the adaptive controller's per step (a budget's: the machine's)

    @property
    def ok(self) -> bool:
        return all(b.ok for b in self.bars)


def module_fingerprint() -> str:
    """sha256 of the compiled module pinnpid._core: the build a stored MPC result stands for."""
    from pinnpid import _core
    return hashlib.sha256(Path(_core.__file__).read_bytes()).hexdigest()


@dataclass
class MpcBaselines:
    """The exact-model MPC's metrics at MPC_OPTIONS per case and noise seed, computed once per
    build. The run is clockless, so it is the same in any process of one build: ctest computes
    it once (ControlBars.ExactModelMpcBaselines) for the deterministic and the timed bars, which
    otherwise ran it 37 times, 23 of them in the timed bars' serial window, where the machine's
    other core idles (docs/reliability.md). A file of another build or of other MPC options holds
    nothing for this one."""
    fingerprint: str
    entries: dict[str, dict[str, Any]] = field(default_factory=dict)

    @staticmethod
    def key(case: Case, seed: int | None) -> str:
        return json.dumps([case.scenario, case.x0, seed, MPC_OPTIONS])

    @classmethod
    def load(cls, path: str | os.PathLike | None) -> "MpcBaselines":
        """The results stored at `path` for this build; none for no path, a missing file or
        another build's file. A file that is not such a store is refused, naming it."""
        baselines = cls(module_fingerprint())
        if path is None or not Path(path).exists():
            return baselines
        try:
            stored = json.loads(Path(path).read_text())
            fingerprint, entries = stored["module_sha256"], stored["entries"]
            if not isinstance(entries, dict) or not all(isinstance(m, dict) for m in entries.values()):
                raise TypeError("entries are not metrics")
        except (ValueError, KeyError, TypeError) as error:
            raise ValueError(f"{path}: not a store of MPC baselines ({error})") from error
        if fingerprint == baselines.fingerprint:
            baselines.entries.update(entries)
        return baselines

    def save(self, path: str | os.PathLike) -> None:
        Path(path).parent.mkdir(parents=True, exist_ok=True)
        Path(path).write_text(json.dumps({"module_sha256": self.fingerprint, "entries": self.entries}))

    def metrics(self, case: Case, seed: int | None) -> dict[str, Any]:
        """The stored metrics of `case` on noise `seed`, or the MPC run now (and kept)."""
        key = self.key(case, seed)
        if key not in self.entries:
            self.entries[key] = run(case, "nominal-mpc", MPC_OPTIONS, seed)["metrics"]
        return self.entries[key]


def mpc_baselines_from_environment() -> MpcBaselines:
    """The store that MPC_BASELINES_ENV names (ctest sets it), else an empty one."""
    return MpcBaselines.load(os.environ.get(MPC_BASELINES_ENV))


def run(case: Case, controller: str, options: dict[str, Any], seed: int | None = None) -> dict[str, Any]:
    """run_scenario's result (its "metrics" and per-step rows); `seed`: the sensor noise's."""
    extra = dict(options)
    if case.x0 is not None:
        extra["x0"] = list(case.x0)
    if seed is not None:
        extra["seed"] = seed
    return pinnpid.run_scenario(case.scenario, controller, **extra)


def iae(m: dict[str, Any]) -> float:
    return float(sum(c["iae"] for c in m["coordinates"]))


def floor_of(scenario: str) -> list[float]:
    """FLOOR_FRACTION of the model's state box width per controlled coordinate."""
    plant = pinnpid.BUILTIN_PLANTS[pinnpid.scenario_info(scenario)["plant"]]
    box = pinnpid.Mlp.load(plant["model"]).state_box
    return [FLOOR_FRACTION * float(box[1][i] - box[0][i]) for i in range(len(box[0]))]


def check_case(case: Case, adaptive: dict[str, Any], budget_us: float, deterministic: int,
               mpc_deterministic: bool | None = None, seed: int | None = None,
               mpc_baselines: MpcBaselines | None = None) -> CaseResult:
    """The bars of `case`; `mpc_deterministic` (default: as the adaptive controller) runs the MPC
    with MPC_ITERATIONS per step, so that a timed run's settling bounds do not move with the clock;
    that run is taken from `mpc_baselines` where it holds it (and kept there). `seed` (default: the
    scenario's) is the sensor noise's in every controller's run: the bars compare the controllers
    on the same noise."""
    timed = {"budget_us": budget_us}
    a_options = {**adaptive, **timed}
    if deterministic:
        a_options.update(deterministic=True, max_iterations=deterministic)
    if mpc_deterministic is None:
        mpc_deterministic = bool(deterministic)
    # The MPC first: without the Ipopt baselines it raises before the other runs.
    if mpc_deterministic:
        store = mpc_baselines if mpc_baselines is not None else MpcBaselines(module_fingerprint())
        mpc = store.metrics(case, seed)
    else:
        mpc = run(case, "nominal-mpc", timed, seed)["metrics"]
    adaptive_run = run(case, "adaptive", a_options, seed)
    a = adaptive_run["metrics"]
    fixed = run(case, "fixed", {}, seed)["metrics"]
    tuned = run(case, "tuned", {}, seed)["metrics"]
    result = CaseResult(case, median_iterations=statistics.median(adaptive_run["iterations"]))
    add = result.bars.append
    add(Bar("IAE <= tuned fixed PID", iae(a), iae(tuned), iae(a) <= iae(tuned)))
    floor = floor_of(case.scenario)
    for ca, cf, cm in zip(a["coordinates"], fixed["coordinates"], mpc["coordinates"]):
        i = ca["index"]
        for s, (la, lf) in enumerate(zip(ca["late_error"], cf["late_error"])):
            bound = max(lf, floor[i])
            add(Bar(f"late error x{i} seg {s} <= fixed (floor {floor[i]:.1e})", la, bound, la <= bound))
        for s, (ta, tf, tm) in enumerate(zip(ca["settling_time_s"], cf["settling_time_s"], cm["settling_time_s"])):
            if tf is None:
                continue  # the fixed PID does not settle this segment: no bar from it
            bounds = [tf] + ([MPC_SETTLING_FACTOR * tm] if tm is not None else [])
            bound = min(bounds)
            add(Bar(f"settling x{i} seg {s} <= fixed, 1.2 x MPC", math.inf if ta is None else ta, bound,
                    ta is not None and ta <= bound + 1e-9))
    for j, (ta, tf) in enumerate(zip(a["input_total_variation"], fixed["input_total_variation"])):
        add(Bar(f"input TV u{j} <= {TV_FACTOR} x fixed", ta, TV_FACTOR * tf, ta <= TV_FACTOR * tf))
    if "min_stability_margin" in a and case.scenario.endswith("stable"):
        margin = a["min_stability_margin"]
        add(Bar("min frozen-gain margin > 0", margin, 0.0, margin > 0.0))
    return result


def failures(result: CaseResult, accepted: dict[str, float], where: str) -> list[str]:
    """The bars of `result` that fail: a bar whose name starts with a key of `accepted` may reach
    that multiple of its bound (a miss held at a stated value), every other bar must be met."""
    out = []
    for bar in result.bars:
        allowed = [ratio for prefix, ratio in accepted.items() if bar.what.startswith(prefix)]
        if not (bar.value <= allowed[0] * bar.bound if allowed else bar.ok):
            out.append(f"{where}: {bar.what}: {bar.value:.4g} (bound {bar.bound:.4g})")
    return out


def markdown_table(runs: dict[str, list[dict[str, Any]]], detail: str | None = None) -> str:
    """docs/results.md's table of bars met per case, one column per run (label -> the --json of
    a run), then the `detail` run's (default: the first) IAE against the tuned PID's and its
    worst input TV against its bound; the runs must cover the same cases."""
    labels = list(runs)
    cases = [r["case"] for r in runs[labels[0]]]
    for label in labels:
        if [r["case"] for r in runs[label]] != cases:
            raise ValueError(f"{label}: other cases than {labels[0]}")
    first = detail or labels[0]
    if first not in runs:
        raise ValueError(f"--detail {first}: not one of {', '.join(labels)}")
    lines = ["| case | " + " | ".join(labels) + f" | IAE {first} / tuned PID | worst input TV / {TV_FACTOR} x fixed PID's |",
             "| --- |" + " --- |" * (len(labels) + 2)]
    met = {label: [sum(b["ok"] for b in r["bars"]) for r in runs[label]] for label in labels}
    for i, case in enumerate(cases):
        bars = runs[first][i]["bars"]
        iae_bar = bars[0]
        tv = max((b for b in bars if b["what"].startswith("input TV")), key=lambda b: b["value"] / b["bound"])
        cells = [f"{met[label][i]} / {len(runs[label][i]['bars'])}" for label in labels]
        lines.append(f"| {case} | " + " | ".join(cells) +
                     f" | {iae_bar['value']:.4g} / {iae_bar['bound']:.4g} | {tv['value']:.3g} / {tv['bound']:.3g} |")
    totals = [f"{sum(met[label])} / {sum(len(r['bars']) for r in runs[label])}" for label in labels]
    lines.append("| all | " + " | ".join(totals) + " | | |")
    return "\n".join(lines)


def parse_value(text: str) -> Any:
    parts = text.split(",")
    values = []
    for p in parts:
        if p.lower() in ("true", "false"):
            values.append(p.lower() == "true")
            continue
        try:
            values.append(int(p))  # an integer option (horizon) refuses a float
        except ValueError:
            try:
                values.append(float(p))
            except ValueError:
                values.append(p)
    return values[0] if len(values) == 1 else tuple(values)


def parse_settings(items: list[str]) -> dict[str, Any]:
    """--set KEY=VALUE items (as every tool beside this one takes them) as run_scenario keys."""
    return {key: parse_value(value) for key, _, value in (item.partition("=") for item in items)}


def write_mpc_baselines(path: str, cases: list[Case], seed: int | None) -> int:
    """--write-mpc-baselines: a build without the Ipopt baselines stores none (its bars skip)."""
    baselines = MpcBaselines(module_fingerprint())
    for case in cases:
        start = time.perf_counter()
        try:
            baselines.metrics(case, seed)
        except ValueError as error:
            if "needs the Ipopt baselines" not in str(error):
                raise
            print(f"no MPC baselines stored: {error}")
            break
        print(f"{case.label}: {time.perf_counter() - start:.1f} s", flush=True)
    baselines.save(path)
    print(f"{len(baselines.entries)} MPC runs stored in {path}")
    return 0


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--budget-us", type=float, default=20000.0)
    parser.add_argument("--deterministic", type=int, default=0, metavar="N")
    parser.add_argument("--mpc-deterministic", action="store_true",
                        help=f"the MPC at {MPC_ITERATIONS} Ipopt iterations per step also in a timed run")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    parser.add_argument("--case", action="append", help="only cases whose label contains this")
    parser.add_argument("--seed", type=int, help="the sensor noise's seed in every controller's run "
                        "(default: the scenario's; the noise-free scenarios do not change)")
    parser.add_argument("--check", action="store_true")
    parser.add_argument("--json")
    parser.add_argument("--quiet", action="store_true", help="only the failing bars and the summary")
    parser.add_argument("--table", nargs="+", metavar="LABEL=FILE",
                        help="print the markdown table of earlier runs' --json files and exit")
    parser.add_argument("--detail", metavar="LABEL", help="the --table run whose IAE and TV are shown")
    parser.add_argument("--write-mpc-baselines", metavar="FILE",
                        help=f"run the MPC at {MPC_ITERATIONS} iterations per step on the cases (--case, --seed), "
                        f"store its metrics in FILE for later checks of this build ({MPC_BASELINES_ENV}) and exit")
    args = parser.parse_args()
    if args.table:
        runs = {}
        for item in args.table:
            label, _, path = item.partition("=")
            with open(path) as f:
                runs[label] = json.load(f)
        print(markdown_table(runs, args.detail))
        return 0
    adaptive = {**ADAPTIVE, **parse_settings(args.set)}
    cases = [c for c in CASES if not args.case or any(s in c.label for s in args.case)]
    if args.write_mpc_baselines:
        return write_mpc_baselines(args.write_mpc_baselines, cases, args.seed)
    results = []
    for case in cases:
        r = check_case(case, adaptive, args.budget_us, args.deterministic, args.mpc_deterministic or None, args.seed)
        results.append(r)
        failed = sum(not b.ok for b in r.bars)
        print(f"{case.label}: {len(r.bars) - failed} of {len(r.bars)} bars met"
              f" ({r.median_iterations:g} iterations per step, median)")
        for b in r.bars:
            if not args.quiet or not b.ok:
                print(f"  {'ok  ' if b.ok else 'FAIL'} {b.what}: {b.value:.4g} (bound {b.bound:.4g})")
        sys.stdout.flush()
    total = sum(len(r.bars) for r in results)
    failed = sum(not b.ok for r in results for b in r.bars)
    print(f"settings {adaptive or 'defaults'}, budget {args.budget_us:g} us"
          f"{f', deterministic {args.deterministic} iterations' if args.deterministic else ''}"
          f"{f', noise seed {args.seed}' if args.seed is not None else ''}: "
          f"{total - failed} of {total} bars met")
    if args.json:
        with open(args.json, "w") as f:
            json.dump([{"case": r.case.label, "bars": [b.__dict__ for b in r.bars]} for r in results], f, indent=1)
    return 1 if args.check and failed else 0


if __name__ == "__main__":
    sys.exit(main())
