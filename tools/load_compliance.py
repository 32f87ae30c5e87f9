#!/usr/bin/env python3
"""Budget compliance of the adaptive controller while both cores are kept busy.

For each budget B (1 ms and 20 ms by default) runs `pinnpid-sim --scenario
manipulator-regulation --controller adaptive --preset paper --budget-us B` twice while `stress-ng --cpu N`
keeps every core busy (bounded by its own --timeout): as an ordinary process back to back
(pinnpid-sim's default: the next step starts when the plant has advanced), as an ordinary process
paced at a period (`--period-us`, 5 B by default: it sleeps between steps, as a deployed loop
does), and paced with `--realtime` (SCHED_FIFO, pinned, memory locked), so that the last two
differ only by the real-time setup. Prints the step's wall time (the controller's own budget
clock) as p99 and max multiples of B, and its thread CPU time.

    .venv/bin/python tools/load_compliance.py [--budgets-us 1000,20000] [--check] [--sim PATH]

--check (ctest: LoadCompliance.RealtimeModeKeepsTheBudgetUnderLoad) fails unless the real-time
runs meet p99 <= 1.05 B and max <= 1.5 B (the max in thread CPU time where the slowest step is
shown descheduled by more than 0.5 B, as in the controller's timing tests); a run that misses is
run once more (inside a KVM guest the host can take the vCPU away whatever the guest's
scheduling), and both are printed. Exits 77 (ctest:
skipped) where stress-ng is missing or this process may not use SCHED_FIFO, saying which.
"""
from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SKIP_CODE = 77
P99_BOUND, MAX_BOUND = 1.05, 1.5


@dataclass
class Compliance:
    p99: float
    max: float
    cpu_p99: float
    cpu_max: float

    def descheduled(self) -> bool:
        """The slowest step lost more than 0.5 B of wall time off the CPU: its CPU time is at
        most cpu_max, so it spent at least max - cpu_max descheduled."""
        return self.max - self.cpu_max > 0.5

    def meets(self) -> bool:
        # As in the other timing tests: a step shown descheduled by more than 0.5 B is held to
        # the max bound in CPU time. Inside a KVM guest nothing, SCHED_FIFO included, stops the
        # host from taking the vCPU away, and the guest may not see it as steal time.
        slowest = self.cpu_max if self.descheduled() else self.max
        return self.p99 <= P99_BOUND and slowest <= MAX_BOUND

    def __str__(self) -> str:
        return (f"wall p99 {self.p99:.3f} B, max {self.max:.3f} B (thread CPU p99 {self.cpu_p99:.3f} B, "
                f"max {self.cpu_max:.3f} B)")


def run(sim: Path, budget_us: float, period_us: float, realtime: bool) -> Compliance:
    # The paper preset, with which docs/reliability.md measured it (one budget scheduler for all).
    command = [str(sim), "--scenario", "manipulator-regulation", "--controller", "adaptive", "--preset", "paper",
               "--budget-us", f"{budget_us:g}", "--json"]
    if period_us > 0:
        command += ["--period-us", f"{period_us:g}"]
    if realtime:
        command.append("--realtime")
    finished = subprocess.run(command, capture_output=True, text=True)
    if finished.returncode != 0:
        raise SystemExit(f"{' '.join(command)} failed ({finished.returncode}): {finished.stderr.strip()}")
    metrics = json.loads(finished.stdout)
    wall, cpu = metrics["compute_us"], metrics["compute_cpu_us"]
    return Compliance(wall["p99"] / budget_us, wall["max"] / budget_us, cpu["p99"] / budget_us,
                      cpu["max"] / budget_us)


def realtime_refusal(sim: Path) -> str:
    """Why pinnpid-sim --realtime cannot run here, or '' if it can."""
    probe = subprocess.run([str(sim), "--scenario", "msd-servo", "--controller", "fixed", "--realtime",
                            "--period-us", "1", "--json"], capture_output=True, text=True)
    return probe.stderr.strip() if probe.returncode == 3 else ""


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--budgets-us", default="1000,20000")
    parser.add_argument("--period-factor", type=float, default=5.0, help="pace period as a multiple of the budget")
    parser.add_argument("--sim", type=Path, default=ROOT / "build" / "pinnpid-sim")
    parser.add_argument("--check", action="store_true", help="assert the real-time bounds")
    args = parser.parse_args()
    stress = shutil.which("stress-ng")
    if stress is None:
        print("skipped: stress-ng is not installed (tools/setup.sh installs it)")
        return SKIP_CODE
    refusal = realtime_refusal(args.sim)
    if refusal:
        print(f"skipped: this process may not run in real-time mode here: {refusal}")
        return SKIP_CODE
    cores = os.cpu_count() or 2
    failed = False
    for budget_us in (float(b) for b in args.budgets_us.split(",")):
        period_us = args.period_factor * budget_us
        # Bounded by its own timeout, whatever happens to this script.
        seconds = int(3 * 200 * period_us / 1e6) + 30
        load = subprocess.Popen([stress, "--cpu", str(cores), "--timeout", f"{seconds}s", "--quiet"])
        try:
            back_to_back = run(args.sim, budget_us, 0.0, realtime=False)
            paced = run(args.sim, budget_us, period_us, realtime=False)
            realtime = run(args.sim, budget_us, period_us, realtime=True)
            print(f"budget {budget_us / 1e3:g} ms, {cores} cores busy:\n"
                  f"  ordinary process, back to back:   {back_to_back}\n"
                  f"  ordinary process, {period_us / 1e3:g} ms period: {paced}\n"
                  f"  --realtime, {period_us / 1e3:g} ms period:       {realtime}", flush=True)
            if args.check and not realtime.meets():
                again = run(args.sim, budget_us, period_us, realtime=True)
                print(f"  --realtime, run once more after a miss: {again}", flush=True)
                failed = failed or not again.meets()
        finally:
            load.terminate()
            load.wait()
    if args.check:
        print(f"real-time bounds p99 <= {P99_BOUND} B, max <= {MAX_BOUND} B: {'missed' if failed else 'met'}")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
