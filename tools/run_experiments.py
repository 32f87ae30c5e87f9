#!/usr/bin/env python3
"""Every closed-loop experiment of the paper, rerun against the CVODE plant, with plots and a summary.

    .venv/bin/python tools/run_experiments.py [--out results] [--sim build/pinnpid-sim] [--quick]

For each scenario of `pinnpid-sim` it runs the controllers below, writes
`OUT/<scenario>/<label>/{trajectory.csv,metrics.json}`, draws `OUT/<scenario>/scenario.png`
(and the Nyquist figures of the MSD gain runs), runs the per-step budget sweep on
manipulator-servo and msd-servo (`OUT/budget_sweep_<scenario>.{json,png}`), and writes
`OUT/summary.json` and `OUT/summary.md` (the tables of the README). --quick runs only
manipulator-servo and msd-servo without the sweep.

Controllers (labels; every adaptive-* but adaptive-offset-free runs --preset paper, the paper's
formulation, which these tables reproduce):
    fixed              the paper's fixed-gain PID (the same PID law, gains never adapted)
    tuned              the same PID law with the grid-tuned gains (tools/tune_fixed_pid.py)
    adaptive-held-mu1  AdaptivePid as the paper states it: one gain vector over the horizon, mu = 1
    adaptive-mu1       AdaptivePid, per-step gains, the paper's mu = 1
    adaptive-held      AdaptivePid, one gain vector over the horizon, mu = 0.01
    adaptive           AdaptivePid, the paper preset: per-step gains, mu = 0.01
    adaptive-offset-free  AdaptivePid with the default preset, offset-free (README, "Control quality")
    pinn-mpc           problem (P3) on the PINN, Ipopt (NKFB22's method)
    nominal-mpc        problem (P3) on the plant's own equations, Ipopt (the model-based bound)
    adaptive-estimator (msd-servo, msd-servo-stable) AdaptivePid on its state estimator's
                       estimate (--estimator 0.02,0.02) with mu = 1e-3
All run at the default per-step budget (10 % of dT = 20 ms) on the default models.
"""
from __future__ import annotations

import argparse
import json
import math
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent

PAPER = ["--controller", "adaptive", "--preset", "paper"]
CONTROLLERS: dict[str, list[str]] = {
    "fixed": ["--controller", "fixed"],
    "tuned": ["--controller", "tuned"],
    "adaptive-held-mu1": [*PAPER, "--gain-schedule", "held", "--mu", "1"],
    "adaptive-mu1": [*PAPER, "--mu", "1"],
    "adaptive-held": [*PAPER, "--gain-schedule", "held"],
    "adaptive": PAPER,
    "adaptive-offset-free": ["--controller", "adaptive", "--preset", "offset-free"],
    "pinn-mpc": ["--controller", "pinn-mpc"],
    "nominal-mpc": ["--controller", "nominal-mpc"],
}
# Scenario-specific runs, after those above: the adaptive controller on the estimate of its
# state estimator (AdaptivePidSettings::estimator) instead of the raw noisy measurement, with
# mu = 1e-3 so that the integral gain can hold the input the spring needs (README).
ESTIMATOR = [*PAPER, "--estimator", "0.02,0.02", "--mu", "0.001"]
EXTRA_CONTROLLERS: dict[str, dict[str, list[str]]] = {
    "msd-servo": {"adaptive-estimator": ESTIMATOR},
    "msd-servo-stable": {"adaptive-estimator": ESTIMATOR},
}
PLOTTED = ["fixed", "tuned", "adaptive-mu1", "adaptive", "adaptive-offset-free", "pinn-mpc", "nominal-mpc",
           "adaptive-estimator"]
SCENARIOS = [
    "manipulator-regulation",
    "manipulator-servo",
    "msd-servo",
    "msd-servo-stable",
    "msd-frozen-disturbance",
    "msd-frozen-disturbance-stable",
]
SWEEP_SCENARIOS = ["manipulator-servo", "msd-servo"]
SWEEP_BUDGETS_MS = [0.5, 1.0, 2.0, 5.0, 10.0, 20.0]
SWEEP_CONTROLLERS = ["adaptive", "pinn-mpc"]


def run_sim(sim: Path, args: list[str]) -> dict:
    """Runs pinnpid-sim with --json and returns its metrics object."""
    done = subprocess.run([str(sim), *args, "--json"], capture_output=True, text=True, check=False)
    if done.returncode != 0:
        raise RuntimeError(f"{sim} {' '.join(args)} failed:\n{done.stderr}")
    return json.loads(done.stdout.strip().splitlines()[-1])


def plot(script: str, args: list[str]) -> None:
    subprocess.run([sys.executable, str(ROOT / "tools" / script), *args], check=True)


def fmt(value: float | None, digits: int = 3) -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "-"
    return f"{value:.{digits}g}"


