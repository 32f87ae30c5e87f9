"""Accuracy of a transition-map model against CVODE trajectories.

Both metrics are mean absolute errors per state coordinate over every sample of every interval:
- per-interval: each interval starts from the *true* state, phi(t_j, x_k, u_k) vs x(t_j);
- self-loop: the model feeds itself, x^_{k+1} = phi(dt, x^_k, u_k) from x^_0 = x_0 (the rollout
  the controller does over its horizon), phi(t_j, x^_k, u_k) vs x(t_j).
`measured_self_loop_mae` is the self-loop on a measured log, without the true states: what a
user can score a model on with their own data.
`predict` maps rows z = [t, x0, u] (2-D float64 array) to states (2-D array): the torch model
during training, the C++ MLP (`pinnpid.Mlp.forward`) for the reported numbers.
"""
from __future__ import annotations

from typing import Callable

import numpy as np

from .data import Trajectory

Predictor = Callable[[np.ndarray], np.ndarray]


def _rows(times: np.ndarray, x: np.ndarray, u: np.ndarray) -> np.ndarray:
    s = len(times)
    return np.hstack([times[:, None], np.tile(x, (s, 1)), np.tile(u, (s, 1))])


def per_interval_mae(predict: Predictor, traj: Trajectory) -> np.ndarray:
    z = np.vstack([_rows(traj.sample_times, x, u) for x, u in zip(traj.x_start, traj.inputs)])
    pred = predict(z).reshape(traj.states.shape)
    return np.mean(np.abs(pred - traj.states), axis=(0, 1))


def self_loop(predict: Predictor, traj: Trajectory) -> np.ndarray:
    """Predicted states (K, S, n) of the self-loop rollout."""
    x = traj.x_start[0].copy()
    out = []
    for u in traj.inputs:
        xs = predict(_rows(traj.sample_times, x, u))
        out.append(xs)
        x = xs[-1]  # the last sample time is dt
    return np.array(out)


def self_loop_mae(predict: Predictor, traj: Trajectory) -> np.ndarray:
    return np.mean(np.abs(self_loop(predict, traj) - traj.states), axis=(0, 1))


def summarize(predict: Predictor, trajectories: list[Trajectory]) -> dict[str, list[float]]:
    """Per-coordinate MAEs, averaged over trajectories."""
    per = np.mean([per_interval_mae(predict, t) for t in trajectories], axis=0)
    loop = np.mean([self_loop_mae(predict, t) for t in trajectories], axis=0)
    return {"per_interval_mae": per.tolist(), "self_loop_mae": loop.tolist()}


def measured_self_loop_mae(predict: Predictor, states: np.ndarray, inputs: np.ndarray, dt: float,
                           horizon: int = 20) -> tuple[np.ndarray, int]:
    """`horizon`-step self-loops on a measured log at the interval boundaries (`states` (J + 1, n),
    `inputs` (J, m); `measured.boundaries_from_log`): one window from every boundary that has
    `horizon` intervals after it, started from the measured state and compared with the measured
    states. Returns the MAE per coordinate over every window and step, and the window count.

    Sensor noise enters the score once per compared state and does not compound, while the
    model's errors do: on noisy data it tells models apart that a one-interval score cannot
    (docs/mismatch.md, "Choosing lam without the real plant")."""
    states, inputs = np.asarray(states, dtype=np.float64), np.asarray(inputs, dtype=np.float64)
    if horizon < 1:
        raise ValueError(f"the self-loop horizon must be at least 1 interval, got {horizon}")
    windows = inputs.shape[0] - horizon + 1
    if windows < 1:
        raise ValueError(f"a {horizon}-step self-loop needs at least {horizon} intervals, the log has {inputs.shape[0]}")
    x = states[:windows].copy()
    errors = np.zeros(states.shape[1])
    for j in range(horizon):
        x = predict(np.column_stack([np.full(windows, dt), x, inputs[j:j + windows]]))
        errors += np.abs(x - states[j + 1:j + 1 + windows]).sum(axis=0)
    return errors / (windows * horizon), windows
