"""Validation tool: accuracy of a .pinn file, evaluated by the C++ MLP, against its plant.

    .venv/bin/python -m pinnpid.train.validate MODEL.pinn [--plant FILE.py:NAME] [--data FILE.npz]
        [--log LOG.npz [--horizon 20]] [--json]

The model is loaded with `pinnpid.Mlp.load` (the C++ loader, which also checks the embedded
test vector) and every prediction is made by the C++ runtime MLP, so the numbers are those the
controller will see. Test cases:
- a built-in plant (CVODE): its registration's test trajectory (pinnpid.BUILTIN_PLANTS[...]
  ["validation_trajectory"]; 40 samples per interval): self-loop and per-interval MAE; 1000
  random intervals over the training boxes: mean and 99th percentile of the error at t = dT; for
  the manipulator (NKFB22's plant) also the MAE against NKFB22's own `Y_test` labels when
  ../shared/peer-data is present.
- a user's plant (--plant FILE.py:NAME, its `dynamics` integrated as in training): 1000 random
  intervals as above, and a self-loop of 50 intervals from the centre of the state box under
  u_k = centre + 0.4 width (sin(0.5 t_k), cos(1.3 t_k), ...) per input. Against the nominal
  dynamics: where the model was trained on measured data that contradict them, a gap is expected.
- measured data (--data FILE.npz, the trainer's format): the MAE on those intervals, for any plant.
- a measured log (--log LOG.npz: t (K,), x (K, n), u (K, m), uniformly sampled, the input held
  over each dT): `horizon`-step self-loops from every interval boundary against the measured
  states (`metrics.measured_self_loop_mae`), for any plant; the score `pinnpid.train.select`
  picks models by.
Errors are also given as a fraction of the state box width (`mae_of_box_width`).
"""
from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path
from typing import Sequence

import numpy as np

import pinnpid

from . import data as data_mod
from . import metrics
from .measured import boundaries_from_log, load_intervals, load_log
from .plant import Plant, load_plant


def user_test_inputs(input_box, intervals: int, dt: float) -> np.ndarray:
    """Inputs inside the box: centre + 0.4 width times sin(0.5 t), cos(1.3 t), sin(2.1 t), ..."""
    lo, hi = (np.asarray(b, dtype=np.float64) for b in input_box)
    t = dt * np.arange(intervals)
    waves = [(np.sin if i % 2 == 0 else np.cos)((0.5 + 0.8 * i) * t) for i in range(lo.size)]
    return 0.5 * (lo + hi) + 0.4 * (hi - lo) * np.column_stack(waves)


def shared_dir() -> Path:
    env = os.environ.get("PINNPID_SHARED_DIR")
    if env:
        return Path(env)
    return Path(__file__).resolve().parents[2].parent / "shared"


def random_intervals(net, truth_of, count: int, seed: int) -> dict:
    """One-interval error at t = dT from random (x0, u) in the training boxes; `truth_of(z)` gives
    the true states at rows z = [t, x0, u]."""
    rng = np.random.default_rng(seed)
    lo, hi = net.state_box
    ulo, uhi = net.input_box
    x0 = lo + rng.random((count, len(lo))) * (hi - lo)
    u = ulo + rng.random((count, len(ulo))) * (uhi - ulo)
    z = np.hstack([np.full((count, 1), net.dt), x0, u])
    err = np.abs(net.forward(z) - truth_of(z))
    return {"count": count, "mean_abs_error": err.mean(axis=0).tolist(),
            "p99_abs_error": np.percentile(err, 99, axis=0).tolist(),
            "max_abs_error": err.max(axis=0).tolist(),
            "mae_of_box_width": (err.mean(axis=0) / (hi - lo)).tolist()}


def cvode_truth(plant):
    """True states of a built-in plant at rows z = [t, x0, u] (CVODE)."""
    n = plant.state_size
    return lambda z: pinnpid.simulate_zoh_batch(plant, z[:, 1:1 + n], z[:, 1 + n:], z[:, 0])


def state_and_input_sizes(net) -> tuple[int, int]:
    return net.output_size, net.input_size - 1 - net.output_size


def interval_errors(net, z: np.ndarray, x: np.ndarray) -> dict:
    """The model's mean absolute error on rows z = [t, x0, u] with true states x, also as a
    fraction of its state box width."""
    lo, hi = net.state_box
    err = np.abs(net.forward(z) - x).mean(axis=0)
    return {"count": int(z.shape[0]), "mae": err.tolist(), "mae_of_box_width": (err / (hi - lo)).tolist()}


def measured_intervals(net, path: str | Path) -> dict:
    """The model's error on the intervals of a measured data file."""
    n, m = state_and_input_sizes(net)
    z, x = load_intervals(path, n, m, net.t_max).rows()
    return {"data": str(path), **interval_errors(net, z, x)}


def measured_self_loop(net, path: str | Path, horizon: int = 20) -> dict:
    """The model's `horizon`-step self-loop error on a measured log (.npz with t, x, u)."""
    n, m = state_and_input_sizes(net)
    t, x, u = load_log(path, n, m)
    states, inputs = boundaries_from_log(t, x, u, net.dt)
    mae, windows = metrics.measured_self_loop_mae(net.forward, states, inputs, net.dt, horizon)
    lo, hi = net.state_box
    return {"log": str(path), "horizon": horizon, "windows": windows, "mae": mae.tolist(),
            "mae_of_box_width": (mae / (hi - lo)).tolist()}


