"""Issue 15's bars at the time budgets themselves, 20 ms and 2 ms (test_control_bars.py holds them
at a fixed iteration count): the adaptive controller runs on the clock, its baselines as there
(the MPC at control_bars.MPC_ITERATIONS Ipopt iterations per step, from ctest's store of those
runs), so that only the controller under test sees the clock. ctest runs this file alone
(ControlBars.TimedAtTheBudgets, label timing, RUN_SERIAL); pytest's own collection skips it (its
name), so the main suite stays clockless.

The cases (TIMED_CASES): every registered case at 20 ms, all but the manipulator's at 2 ms. On
the MSD and the dc-motor a run's bars follow the iterations a step gets: runs at 20 ms on one
machine agree to the printed digits (most steps stop on the gain tolerance before the budget,
after a median of 199-578 iterations on the MSD, 209-321 on the dc-motor's regulation,
1979-2185 on its servo; stop 33), runs at 2 ms within 6 % (msd-servo's IAE 0.750-0.849 of the
tuned PID's). The two tanks' runs at
20 ms agree within 0.2 % (the scenarios' 300 iterations per step), at 2 ms within 5 % (IAE
0.978-1.029 and 0.857-0.875 of the tuned PID's; stop 46, with the preset's horizon of 20 there).
The manipulator runs at 20 ms only. With the quadratic error term of stop 32 its closed loop
amplified rounding and timing from run to run (at 20 ms joint 2's input TV on regulation
0.84-0.95 x its bound in six runs, 1.62 x in a fresh-clone CI run, 2.55 x in a table run). With
the pseudo-Huber term of stop 33 (stop 34: nine runs at 20 ms, 10 ms and 40 ms and on the other
two builds, nine at 2 ms, 1.6 ms and 4 ms and on the build without FMA contraction, `--case
manipulator --mpc-deterministic`):
  - at 20 ms its runs on this machine agree within 0.01 of a bound in every bar but joint 2's
    settling (which step enters the 2 % band); the runs for a slower machine (10 ms, no ISA
    flags) move joint 2's input TV from [2.5, 0.5] (below). Its entries hold those runs.
  - at 2 ms its runs met 24 to 34 of its 37 bars, with the iterations a step got: the median
    moved from 31 to 52 between runs at 2 ms (this machine's cost per iteration moved that day:
    10.0-16.5 us in five msd-servo runs, against 8.7-9.3 us in stop 33), and with it the joint-2
    chatter: regulation's joint-1 late error 0.10-3.29 x its bound, joint 2's input TV from
    [2.5, 0.5] 1.51-3.45 x. Over the five runs that got at least 42 iterations (those of
    machines within SPEED_RANGE) the rule below would still accept 3.70 and 4.30 x there,
    which tests nothing; the runs are evidence for docs/results.md's table.

What a budget buys depends on the machine: one iteration costs SPEED_REFERENCE_US here (the 2-core
AMD EPYC of docs/results.md's runs, the other core busy; `median_us_per_iteration` below). The
bars were measured at budgets that stand for machines within SPEED_RANGE of it (a machine 1.25 x
slower gets at 2 ms what this one gets at 1.6 ms); where this machine's cost per iteration is
outside a budget's range its check skips, naming the measured cost. Below that range the bars
move (stop 32: at 0.7 ms here the dc-motor's servo ended 1.004 x the tuned PID's IAE; at 1 ms its two
servo cases 0.96 and 0.93 x).

TIMED_MISSED: the bars each budget misses, or meets with less room than the runs' spread, with the
largest value / bound accepted, by test_control_bars.py's rule (largest value / bound over the runs
plus their spread, rounded up to the next 0.05 that leaves at least 0.01). The comments give the
value / bound at each measured budget (`tools/control_bars.py --case C --budget-us B
--mpc-deterministic`). The tanks' runs include one on each of the other two rounding builds of
test_control_bars.py (no ISA flags; no FMA contraction) at 20 ms and the one without FMA
contraction at 2 ms (without ISA flags an iteration costs twice as much, outside SPEED_RANGE)."""
from __future__ import annotations

