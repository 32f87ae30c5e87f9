"""tools/mismatch_experiment.py's pieces on the MSD: the logs come from the real plant with the
stated noise, the accuracy metrics tell a matching model from a mismatched one, and recovery is
measured where it should be. (The experiment itself trains for hours: docs/mismatch.md.)"""
from __future__ import annotations

import dataclasses
import importlib.util
import math
import sys
from pathlib import Path

import numpy as np
import pytest

import pinnpid
from conftest import SOURCE_DIR

spec = importlib.util.spec_from_file_location("mismatch_experiment", SOURCE_DIR / "tools" / "mismatch_experiment.py")
mismatch = importlib.util.module_from_spec(spec)
sys.modules[spec.name] = mismatch   # its dataclasses look their module up
spec.loader.exec_module(mismatch)

MSD = mismatch.MISMATCH["msd"]
DT = pinnpid.BUILTIN_PLANTS["msd"]["dt"]
LO, HI = pinnpid.MassSpringDamper().state_box
HALF = 0.5 * (HI - LO)


def test_every_case_names_real_parameters_of_its_plant() -> None:
    for name, case in mismatch.MISMATCH.items():
        if name not in pinnpid.BUILTIN_PLANTS:
            pytest.skip(f"plant {name} is not built in (yet)")
        params = pinnpid.BUILTIN_PLANTS[name]["class"]().params
        assert set(case.real_parameters()) <= set(params), name
        assert set(mismatch.scaled(name, case.online_scale)) <= set(params), name
        # The nominal model given to training is a plant the module builds.
        pinnpid.BUILTIN_PLANTS[name]["class"](preset=case.nominal_preset or None, **case.nominal)
        assert case.scenario in pinnpid.BUILTIN_PLANTS[name]["scenarios"]


def test_the_log_is_the_real_plant_measured_with_the_stated_noise() -> None:
    log = mismatch.log_real_plant(MSD, 400, seed=1, noise=mismatch.NOISE)
    per = mismatch.SAMPLES_PER_INTERVAL
    rows, starts, inputs, ends = log["rows"], log["starts"], log["inputs"], log["ends"]
    assert rows["t"].shape == (400 * per,) and rows["x0"].shape == (400 * per, 2) and rows["x"].shape == (400 * per, 2)
    np.testing.assert_allclose(rows["t"][:per], DT * np.arange(1, per + 1) / per)
    # Noise-free transitions of the real plant (mass 1.3, damping 0.3), not the nominal one.
    real = pinnpid.MassSpringDamper(**MSD.real_parameters())
    for k in (0, 123, 399):
        np.testing.assert_allclose(pinnpid.simulate_zoh(real, starts[k], inputs[k], [DT])[-1], ends[k], atol=1e-9)
    assert np.all(inputs >= -1.0) and np.all(inputs <= 1.0)
    # 3 % multiplicative noise on the measured rows: the relative deviation has a std of 0.03.
    big = np.abs(starts) > 0.05
    relative = rows["x0"][::per][big] / starts[big] - 1.0
    assert 0.025 < np.std(relative) < 0.035
    assert mismatch.first_intervals(rows, 100)["x"].shape == (100 * per, 2)


def test_accuracy_tells_a_matching_model_from_a_mismatched_one() -> None:
    model = SOURCE_DIR / "models" / "msd.pinn"
    own = dataclasses.replace(MSD, real_scale={}, real_set={})   # the plant the committed model was trained on
    matching = mismatch.model_accuracy(model, mismatch.log_real_plant(own, 300, seed=2, noise=0.0), DT, HALF)
    mismatched = mismatch.model_accuracy(model, mismatch.log_real_plant(MSD, 300, seed=2, noise=0.0), DT, HALF)
    print(f"committed MSD model, one interval / self-loop, % of the box: own plant "
          f"{100 * matching['one_interval_relative']:.3g} / {100 * matching['self_loop_relative']:.3g}, "
          f"real plant {100 * mismatched['one_interval_relative']:.3g} / {100 * mismatched['self_loop_relative']:.3g}")
    assert matching["self_loop_windows"] >= 10
    assert matching["one_interval_relative"] < 1e-3
    assert mismatched["one_interval_relative"] > 5 * matching["one_interval_relative"]
    assert mismatched["self_loop_relative"] > 5 * matching["self_loop_relative"]
    # The nominal equations score zero against themselves.
    test = mismatch.log_real_plant(own, 50, seed=3, noise=0.0)
    assert mismatch.nominal_accuracy(own, test, DT, HALF)["one_interval_relative"] < 1e-9


