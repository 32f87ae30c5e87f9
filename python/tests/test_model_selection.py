"""Scoring and picking models on a measured log (pinnpid.train.select, validate --log): the log
at the interval boundaries, the multi-step self-loop score against a closed form, and the pick
among models of one plant with a clear refusal of what does not fit."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

import pinnpid
import conftest
from conftest import SOURCE_DIR
from pinnpid.train import metrics
from pinnpid.train.measured import DataError, boundaries_from_log
from pinnpid.train.select import main as select
from pinnpid.train.validate import main as validate

COMMITTED_MSD = SOURCE_DIR / "models" / "msd.pinn"
UNTRAINED_MSD = SOURCE_DIR / "cpp" / "tests" / "data" / "msd_4x32x3x2.pinn"   # the fixture's random weights


def test_the_boundaries_are_every_dt_of_the_log_with_the_held_input() -> None:
    times = 0.1 * np.arange(9)                        # 4 intervals of dt = 0.2, 2 samples each, one spare
    states = np.column_stack([times, -times])
    inputs = np.repeat([[1.0], [2.0], [3.0], [4.0], [5.0]], 2, axis=0)[:9]
    at, held = boundaries_from_log(times, states, inputs, 0.2)
    np.testing.assert_array_equal(at, states[[0, 2, 4, 6, 8]])
    np.testing.assert_array_equal(held, [[1.0], [2.0], [3.0], [4.0]])
    inputs[1] = 7.0                                   # changes inside the first interval
    with pytest.raises(DataError, match="changes inside interval 0"):
        boundaries_from_log(times, states, inputs, 0.2)


def test_the_self_loop_score_of_a_drifting_predictor_has_its_closed_form() -> None:
    # A plant at rest and a model that adds c per interval: after j + 1 steps it is off by
    # (j + 1) c, so the mean over a horizon of H steps is c (H + 1) / 2 in every window.
    drift, horizon, intervals = np.array([1e-3, -2e-3]), 20, 50
    states, inputs = np.ones((intervals + 1, 2)), np.zeros((intervals, 1))
    mae, windows = metrics.measured_self_loop_mae(lambda z: z[:, 1:3] + drift, states, inputs, 0.2, horizon)
    assert windows == intervals - horizon + 1
    np.testing.assert_allclose(mae, np.abs(drift) * (horizon + 1) / 2, rtol=1e-12)
    with pytest.raises(ValueError, match="needs at least 20 intervals, the log has 19"):
        metrics.measured_self_loop_mae(lambda z: z[:, 1:3], states[:20], inputs[:19], 0.2, horizon)


def msd_log(path: Path, intervals: int = 80, noise: float = 0.0) -> Path:
    """A log of the MSD under a varying input, 2 samples per interval, as a user records one."""
    rng = np.random.default_rng(5)
    t, xs, us = conftest.msd_log(np.array([0.6 * np.sin(0.4 * k)]) for k in range(intervals))
    xs = xs * (1.0 + noise * rng.standard_normal(xs.shape))
    np.savez(path, t=t, x=xs, u=us)
    return path


def test_select_picks_the_trained_model_over_untrained_weights(tmp_path: Path, capsys) -> None:
    log = msd_log(tmp_path / "log.npz", noise=0.03)
    assert select([str(UNTRAINED_MSD), str(COMMITTED_MSD), "--log", str(log), "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["picked"] == str(COMMITTED_MSD)
    scores = {r["model"]: r["score"] for r in result["models"]}
    assert scores[str(COMMITTED_MSD)] < 0.5 * scores[str(UNTRAINED_MSD)]
    assert all(r["windows"] == 80 - 20 + 1 for r in result["models"])
    # validate --log reports the same score.
    assert validate([str(COMMITTED_MSD), "--log", str(log), "--json"]) == 0
    case = json.loads(capsys.readouterr().out)["measured_self_loop"]
    assert np.mean(case["mae_of_box_width"]) == scores[str(COMMITTED_MSD)]
    print("20-step self-loop on a noisy MSD log, MAE / box width:", scores)


def test_select_refuses_models_of_another_plant_and_a_bad_log(tmp_path: Path, capsys) -> None:
    log = msd_log(tmp_path / "log.npz")
    assert select([str(COMMITTED_MSD), str(SOURCE_DIR / "models" / "manipulator.pinn"), "--log", str(log)]) == 2
    assert "a model of plant 'manipulator'" in capsys.readouterr().err
    bad = tmp_path / "bad.npz"
    np.savez(bad, t=np.arange(3.0), x=np.zeros((3, 2)))
    assert select([str(COMMITTED_MSD), "--log", str(bad)]) == 2
    assert "missing array(s) u (a log needs t, x, u)" in capsys.readouterr().err
    with np.load(log) as d:
        x = d["x"].copy()
        x[7, 1] = np.nan
        np.savez(bad, t=d["t"], x=x, u=d["u"])
    assert select([str(COMMITTED_MSD), "--log", str(bad)]) == 2
    assert "x has non-finite values in 1 samples (first: sample 7)" in capsys.readouterr().err