import importlib.util
import math
import statistics
import sys

import pytest

import pinnpid
from conftest import SOURCE_DIR

spec = importlib.util.spec_from_file_location("control_bars", SOURCE_DIR / "tools" / "control_bars.py")
control_bars = importlib.util.module_from_spec(spec)
sys.modules[spec.name] = control_bars   # its dataclasses look their module up
spec.loader.exec_module(control_bars)

# budget [us] -> the cases run there; the manipulator's bars at 2 ms follow the iterations a step
# gets (docstring): its runs there are docs/results.md's table.
TIMED_CASES = {
    20000.0: control_bars.CASES,
    2000.0: [c for c in control_bars.CASES if not c.scenario.startswith("manipulator")],
}
SPEED_REFERENCE_US = 8.8  # one optimiser iteration on msd-servo here (median; docstring)
# budget [us] -> (fastest, slowest) machine, as its cost per iteration / SPEED_REFERENCE_US, that
# the runs behind TIMED_MISSED stand for (runs at budget / factor on this machine)
SPEED_RANGE = {20000.0: (0.0, 2.0), 2000.0: (0.5, 1.25)}

TIMED_MISSED = {
    20000.0: {  # runs (stop 33, the tanks' stop 46): two table runs and one with the MPC's 10 iterations at 20 ms, one at 10 ms
        # The manipulator's nine runs (stop 34; docstring): joint 2's settling 0.85 x its bound
        # in eight runs, 0.30 in the one at 40 ms; IAE 0.982-0.984.
        "manipulator-regulation": {"settling x1 seg 0": 1.45},
        # Joint 2's settling 1.048 in stop 34's nine runs (4.4 s against 1.2 x the MPC's 3.5 s,
        # with the registered x0's 2 % band, 0.03 rad); with the run's own, 0.01 rad, 0.942 in
        # stop 40's two table runs (5.2 s against 1.2 x the MPC's 4.6 s), kept at stop 34's
        # allowance: no run at 10 ms or without ISA flags measured it yet. Its input TV 0.54-0.59
        # at 20 and 40 ms, 1.10 and 1.97 at 10 ms, 2.00 without ISA flags.
        "manipulator-regulation from [2.5, 0.5, 0, 0]": {"settling x1 seg 0": 1.1, "input TV u1": 3.5},
        # Joint 2's input TV 1.57-1.65; its first settling 0.85 x (0.30 at 40 ms), its last 0 (in
        # the band throughout) and 0.83 x without ISA flags; IAE 0.894-0.895.
        "manipulator-servo": {"settling x1 seg 0": 1.45, "settling x1 seg 4": 1.7, "input TV u1": 1.75},
        # The second step's late error 1.0003 (three runs), 0.992 at 10 ms; IAE 0.863-0.879.
        "msd-servo from [0.8, 0]": {"late error x0 seg 1": 1.05},
        # The tanks with the preset's horizon of 20 (stop 46: two runs at 20 ms, one at 10 ms, one
        # on each other rounding build at 20 ms): two-tank-levels' IAE 0.990 (three runs), 0.990,
        # 0.989, met with the room (with 10 steps, stop 33: 1.012-1.013); two-tank-disturbance's
        # IAE 0.876 in all five, its late error after the inflow 2.033 (four runs), 2.035.
        "two-tank-disturbance": {"late error x0 seg 1": 2.05},
    },
    2000.0: {  # runs (stop 33, the tanks' stop 46): two table runs and one with the MPC's 10 iterations at 2 ms, one at 1.6 ms, one at 4 ms
        # The first step's late error 0.579, 0.627, 0.599, 0.623, 0.794 at 4 ms; IAE 0.750-0.849.
        "msd-servo": {"late error x0 seg 0": 1.05},
        # The second step's late error 0.833, 0.832, 0.825, 0.801, 0.992 at 4 ms; IAE 0.80-0.88.
        "msd-servo from [0.8, 0]": {"late error x0 seg 1": 1.2},
        # The dc-motor meets every bar with the room (servo IAE 0.830-0.880).
        # The tanks with the preset's horizon of 20 (stop 46: four runs at 2 ms, one at 1.6 ms,
        # one at 4 ms, one without FMA contraction at 2 ms): two-tank-levels' IAE 1.025, 1.025,
        # 1.029, 0.979, 0.994, 0.990, 0.978 (with 10 steps, stop 33: 1.012-1.047). (The build
        # without ISA flags runs about half the iterations at 2 ms, a machine 2 x slower, outside
        # SPEED_RANGE, where this check skips.)
        "two-tank-levels": {"IAE <= tuned": 1.1},
        # IAE 0.857-0.875: met with the room. The late error after the inflow 2.037, 2.034, 2.024,
        # 2.040, 2.069 at 4 ms, 2.032 (with 10 steps 2.031-2.032).
        "two-tank-disturbance": {"late error x0 seg 1": 2.15},
    },
}