def test_recovery_starts_at_the_change_and_ends_at_the_next_step() -> None:
    t = np.arange(0.0, 10.0, 0.5)
    reference = np.where(t < 8.0, 1.0, 0.0)[:, None]
    unchanged = {"t": t, "reference": reference, "x": reference.copy()}
    x = reference.copy()
    x[(t >= 3.0) & (t < 5.0)] += 0.5        # off by 0.5 from 3 s to 4.5 s, then back
    x[t >= 9.0] += 0.5                      # after the next step: not this change's recovery
    changed = {"t": t, "reference": reference, "x": x}
    recovered, worst = mismatch.recovery(changed, unchanged, [0], 2.0, np.array([0.1]))
    assert recovered == 3.0 and worst == pytest.approx(5.0)
    x[t >= 3.0] += 0.5                      # never back before the step at 8 s
    recovered, _ = mismatch.recovery(changed, unchanged, [0], 2.0, np.array([0.1]))
    assert math.isnan(recovered)


def test_the_held_out_pick_is_the_lowest_held_out_score_per_size(tmp_path) -> None:
    import json

    report = tmp_path / "m.json"
    report.write_text(json.dumps({"validation": {"held_out_measured": {"count": 9, "mae_of_box_width": [0.01, 0.03]}}}))
    assert mismatch.held_out_error(tmp_path / "m.pinn") == pytest.approx(0.04)   # 2 x the mean: % of the half-width
    report.write_text(json.dumps({"validation": {}}))
    assert mismatch.held_out_error(tmp_path / "m.pinn") is None

    def model(kind: str, size: int, held: float | None, loop: float | None, test: float) -> dict:
        return {"kind": kind, "size": size, "held_out": held, "noisy_self_loop": loop,
                "accuracy": {"one_interval_relative": test}}

    summary = {"sizes": [200, 2000], "models": [
        model("physics", 0, None, None, 0.001),          # no measured data: never a candidate
        model("data", 200, 0.010, 0.05, 0.012), model("data+physics", 200, 0.011, 0.03, 0.004),
        model("data", 2000, 0.009, 0.02, 0.005), model("data+physics", 2000, 0.008, 0.04, 0.006)]}
    rows = mismatch.selection(summary)
    assert [(r["size"], r["picked"]["held_out"]["kind"], r["picked"]["noisy_self_loop"]["kind"], r["best"]["kind"])
            for r in rows] == [(200, "data", "data+physics", "data+physics"), (2000, "data+physics", "data", "data")]


def test_a_size_added_later_gets_the_first_intervals_of_the_largest_log(tmp_path) -> None:
    per = mismatch.SAMPLES_PER_INTERVAL
    rows = {"x0": np.arange(10 * per * 2.0).reshape(10 * per, 2), "u": np.arange(10 * per * 1.0)}
    np.savez(tmp_path / "train-10.npz", **rows)          # a first run with --sizes 10
    mismatch.add_smaller_training_logs(tmp_path, [3, 10])
    added = dict(np.load(tmp_path / "train-3.npz"))
    for key, value in mismatch.first_intervals(rows, 3).items():
        np.testing.assert_array_equal(added[key], value)
    mismatch.add_smaller_training_logs(tmp_path, [3, 10])  # nothing missing: nothing rewritten
    np.testing.assert_array_equal(dict(np.load(tmp_path / "train-3.npz"))["u"], rows["u"][:3 * per])


def figure_summary() -> dict:
    def model(kind: str, size: int, lam: float | None, loop: float | None, error: float) -> dict:
        return {"kind": kind, "size": size, "lam": lam, "held_out": loop, "noisy_self_loop": loop,
                "accuracy": {"one_interval_relative": error, "self_loop_relative": 3 * error},
                "closed_loop": {"paper": {"iae": 10 + error}}}

    return {"plant": "msd", "scenario": "msd-servo", "sizes": [200, 2000],
            "nominal_equations": {"one_interval_relative": 0.01},
            "baselines": {"fixed PID": {"iae": 12.0}, "tuned PID": {"iae": 11.0}, "exact-model MPC": {"iae": 9.0}},
            "models": [model("physics", 0, None, None, 0.02), model("data", 200, 0.0, 0.05, 0.03),
                       model("data", 2000, 0.0, 0.02, 0.01),
                       model("data+physics, lam 0.1", 200, 0.1, 0.03, 0.02),
                       model("data+physics, lam 0.1", 2000, 0.1, 0.04, 0.015),
                       model("data+physics, lam 0.01", 200, 0.01, 0.03, 0.025),
                       model("data+physics, lam 0.01", 2000, 0.01, 0.04, 0.0125)]}


def test_the_figure_draws_every_model_kind_and_the_picked_model(tmp_path) -> None:
    path = tmp_path / "figures" / "mismatch-msd-adam10-seed0.png"
    mismatch.figure(figure_summary(), path)
    assert path.stat().st_size > 10_000