def user_plant_cases(net, plant: Plant) -> dict:
    """Random intervals and a 50-interval self-loop against the user plant's integrated dynamics."""
    n, m = state_and_input_sizes(net)
    if (plant.state_size, plant.input_size) != (n, m) or plant.name != net.plant:
        raise ValueError(f"model of plant {net.plant!r} ({n} states, {m} inputs) does not fit plant {plant.name!r} "
                         f"({plant.state_size} states, {plant.input_size} inputs)")
    if plant.dynamics is None:
        raise ValueError(f"plant {plant.name!r} has no dynamics to validate against: give --data FILE.npz")
    lo, hi = net.state_box
    inputs = user_test_inputs(net.input_box, 50, net.dt)
    traj = data_mod.simulate_trajectory(plant, 0.5 * (lo + hi), inputs, net.dt)
    loop = metrics.self_loop_mae(net.forward, traj)
    return {"test_trajectory": {"reference": "nominal dynamics", "self_loop_mae": loop.tolist(),
                                "per_interval_mae": metrics.per_interval_mae(net.forward, traj).tolist(),
                                "self_loop_mae_of_box_width": (loop / (hi - lo)).tolist(),
                                "seconds": 50 * net.dt},
            "random_intervals": {"reference": "nominal dynamics", **random_intervals(net, plant.label, 1000, 2024)}}


def evaluate_model_file(path: str | Path, plant: Plant | None = None, data: str | Path | None = None,
                        log: str | Path | None = None, horizon: int = 20) -> dict:
    """The validation cases of a model file: its built-in plant's, or those of `plant` (a user's
    Plant), of measured `data` and of a measured `log`."""
    net = pinnpid.Mlp.load(str(path))
    predict = net.forward
    result: dict = {"model": str(path), "plant": net.plant, "dt": net.dt}
    if data is not None:
        result["measured_intervals"] = measured_intervals(net, data)
    if log is not None:
        result["measured_self_loop"] = measured_self_loop(net, log, horizon)
    if plant is not None:
        result.update(user_plant_cases(net, plant))
        return result
    if net.plant not in pinnpid.BUILTIN_PLANTS:
        if data is not None or log is not None:
            return result
        raise ValueError(f"model of plant {net.plant!r}: not a built-in plant ({', '.join(sorted(pinnpid.BUILTIN_PLANTS))}); "
                         "give --plant FILE.py:NAME, --data FILE.npz or --log LOG.npz")
    registration = pinnpid.BUILTIN_PLANTS[net.plant]
    plant = registration["class"]()
    case = registration["validation_trajectory"]
    traj = data_mod.simulate_trajectory(plant, case["x0"], case["inputs"], net.dt)
    result[case["name"]] = {
        "self_loop_mae": metrics.self_loop_mae(predict, traj).tolist(),
        "per_interval_mae": metrics.per_interval_mae(predict, traj).tolist(),
        "seconds": len(case["inputs"]) * net.dt,
    }
    if net.plant == "manipulator":
        # The peer data of NKFB22, whose plant this is: the MAE against their own labels.
        npz = shared_dir() / "peer-data" / "nkfb22" / "data.npz"
        if npz.exists():
            with np.load(npz) as d:
                x_test, y_test = d["X_test"], d["Y_test"]
            # Per interval from NKFB22's own (RK45) states, and the self-loop, against their labels.
            per = np.abs(predict(x_test) - y_test).mean(axis=0)
            loop = metrics.self_loop(predict, traj).reshape(-1, 4)
            result["nkfb22_labels"] = {"per_interval_mae": per.tolist(),
                                       "self_loop_mae": np.abs(loop - y_test).mean(axis=0).tolist(),
                                       "labels": str(npz)}
        else:
            result["nkfb22_labels"] = f"skipped: {npz} not found"
    result["random_intervals"] = random_intervals(net, cvode_truth(plant), 1000, seed=2024)
    return result


def format_text(result: dict) -> str:
    lines = [f"model {result['model']} (plant {result['plant']}, dT = {result['dt']} s), C++ MLP vs CVODE"]

    def fmt(values: list[float]) -> str:
        return "[" + ", ".join(f"{v:.3e}" for v in values) + "]"

    for key, value in result.items():
        if isinstance(value, dict):
            lines.append(f"  {key}:")
            for k, v in value.items():
                lines.append(f"    {k:18s} {fmt(v) if isinstance(v, list) else v}")
        elif key not in ("model", "plant", "dt"):
            lines.append(f"  {key}: {value}")
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m pinnpid.train.validate", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("model", help=".pinn weight file")
    parser.add_argument("--plant", help="a user's plant FILE.py:NAME (a built-in plant needs none)")
    parser.add_argument("--data", help="measured intervals .npz (t, x0, u, x) to evaluate on")
    parser.add_argument("--log", help="a measured log .npz (t, x, u) for the multi-step self-loop score")
    parser.add_argument("--horizon", type=int, default=20, help="intervals per self-loop on --log (default 20)")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    args = parser.parse_args(argv)
    try:
        plant = load_plant(args.plant) if args.plant else None
        result = evaluate_model_file(args.model, plant, args.data, args.log, args.horizon)
    except (ValueError, pinnpid.WeightFileError) as error:  # PlantError and DataError are ValueErrors
        print(f"validate: {error}", file=sys.stderr)
        return 2
    print(json.dumps(result) if args.json else format_text(result))
    return 0


if __name__ == "__main__":
    sys.exit(main())