def median_us_per_iteration(result: dict) -> float:
    """One optimiser iteration's cost on this machine: the median over the steps of a timed
    run_scenario result of compute_us / iterations."""
    costs = [us / it for us, it in zip(result["compute_us"], result["iterations"]) if it > 0 and math.isfinite(us)]
    return statistics.median(costs)


@pytest.fixture(scope="module")
def speed() -> float:
    """This machine's cost per iteration / SPEED_REFERENCE_US: the best of three runs of
    msd-servo at 20 ms (1 s each). The first run in a process is sometimes slower by itself
    (measured in the pytest process on the idle machine: 12.5 and 14.2 us against 8.7-9.3 in the
    runs after it), which once made the 2 ms checks skip in CI."""
    runs = [pinnpid.run_scenario("msd-servo", "adaptive", budget_us=20000.0) for _ in range(3)]
    return min(median_us_per_iteration(r) for r in runs) / SPEED_REFERENCE_US


@pytest.fixture(scope="module")
def mpc_baselines() -> control_bars.MpcBaselines:
    """The clockless MPC runs, from ctest's store (ControlBars.ExactModelMpcBaselines, run beside
    other tests) or else run here once per case for both budgets."""
    return control_bars.mpc_baselines_from_environment()


def test_every_timed_case_is_named() -> None:
    assert sorted(TIMED_MISSED) == sorted(SPEED_RANGE) == sorted(TIMED_CASES)
    for budget_us, cases in TIMED_CASES.items():
        assert cases and {c.label for c in cases} >= set(TIMED_MISSED[budget_us])


@pytest.mark.parametrize("case, budget_us", [
    pytest.param(c, budget_us, id=f"{c.label}-{budget_us:g}")
    for budget_us in sorted(TIMED_CASES, reverse=True) for c in TIMED_CASES[budget_us]])
def test_the_default_meets_its_bars_at_the_budget(case: control_bars.Case, budget_us: float, speed: float,
                                                  mpc_baselines: control_bars.MpcBaselines) -> None:
    fastest, slowest = SPEED_RANGE[budget_us]
    if not fastest <= speed <= slowest:
        pytest.skip(f"one iteration costs {speed:.2f} x the {SPEED_REFERENCE_US} us the {budget_us / 1000:g} ms "
                    f"bars were measured for ({fastest:g}-{slowest:g} x): another machine's budget")
    result = control_bars.check_case(case, {}, budget_us, 0, mpc_deterministic=True, mpc_baselines=mpc_baselines)
    where = f"{case.label} at {budget_us / 1000:g} ms ({result.median_iterations:g} iterations per step, median)"
    assert not control_bars.failures(result, TIMED_MISSED[budget_us].get(case.label, {}), where)
