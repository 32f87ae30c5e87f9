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
amplified the rounding over its 100 optimiser iterations per step and its hundreds of steps
with the preset's quadratic error term of stop 32: joint 2's input TV on manipulator-regulation
0.93, 1.37 and 0.88 x its bound, the two tanks' third level step's late error 0.48, 0.41 and
0.26 x. With the pseudo-Huber error term of stop 33 their values agree to about 1e-3 of the
bound (joint 2's input TV from [2.5, 0.5] 1.565, 1.563, 1.563 x), but the exact-model MPC's
settling time, the bound of the settling bars, still moves (manipulator-servo's last step:
0.96, 0.96, 0.72 s). The bounds below only catch a regression beyond what rounding alone does,
and the timed table of docs/results.md is the evidence for the timed bars. Each ratio is the
largest build's value / bound plus the builds' spread (largest - smallest),
rounded up to the next 0.05 that leaves at least 0.01; a bar whose sum stays below 1 must be
met."""
from __future__ import annotations

import copy
import importlib.util
import json
import sys
from pathlib import Path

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
    # Every bar since the preset's error term is the pseudo-Huber with Q scaled by h / (2 d)
    # (stop 33): IAE 0.982 of the tuned PID's on all three builds (1.056-1.060 with e'Q e);
    # joint 2's input TV 0.631 (0.88-1.37).
    "manipulator-regulation": {},
    # IAE 0.983 (1.064-1.086 with e'Q e), joint 2's input TV 0.900 (1.21-1.23), joint 2's late
    # error 0.094 (0.45-0.95), both settlings 0.833.
    "manipulator-regulation from [1, -1, 0, 0]": {},
    # IAE 0.983 on all three (1.033); input TV 1.565, 1.563, 1.563 (2.60-2.69). Joint 2 settles
    # at 5.0 s, as joint 1 arrives at full torque, against 1.2 x the exact-model MPC's 5.0 s
    # (0.833; the fixed PID's 17.8 s), since the 2 % band is that of the run's own step, 0.01
    # rad (stop 40; the registered x0's 0.03 before: 4.6 s against 4.2, on all three builds).
    "manipulator-regulation from [2.5, 0.5, 0, 0]": {"input TV u1": 1.6},
    # Joint 2's settling after the last step 0.8 s on all three against 1.2 x the MPC's 0.96,
    # 0.96, 0.72 s (the MPC's moves with rounding); its input TV 1.769 on all three (1.72-2.03).
    "manipulator-servo": {"settling x1 seg 4": 1.4, "input TV u1": 1.8},
    "msd-servo": {},
    "msd-servo from [0.8, 0]": {},
    # Every bar, the Routh-Hurwitz margin included (min 0.0078, 0.0061, 0.0079 on the three
    # builds).
    "msd-servo-stable": {},
    # Every bar since the preset's mu is dT/2 x R (2.5e-6 x the error weight here; 1e-3 before,
    # which held Kp down): the IAEs 0.851, 0.890, 0.866 of the tuned PID's on regulation, 0.965
    # and 0.916 on the servo cases, the same to 1e-6 on the three builds.
    "dc-motor-regulation": {},
    "dc-motor-regulation from [1, 0, 0, 0]": {},
    "dc-motor-regulation from [-1.5, 0, 0, 0]": {},
    "dc-motor-servo": {},
    "dc-motor-servo from [1, 0, 0, 0]": {},
    # The grid-tuned PID was chosen on this scenario for IAE. With the preset's horizon of 20 on
    # the tanks (stop 46) 0.978, 0.995, 0.998: met on all three, with less room than their spread
    # (1.033 on all three with 10 steps; 1.044-1.045 with e'Q e). The third level step ends 0.21,
    # 0.19, 0.17 x the SIMC PID's late error.
    "two-tank-levels": {"IAE <= tuned": 1.05},
    # The bias's change detector follows the inflow (without it 2.80 x the tuned PID's IAE):
    # IAE 0.872 on all three (0.956 with 10 steps, 1.274-1.275 with e'Q e); the late error after
    # the inflow step 2.01 x the SIMC PID's on all three (0.028 cm against 0.014; 2.54-2.63 with
    # e'Q e).
    "two-tank-disturbance": {"late error x0 seg 1": 2.05},
}


def test_every_registered_case_is_checked() -> None:
    assert sorted(MISSED) == sorted(c.label for c in control_bars.CASES)


@pytest.fixture(scope="module")
def mpc_baselines() -> control_bars.MpcBaselines:
    return control_bars.mpc_baselines_from_environment()


@pytest.mark.parametrize("label", sorted(MISSED))
def test_the_default_preset_meets_its_bars(label: str, mpc_baselines: control_bars.MpcBaselines) -> None:
    case = next(c for c in control_bars.CASES if c.label == label)
    try:  # no settings: the defaults
        result = control_bars.check_case(case, {}, 20000.0, ITERATIONS, mpc_baselines=mpc_baselines)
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


def test_a_seed_is_the_sensor_noise_of_every_controllers_run(monkeypatch: pytest.MonkeyPatch) -> None:
    seeds = []
    original = control_bars.pinnpid.run_scenario

    def run_scenario(scenario: str, controller: str, **options) -> dict:
        seeds.append((controller, options.get("seed")))
        return original(scenario, controller, **options)

    monkeypatch.setattr(control_bars.pinnpid, "run_scenario", run_scenario)
    case = control_bars.Case("two-tank-disturbance")
    try:
        control_bars.check_case(case, {}, 20000.0, 2, seed=7)
    except ValueError as error:
        if "needs the Ipopt baselines" not in str(error):
            raise
        pytest.skip(f"the bars compare with the exact-model MPC, absent here: {error}")
    assert sorted(seeds) == [("adaptive", 7), ("fixed", 7), ("nominal-mpc", 7), ("tuned", 7)]
    # Without --seed every run keeps the scenario's noise (seed 1), and another seed is other noise.
    late = [original(case.scenario, "fixed", **extra)["metrics"]["coordinates"][0]["late_error"]
            for extra in ({}, {"seed": 1}, {"seed": 7})]
    assert late[0] == late[1] and late[0] != late[2]


def test_a_stored_mpc_run_is_this_builds_and_stands_in_for_the_run(monkeypatch: pytest.MonkeyPatch,
                                                                   tmp_path: Path) -> None:
    case = control_bars.Case("msd-servo")
    # A real result's metrics (the fixed PID's, a short run) with half its settling times stand in for
    # the MPC's, so that the settling bar's bound shows where the MPC's came from.
    stand_in = copy.deepcopy(control_bars.run(case, "fixed", {})["metrics"])
    fixed_settling = stand_in["coordinates"][0]["settling_time_s"][0]
    stand_in["coordinates"][0]["settling_time_s"][0] = 0.5 * fixed_settling
    stored = control_bars.MpcBaselines(control_bars.module_fingerprint())
    stored.entries[stored.key(case, None)] = stand_in
    path = tmp_path / "baselines" / "mpc.json"
    stored.save(path)
    loaded = control_bars.MpcBaselines.load(path)
    assert loaded.entries == stored.entries   # the JSON round trip keeps every value, None too

    calls = []
    original = control_bars.pinnpid.run_scenario

    def run_scenario(scenario: str, controller: str, **options) -> dict:
        calls.append(controller)
        return original(scenario, controller, **options)

    monkeypatch.setattr(control_bars.pinnpid, "run_scenario", run_scenario)
    result = control_bars.check_case(case, {}, 20000.0, 2, mpc_baselines=loaded)
    assert sorted(calls) == ["adaptive", "fixed", "tuned"]   # the MPC's came from the store
    settling = next(b for b in result.bars if b.what.startswith("settling x0 seg 0"))
    assert settling.bound == pytest.approx(control_bars.MPC_SETTLING_FACTOR * 0.5 * fixed_settling)
    # Another noise seed is another run; another build's store holds nothing for this one.
    assert loaded.key(case, 7) not in loaded.entries
    path.write_text(path.read_text().replace(loaded.fingerprint, "0" * 64))
    assert control_bars.MpcBaselines.load(path).entries == {}
    assert control_bars.MpcBaselines.load(tmp_path / "absent.json").entries == {}
    assert control_bars.MpcBaselines.load(None).entries == {}
    path.write_text('{"module_sha256": "x"}')
    with pytest.raises(ValueError, match="mpc.json: not a store of MPC baselines"):
        control_bars.MpcBaselines.load(path)


def test_the_stored_mpc_run_is_the_run_of_this_process(mpc_baselines: control_bars.MpcBaselines) -> None:
    case = control_bars.Case("dc-motor-regulation")  # the shortest MPC run of the cases
    stored = mpc_baselines.entries.get(mpc_baselines.key(case, None))
    if stored is None:
        pytest.skip(f"no stored MPC run ({control_bars.MPC_BASELINES_ENV} names none: ctest's "
                    "ControlBars.ExactModelMpcBaselines makes the store)")
    live = json.loads(json.dumps(control_bars.MpcBaselines(mpc_baselines.fingerprint).metrics(case, None)))
    timing = ("compute_us", "compute_cpu_us", "wall_s")  # the clock's, which no bar reads
    assert {k: v for k, v in live.items() if k not in timing} == {k: v for k, v in stored.items() if k not in timing}


def test_a_build_without_the_ipopt_baselines_stores_no_mpc_run(monkeypatch: pytest.MonkeyPatch, tmp_path: Path,
                                                               capsys: pytest.CaptureFixture) -> None:
    def run_scenario(scenario: str, controller: str, **options) -> dict:
        raise ValueError(f"controller '{controller}' needs the Ipopt baselines (configure with ...)")

    monkeypatch.setattr(control_bars.pinnpid, "run_scenario", run_scenario)
    path = tmp_path / "mpc.json"
    assert control_bars.write_mpc_baselines(str(path), control_bars.CASES, None) == 0
    assert control_bars.MpcBaselines.load(path).entries == {}
    assert "no MPC baselines stored" in capsys.readouterr().out