def test_the_trainers_default_weight_is_found_per_size_with_its_ratio_to_the_best() -> None:
    rows = mismatch.default_weight_models(figure_summary())
    # 20 / N: lam 0.1 at 200 intervals (the best there), 0.01 at 2000 (1.25 x data only's 0.01).
    assert [(r["size"], r["model"]["lam"]) for r in rows] == [(200, 0.1), (2000, 0.01)]
    assert [r["one_interval_ratio"] for r in rows] == pytest.approx([1.0, 1.25])
    assert [r["self_loop_ratio"] for r in rows] == pytest.approx([1.0, 1.25])
    assert mismatch.DEFAULT_LAMS == pytest.approx((0.1, 0.01, 0.001))


def test_the_noisy_self_loop_score_is_the_model_error_without_noise_and_the_noise_floor_with_it() -> None:
    own = dataclasses.replace(MSD, real_scale={}, real_set={})   # the plant the committed model was trained on
    log = mismatch.log_real_plant(own, 120, seed=4, noise=0.0)
    per = mismatch.SAMPLES_PER_INTERVAL
    clean = dict(log, measured_starts=log["rows"]["x0"][::per], measured_ends=log["rows"]["x"][per - 1::per])
    model = SOURCE_DIR / "models" / "msd.pinn"
    score = mismatch.noisy_self_loop_error(model, clean, DT, HALF)
    reference = mismatch.model_accuracy(model, log, DT, HALF)["self_loop_relative"]
    # Without noise: the test log's self-loop score (over every window, not 50 of them).
    assert score == pytest.approx(reference, rel=0.1) and score < 1e-3
    noisy = mismatch.log_real_plant(own, 120, seed=4, noise=mismatch.NOISE)
    noisy = dict(noisy, measured_starts=noisy["rows"]["x0"][::per], measured_ends=noisy["rows"]["x"][per - 1::per])
    assert mismatch.noisy_self_loop_error(model, noisy, DT, HALF) > 2 * score   # the noise floor


def test_a_cached_piece_is_recomputed_where_it_is_not_valid(tmp_path) -> None:
    path = tmp_path / "online.json"
    calls = []

    def compute() -> dict:
        calls.append(1)
        return {"fixed PID": 1.0, "new row": 2.0}

    assert mismatch.cached(path, compute) == {"fixed PID": 1.0, "new row": 2.0}
    assert mismatch.cached(path, compute) == {"fixed PID": 1.0, "new row": 2.0} and len(calls) == 1
    path.write_text('{"fixed PID": 1.0}')   # written before "new row" was added
    assert mismatch.cached(path, compute, valid=lambda v: "new row" in v)["new row"] == 2.0
    assert len(calls) == 2


def test_the_online_mismatch_shows_the_preset_without_its_change_detector_on_noisy_plants_only() -> None:
    labels = {name: [label for label, _, _ in mismatch.online_rows(case)] for name, case in mismatch.MISMATCH.items()
              if name in pinnpid.BUILTIN_PLANTS}
    for name, rows in labels.items():
        noisy = pinnpid.scenario_info(mismatch.MISMATCH[name].scenario)["noise"] > 0
        assert ("adaptive, offset-free without the bias's change detector" in rows) == noisy, name
        assert ("adaptive, offset-free, bias restart mean" in rows) == noisy, name


def test_the_controller_fingerprint_tells_the_presets_apart_and_repeats() -> None:
    case = mismatch.MISMATCH["two-tank"]   # its closed loop is the shortest (200 steps)
    paper = mismatch.controller_fingerprint(case, "paper")
    mismatch._FINGERPRINTS.clear()
    assert mismatch.controller_fingerprint(case, "paper") == paper   # deterministic: a cache that holds
    assert mismatch.controller_fingerprint(case, "offset-free") != paper
    # A change that acts only out of the model's domain shows too (stop 35's fallback did not
    # change the scenario's own closed loop on any plant).
    assert mismatch.controller_fingerprint(case, "offset-free", fallback_gains="held") != \
        mismatch.controller_fingerprint(case, "offset-free")