def summary_rows(scenario: str, results: dict[str, dict]) -> list[str]:
    """Markdown table rows for one scenario."""
    lines = [
        f"\n### {scenario}\n",
        "| controller | IAE | settling time per step [s] | overshoot (max) | steady-state error (last step) "
        "| max error from 5 s after each step | late error per step | input total variation "
        "| compute median / p99 [ms] | statuses |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for label, m in results.items():
        coords = m["coordinates"]
        iae = " / ".join(fmt(c["iae"]) for c in coords)
        settling = " / ".join("[" + ", ".join(fmt(s) for s in c["settling_time_s"]) + "]" for c in coords)
        overshoot = " / ".join(fmt(max((o for o in c["overshoot"] if o is not None), default=None)) for c in coords)
        sse = " / ".join(fmt(c["steady_state_error"][-1], 2) for c in coords)
        after5 = " / ".join("[" + ", ".join(fmt(e, 2) for e in c["max_error_after_5s"]) + "]" for c in coords)
        late = " / ".join("[" + ", ".join(fmt(e, 2) for e in c["late_error"]) + "]" for c in coords)
        variation = " / ".join(fmt(v) for v in m["input_total_variation"])
        compute = f"{fmt(m['compute_us']['median'] / 1e3)} / {fmt(m['compute_us']['p99'] / 1e3)}"
        shares = ", ".join(f"{k} {v:.0%}" for k, v in sorted(m["status_share"].items(), key=lambda kv: -kv[1]))
        extra = ""
        if "min_stability_margin" in m:
            extra = f"; margin min {fmt(m['min_stability_margin'])}, mean crossover {fmt(m['mean_crossover_rad_s'])} rad/s"
        lines.append(f"| {label} | {iae} | {settling} | {overshoot} | {sse} | {after5} | {late} | {variation} "
                     f"| {compute} | {shares}{extra} |")
    return lines


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", type=Path, default=ROOT / "results")
    parser.add_argument("--sim", type=Path, default=ROOT / "build" / "pinnpid-sim")
    parser.add_argument("--quick", action="store_true", help="two scenarios, no budget sweep")
    args = parser.parse_args(argv)
    if not args.sim.exists():
        print(f"run_experiments: {args.sim} not found (build first: tools/test.sh or tools/demo.sh)", file=sys.stderr)
        return 2
    scenarios = SWEEP_SCENARIOS if args.quick else SCENARIOS
    summary: dict[str, dict] = {"scenarios": {}, "sweeps": {}}
    markdown = ["## Closed-loop experiments (generated by tools/run_experiments.py)"]
    for scenario in scenarios:
        results: dict[str, dict] = {}
        for label, flags in {**CONTROLLERS, **EXTRA_CONTROLLERS.get(scenario, {})}.items():
            out_dir = args.out / scenario / label
            print(f"{scenario} / {label} ...", flush=True)
            results[label] = run_sim(args.sim, ["--scenario", scenario, *flags, "--out", str(out_dir)])
        summary["scenarios"][scenario] = results
        markdown += summary_rows(scenario, results)
        plot("plot_scenario.py", [str(args.out / scenario / label) for label in PLOTTED if label in results]
             + ["--out", str(args.out / scenario / "scenario.png"), "--title", scenario])
    if not args.quick:
        for scenario in SWEEP_SCENARIOS:
            points = []
            for controller in SWEEP_CONTROLLERS:
                for budget in SWEEP_BUDGETS_MS:
                    print(f"sweep {scenario} / {controller} / {budget} ms ...", flush=True)
                    m = run_sim(args.sim, ["--scenario", scenario, *CONTROLLERS[controller],
                                           "--budget-us", str(budget * 1e3)])
                    points.append({"controller": controller, "budget_ms": budget,
                                   "iae": [c["iae"] for c in m["coordinates"]],
                                   "compute_p99_ms": m["compute_us"]["p99"] / 1e3,
                                   "compute_max_ms": m["compute_us"]["max"] / 1e3,
                                   "compute_cpu_p99_ms": m["compute_cpu_us"]["p99"] / 1e3,
                                   "compute_cpu_max_ms": m["compute_cpu_us"]["max"] / 1e3})
            sweep = {"scenario": scenario, "points": points}
            path = args.out / f"budget_sweep_{scenario}.json"
            path.write_text(json.dumps(sweep, indent=1) + "\n")
            plot("plot_budget_sweep.py", [str(path)])
            summary["sweeps"][scenario] = sweep
            markdown += [f"\n### Budget sweep, {scenario} (IAE summed over the controlled coordinates; "
                         "compute p99 / max per step [ms], wall; thread CPU)\n",
                         "| budget [ms] | " + " | ".join(SWEEP_CONTROLLERS) + " |",
                         "| --- |" + " --- |" * len(SWEEP_CONTROLLERS)]
            for budget in SWEEP_BUDGETS_MS:
                cells = []
                for controller in SWEEP_CONTROLLERS:
                    p = next(q for q in points if q["controller"] == controller and q["budget_ms"] == budget)
                    cells.append(f"{fmt(sum(p['iae']))} ({fmt(p['compute_p99_ms'])} / {fmt(p['compute_max_ms'])}; "
                                 f"{fmt(p['compute_cpu_p99_ms'])} / {fmt(p['compute_cpu_max_ms'])})")
                markdown.append(f"| {budget:g} | " + " | ".join(cells) + " |")
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "summary.json").write_text(json.dumps(summary, indent=1) + "\n")
    (args.out / "summary.md").write_text("\n".join(markdown) + "\n")
    print(f"wrote {args.out / 'summary.md'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
