"""tools/control_bars.py: the bars of issue 15 that the default (`offset-free`) preset meets, held with the
committed models at a fixed iteration count (deterministic: the timed bars at 20 ms and 2 ms are
docs/results.md's table, which a loaded CI machine cannot reproduce), and the table it prints.

The bars a case misses today are named with how far off they are, so that a regression there
fails too and a fix shows up as a bar to move into the met ones."""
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

# case -> {bar name prefix: the largest value / bound accepted for a bar missed today, and why}.
MISSED = {
    # Every bar, the Routh-Hurwitz margin included (measured: IAE 0.82x the tuned PID's, late
    # errors 0.55-0.75x their bounds, the settling bars one 0.2 s step inside).
    "msd-servo-stable": {},
    # The grid-tuned PID was chosen on this scenario for IAE; (P6) weighs e^2: 852 against 789.
    # At 100 iterations per step the third level step ends 0.17 cm off against the SIMC PID's
    # 0.087 (at the 0.5 s budget, with the scenario's 300 iterations, 0.078: docs/results.md).
    "two-tank-levels": {"IAE <= tuned": 1.15, "late error x0 seg 2": 2.5},
}


@pytest.mark.parametrize("label", sorted(MISSED))
def test_the_default_preset_meets_its_bars(label: str) -> None:
    case = next(c for c in control_bars.CASES if c.label == label)
    try:
        result = control_bars.check_case(case, {}, 20000.0, ITERATIONS)  # no settings: the defaults
    except ValueError as error:
        if "needs the Ipopt baselines" not in str(error):
            raise
        pytest.skip(f"the settling bars compare with the exact-model MPC, absent here: {error}")
    assert len(result.bars) >= 4
    for bar in result.bars:
        allowed = [ratio for prefix, ratio in MISSED[label].items() if bar.what.startswith(prefix)]
        if allowed:
            assert bar.value <= allowed[0] * bar.bound, f"{label}: {bar.what}: {bar.value:.4g} (bound {bar.bound:.4g})"
        else:
            assert bar.ok, f"{label}: {bar.what}: {bar.value:.4g} (bound {bar.bound:.4g})"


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
