"""tools/control_bars.py: the bars of issue 15 on every registered case, held with the committed
models at a fixed iteration count (deterministic, the MPC too: the timed bars at 20 ms and 2 ms
are docs/results.md's table, which a loaded CI machine cannot reproduce), and the table it prints.

A bar that is missed today, or met with less room than rounding can take, is named with the
largest value / bound accepted, so that a regression there fails too and a fix shows up as a bar
to move into the met ones. Every other bar must be met.

The accepted ratios come from three builds of the same code on one machine, which differ only in
rounding: the default (-march=x86-64-v3, FMA contraction), one without ISA flags (SSE2, no FMA)
and one with -ffp-contract=off beside -march=x86-64-v3. On the MSD and the dc-motor every bar's
value agrees to 1e-6 between them. On the manipulator and the two tanks the closed loop
amplifies the rounding over its 100 optimiser iterations per step and its hundreds of steps:
joint 2's input TV on manipulator-regulation 0.93, 1.37 and 0.88 x its bound, the two tanks'
third level step's late error 0.48, 0.41 and 0.26 x. Such values do not carry from one build to
the next: their bounds below only catch a regression beyond what rounding alone does, and the
timed table of docs/results.md is the evidence for them. Each ratio is the largest build's value / bound plus the builds' spread (largest - smallest),
rounded up to the next 0.05 that leaves at least 0.01; a bar whose sum stays below 1 must be
met."""
from __future__ import annotations

import importlib.util
import sys

import pytest

from conftest import SOURCE_DIR

spec = importlib.util.spec_from_file_location("control_bars", SOURCE_DIR / "tools" / "control_bars.py")
control_bars = importlib.util.module_from_spec(spec)
sys.modules[spec.name] = control_bars   # its dataclasses look their module up
spec.loader.exec_module(control_bars)

ITERATIONS = 100  # per step, deterministic (as tools/control_bars.py --deterministic 100)

# case -> {bar name prefix: the largest value / bound accepted}; the comments give the three
# builds' value / bound (default, no ISA flags, no FMA contraction).
MISSED = {
    # (P6) weighs e^2 and u^2, the tuned PID was chosen for IAE at the gain box's edge: 1.056,
    # 1.060, 1.057. Joint 2's input TV 0.927, 1.370, 0.879.
    "manipulator-regulation": {"IAE <= tuned": 1.1, "input TV u1": 1.9},
    # The start's swing: IAE 1.064, 1.086, 1.075; joint 1's settling 0.94, 0.83, 0.83 and joint
    # 2's late error 0.95, 0.69, 0.45 (met on all three, not with the spread's room); joint 2's
    # settling 1.2, 1.4, 1.4 s against 1.2 x the MPC's 1.0 s; its input TV 1.233, 1.206, 1.223.
    "manipulator-regulation from [1, -1, 0, 0]": {"IAE <= tuned": 1.15, "settling x0 seg 0": 1.1,
                                                  "late error x1 seg 0": 1.5, "settling x1 seg 0": 1.35,
                                                  "input TV u1": 1.3},
    # IAE 1.033 on all three; joint 2 settles two steps late (4.6 s against 4.2 s); input TV
    # 2.598, 2.692, 2.628.
    "manipulator-regulation from [2.5, 0.5, 0, 0]": {"IAE <= tuned": 1.05, "settling x1 seg 0": 1.15,
                                                     "input TV u1": 2.8},
    # Joint 2's settling after the last step 0.8, 1.4, 0.8 s against 1.2 x the MPC's 0.96, 0.96,
    # 0.72 s (the MPC's moves with rounding too; met on one build); its input TV 1.752, 2.031, 1.723.
    "manipulator-servo": {"settling x1 seg 4": 2.1, "input TV u1": 2.35},
    "msd-servo": {},
    "msd-servo from [0.8, 0]": {},
    # Every bar, the Routh-Hurwitz margin included (min 0.0075 on the default build with the
    # barrier's ramp ending at 0.1; 0.0130, 0.0123, 0.0137 on the three builds before).
    "msd-servo-stable": {},
    # Every bar since the preset's mu is dT/2 x R (2.5e-6 here; 1e-3 before, which held Kp
    # down): the IAEs 0.842, 0.889, 0.849 of the tuned PID's on regulation, 0.964 and 0.927 on
    # the servo cases, the same to 1e-6 on the three builds.
    "dc-motor-regulation": {},
    "dc-motor-regulation from [1, 0, 0, 0]": {},
    "dc-motor-regulation from [-1.5, 0, 0, 0]": {},
    "dc-motor-servo": {},
    "dc-motor-servo from [1, 0, 0, 0]": {},
    # The grid-tuned PID was chosen on this scenario for IAE: 1.045, 1.044, 1.044. The third
    # level step ends 0.48, 0.41, 0.26 x the SIMC PID's late error (met with the room).
    "two-tank-levels": {"IAE <= tuned": 1.1},
    # The bias's change detector follows the inflow (without it 2.80 x), but the 50 s horizon
    # sees little of the upper tank's lag and the level undershoots (IAE 163 at the horizon of
    # 20): IAE 1.275, 1.274, 1.275; the late error after the inflow step 2.63, 2.61, 2.54 x the
    # SIMC PID's (0.037 cm against 0.014).
    "two-tank-disturbance": {"IAE <= tuned": 1.3, "late error x0 seg 1": 2.75},
}


def test_every_registered_case_is_checked() -> None:
    assert sorted(MISSED) == sorted(c.label for c in control_bars.CASES)


@pytest.mark.parametrize("label", sorted(MISSED))
def test_the_default_preset_meets_its_bars(label: str) -> None:
    case = next(c for c in control_bars.CASES if c.label == label)
    try:
        result = control_bars.check_case(case, {}, 20000.0, ITERATIONS)  # no settings: the defaults
    except ValueError as error:
        if "needs the Ipopt baselines" not in str(error):
            raise
        pytest.skip(f"the settling bars compare with the exact-model MPC, absent here: {error}")
    assert len(result.bars) >= 3  # IAE, a late error, an input TV at least
    assert not control_bars.failures(result, MISSED[label], label)


def test_the_table_counts_bars_per_run_and_refuses_other_cases() -> None:
    def run(case: str, oks: list[bool]) -> dict:
        bars = [{"what": "IAE <= tuned fixed PID", "value": 2.0, "bound": 1.0, "ok": oks[0]},
                {"what": "input TV u0 <= 1.5 x fixed", "value": 1.0, "bound": 4.0, "ok": oks[1]},
                {"what": "input TV u1 <= 1.5 x fixed", "value": 3.0, "bound": 4.0, "ok": oks[2]}]
        return {"case": case, "bars": bars}

    a = [run("x", [False, True, True]), run("y", [True, True, True])]
    b = [run("x", [False, False, True]), run("y", [False, True, False])]
    lines = control_bars.markdown_table({"A": a, "B": b}, detail="B").splitlines()
    assert lines[0].startswith("| case | A | B | IAE B / tuned PID |")
    assert lines[2] == "| x | 2 / 3 | 1 / 3 | 2 / 1 | 3 / 4 |"   # the worst TV is u1's, 0.75 of its bound
    assert lines[-1] == "| all | 5 / 6 | 2 / 6 | | |"
    with pytest.raises(ValueError, match="B: other cases than A"):
        control_bars.markdown_table({"A": a, "B": b[:1]})
    with pytest.raises(ValueError, match="--detail C"):
        control_bars.markdown_table({"A": a}, detail="C")