def test_the_weight_table_reads_a_page_back_and_ranks_the_default_and_the_sweep() -> None:
    """--weight-table: the cells of a page of this tool's tables, each model's MAE over its cell's
    best, the sweep's pick read from the selection rows; a section without every weight is left out."""
    rows = {200: {"data": (2.0, 8.0), 0.1: (1.0, 4.0), 0.01: (1.5, 6.0), 0.001: (1.8, 7.0)},
            2000: {"data": (0.5, 2.0), 0.1: (0.8, 3.0), 0.01: (0.4, 2.4), 0.001: (0.6, 2.2)}}
    lines = ["### Plant A", "", "| model | measured intervals | one | loop | more |", "| --- | --- | --- | --- | --- |",
             "| physics | - | 0.9 | 5 | 1 |"]
    for size, models in rows.items():
        lines += [f"| {'data' if lam == 'data' else mismatch.data_physics_kind(lam)} | {size} | {one} | {loop} | 1 |"
                  for lam, (one, loop) in models.items()]
    lines += ["| measured intervals | a | picked | b | picked | best |", "| --- | --- | --- | --- | --- | --- |",
              "| 200 | x | data: 2 / 8 | y | data+physics, lam 0.01: 1.5 / 6 | z |",
              "| 2000 | x | data: 0.5 / 2 | y | data: 0.5 / 2 | z |",
              "", "### Plant B", "| data | 200 | 1 | 2 | 1 |"]        # incomplete: left out
    cells = mismatch.page_cells("\n".join(lines))
    assert list(cells) == ["Plant A"] and cells["Plant A"][200][0.0] == (2.0, 8.0)
    assert cells["Plant A"][200]["sweep"] == (1.5, 6.0) and cells["Plant A"][2000]["sweep"] == (0.5, 2.0)
    table = mismatch.physics_weight_table("\n".join(lines))
    # The default is 0.1 at 200 (the best) and 0.01 at 2000 (0.4 / 0.5 best one interval, 2.4 / 2.0 over 20 steps).
    assert "| Plant A | 1.00 / 1.00, 1.00 / 1.20 |" in table
    assert "- the default (20 / N): 2 cells; one interval 1.000 and 1.00, self-loop 1.095 and 1.20" in table
    # The sweep picked lam 0.01 at 200 (1.5 / 1.5 x) and data only at 2000 (0.5 / 0.4, 2.0 / 2.0).
    assert "- the sweep's pick: 2 cells; one interval 1.369 and 1.50, self-loop 1.225 and 1.50" in table
    assert "the best geometric means on the one interval: 0.1, 0.01 (mean 1.0000, worst 1.000)" in table


def test_the_distrust_comparison_runs_every_cached_model_without_and_with_the_share(tmp_path, capsys) -> None:
    spec = importlib.util.spec_from_file_location("mismatch_distrust", SOURCE_DIR / "tools" / "mismatch_distrust.py")
    distrust = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(distrust)
    assert distrust.main(["--out", str(tmp_path), "--plants", "msd"]) == 1  # nothing cached yet
    with pytest.raises(SystemExit):
        distrust.main(["--out", str(tmp_path), "--plants", "msd", "--share", "1.0"])
    models = tmp_path / "msd" / "some-run" / "models"
    models.mkdir(parents=True)
    (models / "committed.pinn").write_bytes(Path(pinnpid.BUILTIN_PLANTS["msd"]["model"]).read_bytes())
    assert distrust.main(["--out", str(tmp_path), "--plants", "msd", "--share", "0.5"]) == 0
    row = next(line for line in capsys.readouterr().out.splitlines() if line.startswith("| committed |"))
    iae, tv, iae_distrust, tv_distrust, ratio = (float(cell) for cell in row.strip("|").split("|")[1:])
    assert iae > 0 and tv > 0 and iae_distrust > 0 and tv_distrust > 0
    # Printed to 3 significant digits (0.5 % each) and the ratio to 2 decimals.
    assert ratio == pytest.approx(iae_distrust / iae, rel=0.011, abs=0.006)


def test_set_keys_reach_only_the_adaptive_controllers_offset_free_runs(monkeypatch) -> None:
    # --set probes another default: it must reach the runs that use the preset, leave `paper` and
    # the fixed PIDs as they are, and never override a key a run names itself (the online rows).
    calls = []
    monkeypatch.setattr(mismatch.pinnpid, "run_scenario", lambda scenario, controller, **options: calls.append(
        (controller, options)))
    monkeypatch.setattr(mismatch, "OFFSET_FREE_OPTIONS", {"bias_restart": "mean", "scalar": "float"})
    mismatch.closed_loop(MSD, "adaptive")
    mismatch.closed_loop(MSD, "adaptive", preset="offset-free", bias_restart="both")
    mismatch.closed_loop(MSD, "adaptive", preset="paper")
    mismatch.closed_loop(MSD, "fixed")
    (_, default), (_, named), (_, paper), (_, fixed) = calls
    assert default["bias_restart"] == "mean" and default["scalar"] == "float"
    assert named["bias_restart"] == "both" and named["scalar"] == "float"
    assert "bias_restart" not in paper and "scalar" not in paper
    assert "bias_restart" not in fixed and "scalar" not in fixed
