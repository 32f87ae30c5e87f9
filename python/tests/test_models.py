"""The committed models load in C++, pass their test vectors and meet their accuracy targets.

Thresholds are issue 3's (the paper's numbers in brackets): manipulator NKFB22 test trajectory
20-step self-loop MAE of alpha and beta <= 1e-2 (1.56e-2 / 1.39e-2) and per-interval MAE
<= 3e-3; MSD 40 s self-loop position MAE <= 5.7e-4 (5.7e-4); the later plants' bounds at
NEW_PLANT_BOUNDS. Evaluated by the C++ MLP against the CVODE plant, through the same validation
tool that writes the training reports.
"""
from __future__ import annotations

import json

import pytest

import pinnpid
from conftest import SOURCE_DIR
from pinnpid.train.validate import evaluate_model_file

MODELS = SOURCE_DIR / "models"


@pytest.fixture(scope="module")
def manipulator() -> dict:
    return evaluate_model_file(MODELS / "manipulator.pinn")


@pytest.fixture(scope="module")
def msd() -> dict:
    return evaluate_model_file(MODELS / "msd.pinn")


def test_manipulator_model_shape_and_metadata() -> None:
    net = pinnpid.Mlp.load(str(MODELS / "manipulator.pinn"))
    assert (net.input_size, net.output_size, net.plant, net.dt, net.t_max) == (7, 4, "manipulator", 0.2, 0.25)


def test_msd_model_shape_and_metadata() -> None:
    net = pinnpid.Mlp.load(str(MODELS / "msd.pinn"))
    assert (net.input_size, net.output_size, net.plant, net.dt, net.t_max) == (4, 2, "msd", 0.2, 0.25)


def test_manipulator_accuracy_on_the_nkfb22_test_trajectory(manipulator: dict) -> None:
    case = manipulator["nkfb22_test_trajectory"]
    alpha, beta = case["self_loop_mae"][:2]
    assert alpha <= 1e-2 and beta <= 1e-2, f"self-loop MAE {alpha:.3e} / {beta:.3e}"
    alpha, beta = case["per_interval_mae"][:2]
    assert alpha <= 3e-3 and beta <= 3e-3, f"per-interval MAE {alpha:.3e} / {beta:.3e}"


def test_msd_accuracy_on_the_40_s_self_loop(msd: dict) -> None:
    position = msd["msd_test_trajectory"]["self_loop_mae"][0]
    assert position <= 5.7e-4, f"40 s self-loop position MAE {position:.3e}"


# The plants added after the paper's two (docs/plants.md): per-interval and self-loop MAE of their
# registration's test trajectory, bounds about 3 x what the committed models reach (dc-motor
# 2.5e-4 / 8.5e-3 / 1.7e-4 / 9.3e-4 per interval, theta_l self-loop 5.3e-2; two-tank 9.2e-5 /
# 3.0e-4 per interval, 3.9e-3 / 4.4e-3 self-loop), so a retrained model must be as good.
NEW_PLANT_BOUNDS = {
    "dc-motor": {"per_interval_mae": [1e-3, 3e-2, 1e-3, 3e-3], "self_loop_mae": [0.15, 0.12, 1e-2, 0.12]},
    "two-tank": {"per_interval_mae": [5e-4, 1.5e-3], "self_loop_mae": [2e-2, 2e-2]},
}


@pytest.mark.parametrize("name", sorted(NEW_PLANT_BOUNDS))
def test_new_plant_models_meet_their_accuracy_bounds(name: str) -> None:
    info = pinnpid.BUILTIN_PLANTS[name]
    net = pinnpid.Mlp.load(info["model"])
    assert (net.plant, net.dt, net.input_size, net.output_size) == (
        name, info["dt"], 1 + len(info["state_names"]) + len(info["input_names"]), len(info["state_names"]))
    case = evaluate_model_file(info["model"])[info["validation_trajectory"]["name"]]
    for key, bounds in NEW_PLANT_BOUNDS[name].items():
        for state, value, bound in zip(info["state_names"], case[key], bounds):
            assert value <= bound, f"{name} {key} of {state}: {value:.3e} > {bound:.1e}"


@pytest.mark.parametrize("name", sorted(pinnpid.BUILTIN_PLANTS))
def test_training_report_matches_the_model(name: str) -> None:
    """The committed report's validation numbers are those of the committed weights."""
    report = json.loads((MODELS / f"{name}.json").read_text())
    fresh = evaluate_model_file(MODELS / f"{name}.pinn")
    key = pinnpid.BUILTIN_PLANTS[name]["validation_trajectory"]["name"]
    assert report["validation"][key]["self_loop_mae"] == pytest.approx(fresh[key]["self_loop_mae"], rel=1e-9)
