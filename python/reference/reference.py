"""PyTorch reference of one step of the C++ adaptive PID controller (issue 6).

The C++ controller is ``pinnpid::AdaptivePid`` (``cpp/include/pinnpid/adaptive_pid.hpp``) with
its horizon problem ``pinnpid::detail::HorizonProblem``
(``cpp/include/pinnpid/detail/horizon_problem.hpp``). This module re-implements the same
mathematics independently:

* the model is rebuilt from the ``.pinn`` file's arrays as a float64 torch module
  (``TorchMlp``, the semantics of ``models/FORMAT.md`` and ``detail/mlp_evaluation.hpp``);
* the horizon cost is written with torch operations (``HorizonCost``), and its gradient comes
  from ``torch.autograd``, not from a hand-written adjoint;
* the optimiser (``ReferenceController.step``) repeats the projected Adam iterations of
  ``AdaptivePid::optimise`` / ``AdaptivePid::adam_update`` for the first step of a fresh
  controller.

The settings dictionary uses the keys (and defaults) of the pybind11 binding
``pinnpid.AdaptivePid``: the C++ defaults of ``AdaptivePidSettings`` with dt, the state domain
and the input box read from the weight file (``PinnModel::default_settings``).

Everything is float64; the reference is for checking the C++ numbers, not for speed.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Mapping, Optional, Sequence, Union

import numpy as np
import torch
from torch import nn

from ..train import weight_file

DTYPE = torch.float64
ArrayLike = Union[np.ndarray, Sequence[float], float]

# The binding's settings keys with the C++ defaults of AdaptivePidSettings / AdamSettings /
# BarrierSettings. None: the default depends on the model (dt, boxes, sizes) and is filled in by
# ReferenceController. gain_lower and gain_upper have no default.
DEFAULT_SETTINGS: dict[str, Any] = {
    "horizon": 20,
    "dt": None,                      # the weight file's dt
    "state_weight": None,            # ones (n)
    "input_weight": None,            # 0.01 (m)
    "terminal_weight": None,         # ones (n)
    "regularization_weight": 1.0,
    "reference_init": None,          # zeros (n)
    "gain_structure": "per_coordinate",
    "derivative_signal": "error_difference",
    "gain_schedule": "per_step",
    "quadrature": "trapezoid",
    "saturation": "smooth",
    "saturation_width": 0.02,
    "input_lower": None,             # the weight file's input box
    "input_upper": None,
    "gain_lower": None,              # required
    "gain_upper": None,              # required
    "initial_gains": None,           # centre of the gain box
    "initial_input": None,           # zeros (m)
    "state_lower": None,             # the weight file's state box
    "state_upper": None,
    "domain_margin": 0.05,
    "anti_windup": True,
    "adam_learning_rate": 1e-2,
    "adam_beta1": 0.9,
    "adam_beta2": 0.999,
    "adam_epsilon": 1e-7,
    "adam_reset_moments": True,
    "barrier_rho_start": 1e4,
    "barrier_rho_end": 1e-3,
    "barrier_iterations": 100,
    "max_iterations": 16000,
    "gain_tolerance": 1e-6,
    "budget_us": 0.0,
    "budget_margin": 0.25,
    "deterministic": False,
}

_CHOICES = {
    "gain_structure": ("per_coordinate", "full_matrix"),
    "derivative_signal": ("error_difference", "velocity_error"),
    "gain_schedule": ("held", "per_step", "one_step_ahead"),
    "quadrature": ("trapezoid", "simpson"),
    "saturation": ("hard", "smooth"),
}


def relative_error(got: ArrayLike, expected: ArrayLike) -> float:
    """max |got - expected| / max |expected| (max-norm relative error; absolute if expected is 0)."""
    got_array = np.asarray(got, dtype=np.float64)
    expected_array = np.asarray(expected, dtype=np.float64)
    scale = float(np.max(np.abs(expected_array))) if expected_array.size else 0.0
    difference = float(np.max(np.abs(got_array - expected_array))) if expected_array.size else 0.0
    return difference / scale if scale > 0.0 else difference


def _tensor(values: ArrayLike) -> torch.Tensor:
    return torch.as_tensor(np.asarray(values, dtype=np.float64), dtype=DTYPE)


# ---- the model ------------------------------------------------------------------------------

class TorchMlp(nn.Module):
    """The tanh MLP of a ``.pinn`` file in float64 torch.

    Mirrors ``pinnpid::Mlp::forward`` / ``DynamicMlp::forward`` (``detail/mlp_evaluation.hpp``:
    ``scale_input``, ``propagate_hidden``, ``compute_plain_output``, ``apply_output_form``)::

        s = (z - input_offset) * input_scale
        h_1 = tanh(W_0 s + b_0),  h_{l+1} = tanh(W_l h_l + b_l)
        y_plain = (W_L h_L + b_L) * output_scale + output_offset
        y = y_plain  or  y = x0 + t * y_plain  (z = [t, x0, u], initial_state_residual)

    Jacobians are left to torch (autograd, ``torch.func.jacfwd`` / ``jacrev``).
    """

    def __init__(self, weights: weight_file.MlpWeights) -> None:
        super().__init__()
        self.output_form = weights.output_form
        self.layer_sizes = list(weights.layer_sizes)
        self.input_size = self.layer_sizes[0]
        self.output_size = self.layer_sizes[-1]
        self.plant = weights.plant
        self.dt = float(weights.dt)
        self.t_max = float(weights.t_max)
        self.state_lower = np.asarray(weights.state_lower, dtype=np.float64).copy()
        self.state_upper = np.asarray(weights.state_upper, dtype=np.float64).copy()
        self.input_lower = np.asarray(weights.input_lower, dtype=np.float64).copy()
        self.input_upper = np.asarray(weights.input_upper, dtype=np.float64).copy()
        for l, (w, b) in enumerate(zip(weights.weights, weights.biases)):
            self.register_buffer(f"weight_{l}", _tensor(w))
            self.register_buffer(f"bias_{l}", _tensor(b))
        self.layer_count = len(weights.weights)
        for name in ("input_offset", "input_scale", "output_offset", "output_scale"):
            self.register_buffer(name, _tensor(getattr(weights, name)))

    @classmethod
    def from_file(cls, path: Union[str, Path]) -> "TorchMlp":
        """Reads (and checks) a ``.pinn`` file with ``train.weight_file.read_weight_file``."""
        return cls(weight_file.read_weight_file(path))

    @property
    def residual(self) -> bool:
        return self.output_form == weight_file.INITIAL_STATE_RESIDUAL and self.input_size >= 1 + self.output_size

    def layers(self) -> list[tuple[torch.Tensor, torch.Tensor]]:
        """(W_l, b_l) of every layer, the output layer last."""
        buffers = self._buffers
        return [(buffers[f"weight_{l}"], buffers[f"bias_{l}"]) for l in range(self.layer_count)]

    def forward(self, z: torch.Tensor) -> torch.Tensor:
        """y(z) for one input (In,) or a batch (k, In)."""
        single = z.dim() == 1
        batch = z.unsqueeze(0) if single else z
        buffers = self._buffers
        h = (batch - buffers["input_offset"]) * buffers["input_scale"]
        layers = self.layers()
        for w, b in layers[:-1]:
            h = torch.tanh(torch.nn.functional.linear(h, w, b))
        w, b = layers[-1]
        plain = torch.nn.functional.linear(h, w, b) * buffers["output_scale"] + buffers["output_offset"]
        if self.residual:
            y = batch[:, 1:1 + self.output_size] + batch[:, :1] * plain
        else:
            y = plain
        return y[0] if single else y


# ---- constraints ----------------------------------------------------------------------------

class SecondOrderRouthHurwitzTorch:
    """``pinnpid::SecondOrderRouthHurwitz`` (gain_constraint.hpp): g(F) = (Kd + D)(Kp + K) - M Ki
    for the plant M z'' + D z' + K z = u (no default plant: its M, D, K are given)."""

    def __init__(self, mass: float, damping: float, stiffness: float) -> None:
        self.mass = float(mass)
        self.damping = float(damping)
        self.stiffness = float(stiffness)

    @classmethod
    def like(cls, constraint: Any) -> "SecondOrderRouthHurwitzTorch":
        """The same barrier as ``constraint`` (``pinnpid.SecondOrderRouthHurwitz`` or this class)."""
        return cls(constraint.mass, constraint.damping, constraint.stiffness)

    def __call__(self, gains: torch.Tensor) -> torch.Tensor:
        kp, ki, kd = gains[..., 0], gains[..., 1], gains[..., 2]
        return (kd + self.damping) * (kp + self.stiffness) - self.mass * ki


# ---- settings -------------------------------------------------------------------------------

@dataclass
class Config:
    """The resolved settings (``AdaptivePidSettings`` with the model's defaults filled in)."""

    n: int
    m: int
    horizon: int                 # as configured
    dt: float
    state_weight: np.ndarray
    input_weight: np.ndarray
    terminal_weight: np.ndarray
    mu: float
    reference_init: np.ndarray
    gain_structure: str
    derivative_signal: str
    gain_schedule: str
    quadrature: str
    saturation: str
    saturation_width: float
    input_lower: np.ndarray
    input_upper: np.ndarray
    gain_lower: np.ndarray
    gain_upper: np.ndarray
    initial_gains: Optional[np.ndarray]
    initial_input: np.ndarray
    state_lower: np.ndarray
    state_upper: np.ndarray
    domain_margin: float
    adam_learning_rate: float
    adam_beta1: float
    adam_beta2: float
    adam_epsilon: float
    adam_reset_moments: bool
    barrier_rho_start: float
    barrier_rho_end: float
    barrier_iterations: int
    max_iterations: int
    gain_tolerance: float

    @property
    def gain_count(self) -> int:
        """``HorizonProblem::gain_count``: 3 m per coordinate, 3 n m for the full matrix."""
        return 3 * self.m if self.gain_structure == "per_coordinate" else 3 * self.n * self.m

    @property
    def effective_horizon(self) -> int:
        """``HorizonProblem::horizon``: 1 for one_step_ahead."""
        return 1 if self.gain_schedule == "one_step_ahead" else self.horizon

    @property
    def gain_vectors(self) -> int:
        """``HorizonProblem::gain_vectors``."""
        return self.effective_horizon if self.gain_schedule == "per_step" else 1

    @property
    def parameter_count(self) -> int:
        """``HorizonProblem::parameters``."""
        return self.gain_count * self.gain_vectors

    @property
    def start_gains(self) -> np.ndarray:
        """The gains of a fresh controller (``AdaptivePid::reset``)."""
        if self.initial_gains is not None and self.initial_gains.size == self.gain_count:
            return self.initial_gains.copy()
        return 0.5 * (self.gain_lower + self.gain_upper)


def _vector(value: Any, size: int, default: Optional[np.ndarray], name: str) -> np.ndarray:
    if value is None:
        if default is None:
            raise ValueError(f"settings: {name} is required")
        return np.array(default, dtype=np.float64)
    array = np.atleast_1d(np.asarray(value, dtype=np.float64)).reshape(-1)
    if array.size != size:
        raise ValueError(f"settings: {name} needs {size} entries, got {array.size}")
    return array


def resolve_settings(mlp: TorchMlp, settings: Mapping[str, Any]) -> Config:
    """Fills in the defaults as the binding does (C++ defaults; dt and the boxes from the file)."""
    unknown = set(settings) - set(DEFAULT_SETTINGS)
    if unknown:
        raise ValueError(f"settings: unknown keys {sorted(unknown)}")
    s = {**DEFAULT_SETTINGS, **{k: v for k, v in settings.items() if v is not None}}
    n = mlp.output_size
    m = mlp.input_size - 1 - n
    if m < 1:
        raise ValueError("the model input must be [t, x (n), u (m >= 1)]")
    for key, choices in _CHOICES.items():
        if s[key] not in choices:
            raise ValueError(f"settings: {key} must be one of {choices}, got {s[key]!r}")
    structure = s["gain_structure"]
    p = 3 * m if structure == "per_coordinate" else 3 * n * m
    if structure == "per_coordinate" and m > n:
        raise ValueError("per_coordinate needs at most as many inputs as states")
    if structure == "per_coordinate" and s["derivative_signal"] == "velocity_error" and n != 2 * m:
        raise ValueError("velocity_error needs a state [positions; velocities] with n == 2 m")
    infinite = np.full(n, np.inf)
    state_lower = mlp.state_lower if mlp.state_lower.size == n else -infinite
    state_upper = mlp.state_upper if mlp.state_upper.size == n else infinite
    initial_gains = None if s["initial_gains"] is None else _vector(s["initial_gains"], p, None, "initial_gains")
    config = Config(
        n=n, m=m, horizon=int(s["horizon"]),
        dt=float(s["dt"]) if s["dt"] is not None else mlp.dt,
        state_weight=_vector(s["state_weight"], n, np.ones(n), "state_weight"),
        input_weight=_vector(s["input_weight"], m, np.full(m, 0.01), "input_weight"),
        terminal_weight=_vector(s["terminal_weight"], n, np.ones(n), "terminal_weight"),
        mu=float(s["regularization_weight"]),
        reference_init=_vector(s["reference_init"], n, np.zeros(n), "reference_init"),
        gain_structure=structure, derivative_signal=s["derivative_signal"], gain_schedule=s["gain_schedule"],
        quadrature=s["quadrature"], saturation=s["saturation"], saturation_width=float(s["saturation_width"]),
        input_lower=_vector(s["input_lower"], m, mlp.input_lower if mlp.input_lower.size == m else None,
                            "input_lower"),
        input_upper=_vector(s["input_upper"], m, mlp.input_upper if mlp.input_upper.size == m else None,
                            "input_upper"),
        gain_lower=_vector(s["gain_lower"], p, None, "gain_lower"),
        gain_upper=_vector(s["gain_upper"], p, None, "gain_upper"),
        initial_gains=initial_gains,
        initial_input=_vector(s["initial_input"], m, np.zeros(m), "initial_input"),
        state_lower=_vector(s["state_lower"], n, state_lower, "state_lower"),
        state_upper=_vector(s["state_upper"], n, state_upper, "state_upper"),
        domain_margin=float(s["domain_margin"]),
        adam_learning_rate=float(s["adam_learning_rate"]), adam_beta1=float(s["adam_beta1"]),
        adam_beta2=float(s["adam_beta2"]), adam_epsilon=float(s["adam_epsilon"]),
        adam_reset_moments=bool(s["adam_reset_moments"]),
        barrier_rho_start=float(s["barrier_rho_start"]), barrier_rho_end=float(s["barrier_rho_end"]),
        barrier_iterations=int(s["barrier_iterations"]),
        max_iterations=int(s["max_iterations"]), gain_tolerance=float(s["gain_tolerance"]),
    )
    if not 1 <= config.horizon:
        raise ValueError("settings: horizon must be at least 1")
    if not np.all(config.gain_lower <= config.gain_upper):
        raise ValueError("settings: the gain box needs gain_lower <= gain_upper")
    if not np.all(config.input_lower < config.input_upper):
        raise ValueError("settings: the input box needs lower < upper")
    return config


# ---- the horizon cost -----------------------------------------------------------------------

@dataclass
class Rollout:
    """The result of one ``HorizonCost.rollout`` for a batch of B independent problems."""

    cost: torch.Tensor           # (B,)
    states: list[torch.Tensor]   # x_0 .. x_T, each (B, n)
    inputs: list[torch.Tensor]   # u_0 .. u_{T-1}, each (B, m) (optimiser saturation)


class HorizonCost:
    """The cost of problem (P6) as a differentiable torch function of the optimisation variables.

    Mirrors ``detail::HorizonProblem::configure`` (weights, saturation scale, quadrature weights,
    the gain layout) and ``HorizonProblem::evaluate`` (the rollout and the cost), j = 0..T-1::

        e_j = r_j - x_j,  E_j = [e_j; e_int_j; e_deri_j],  v_j = F_j E_j,  u_j = sat(v_j)
        x_{j+1} = phi(dT, x_j, u_j)
        e_int_{j+1} = e_int_j + dT r_j - sum_q w_q phi(tau_q, x_j, u_j)
        e_deri_{j+1} = (e_{j+1} - e_j) / dT
        C = sum_j dT/2 (e_j'Q e_j + u_j'R u_j) + mu sum_k Theta(F_k) + 1/2 e_T'Q_T e_T

    Held gains count Theta horizon times. The gradient is torch autograd's (the C++ side uses the
    adjoint sweep ``HorizonProblem::adjoint``). Every tensor carries a leading batch dimension B:
    B independent problems (one controller each) are evaluated at once, and the gradient of
    ``cost.sum()`` is each problem's own gradient.
    """

    def __init__(self, mlp: TorchMlp, config: Config, constraint: Optional[SecondOrderRouthHurwitzTorch] = None) -> None:
        self.mlp = mlp
        self.config = config
        self.constraint = constraint
        self.n, self.m, self.p = config.n, config.m, config.gain_count
        self.horizon = config.effective_horizon
        self.per_step = config.gain_schedule == "per_step"
        self.dt = config.dt
        self.q = _tensor(config.state_weight)
        # one_step_ahead: horizon 1 and terminal weight dT Q (GainSchedule::kOneStepAhead).
        self.q_terminal = (_tensor(config.dt * config.state_weight) if config.gain_schedule == "one_step_ahead"
                           else _tensor(config.terminal_weight))
        self.r = _tensor(config.input_weight)
        self.mu = config.mu
        self.lower = _tensor(config.input_lower)
        self.upper = _tensor(config.input_upper)
        # s = saturation_width * half-width of the input box (kept positive).
        self.width = torch.clamp(_tensor(config.saturation_width * 0.5 * (config.input_upper - config.input_lower)),
                                 min=np.finfo(np.float64).tiny)
        self.simpson = config.quadrature == "simpson"
        if self.simpson:
            self.w_start, self.w_mid, self.w_end = config.dt / 6.0, 4.0 * config.dt / 6.0, config.dt / 6.0
        else:
            self.w_start, self.w_mid, self.w_end = config.dt / 2.0, 0.0, config.dt / 2.0

    # -- pieces ---------------------------------------------------------------------------------

    def gain_vector(self, parameters: torch.Tensor, j: int) -> torch.Tensor:
        """``HorizonProblem::gains_of``: the gain vectors (B, p) of horizon step j."""
        return parameters[:, j * self.p:(j + 1) * self.p] if self.per_step else parameters[:, :self.p]

    def pid_output(self, gains: torch.Tensor, e: torch.Tensor, e_int: torch.Tensor,
                   e_deri: torch.Tensor) -> torch.Tensor:
        """``HorizonProblem::pid_output``: v = F [e; e_int; e_deri] in the gain layout.

        per_coordinate: v_i = Kp_i e_i + Ki_i e_int_i + Kd_i e_deri_i (velocity_error: Kd_i e_{m+i});
        full_matrix: F is m x 3n, row-major.
        """
        m = self.m
        if self.config.gain_structure == "per_coordinate":
            kp, ki, kd = gains[:, :m], gains[:, m:2 * m], gains[:, 2 * m:3 * m]
            derivative = e[:, m:2 * m] if self.config.derivative_signal == "velocity_error" else e_deri[:, :m]
            return kp * e[:, :m] + ki * e_int[:, :m] + kd * derivative
        matrix = gains.reshape(-1, m, 3 * self.n)
        return (matrix @ torch.cat([e, e_int, e_deri], dim=1).unsqueeze(2)).squeeze(2)

    def saturate(self, v: torch.Tensor) -> torch.Tensor:
        """``detail::smooth_clip`` (lo + s softplus((v-lo)/s) - s softplus((v-hi)/s)) or ``hard_clip``."""
        if self.config.saturation == "hard":
            return torch.clamp(v, self.lower, self.upper)
        zero = torch.zeros_like(v)
        a = (v - self.lower) / self.width
        b = (v - self.upper) / self.width
        # logaddexp(a, 0) = log(1 + e^a), overflow-free, with the exact logistic derivative.
        return self.lower + self.width * (torch.logaddexp(a, zero) - torch.logaddexp(b, zero))

    def regularizer(self, gains: torch.Tensor, inverse_rho: Union[float, torch.Tensor]) -> torch.Tensor:
        """``HorizonProblem::regularizer``: Theta = ||F||^2 - (1/rho) log g(F), +inf where g <= 0."""
        theta = torch.sum(gains * gains, dim=1)
        if self.constraint is None:
            return theta
        g = self.constraint(gains)
        feasible = g > 0
        safe = torch.where(feasible, g, torch.ones_like(g))
        return torch.where(feasible, theta - inverse_rho * torch.log(safe), torch.full_like(theta, math.inf))

    def feasible(self, gains: torch.Tensor) -> torch.Tensor:
        """``HorizonProblem::feasible`` of gain vectors (B, p) (or one vector (p,)): g(F) > 0."""
        if self.constraint is None:
            return torch.ones(gains.shape[:-1], dtype=torch.bool)
        return self.constraint(gains) > 0

    def model_step(self, x: torch.Tensor, u: torch.Tensor) -> tuple[torch.Tensor, Optional[torch.Tensor]]:
        """phi(dT, x, u), and phi(dT/2, x, u) for Simpson (one batched evaluation)."""
        t = torch.full((x.shape[0], 1), self.dt, dtype=DTYPE)
        z = torch.cat([t, x, u], dim=1)
        # forward() directly: the same computation without nn.Module's call overhead.
        if not self.simpson:
            return self.mlp.forward(z), None
        y = self.mlp.forward(torch.cat([z, torch.cat([0.5 * t, x, u], dim=1)]))
        return y[:x.shape[0]], y[x.shape[0]:]

    # -- the cost -------------------------------------------------------------------------------

    def rollout(self, parameters: torch.Tensor, x0: torch.Tensor, reference: torch.Tensor, e_int0: torch.Tensor,
                e_deri0: torch.Tensor, inverse_rho: Union[float, torch.Tensor] = 0.0) -> Rollout:
        """``HorizonProblem::evaluate`` (without the adjoint) for B problems: ``parameters`` (B, P),
        ``x0``, ``e_int0``, ``e_deri0`` (B, n), ``reference`` (B, T+1, n) (columns r_0..r_T),
        ``inverse_rho`` a number or (B,)."""
        x, e_int, e_deri = x0, e_int0, e_deri0
        e = reference[:, 0] - x
        cost = torch.zeros(x.shape[0], dtype=DTYPE)
        states, inputs = [x], []
        repeat = 1.0 if self.per_step else float(self.horizon)
        for j in range(self.horizon):
            gains = self.gain_vector(parameters, j)
            u = self.saturate(self.pid_output(gains, e, e_int, e_deri))
            x_next, x_mid = self.model_step(x, u)
            quadrature = self.w_start * x + self.w_end * x_next
            if x_mid is not None:
                quadrature = quadrature + self.w_mid * x_mid
            e_int_next = e_int + self.dt * reference[:, j] - quadrature
            e_next = reference[:, j + 1] - x_next
            e_deri_next = (e_next - e) / self.dt
            cost = cost + 0.5 * self.dt * (torch.sum(e * self.q * e, dim=1) + torch.sum(u * self.r * u, dim=1))
            if self.per_step or j == 0:
                cost = cost + self.mu * self.regularizer(gains, inverse_rho) * repeat
            x, e, e_int, e_deri = x_next, e_next, e_int_next, e_deri_next
            states.append(x)
            inputs.append(u)
        cost = cost + 0.5 * torch.sum(e * self.q_terminal * e, dim=1)
        return Rollout(cost, states, inputs)

    def __call__(self, parameters: torch.Tensor, x0: torch.Tensor, reference: torch.Tensor, e_int0: torch.Tensor,
                 e_deri0: torch.Tensor, inverse_rho: Union[float, torch.Tensor] = 0.0) -> torch.Tensor:
        """The costs (B,) alone: a pure function of its tensors (usable with torch.func, torch.compile)."""
        return self.rollout(parameters, x0, reference, e_int0, e_deri0, inverse_rho).cost


# ---- the controller -------------------------------------------------------------------------

GradientFunction = Callable[[np.ndarray, float], np.ndarray]


@dataclass
class Prepared:
    """The start of B rollouts as step() sees them: x_0, the reference columns, e_int_0, e_deri_0."""

    x: torch.Tensor          # (B, n)
    columns: torch.Tensor    # (B, T+1, n)
    e_int0: torch.Tensor     # (B, n)
    e_deri0: torch.Tensor    # (B, n)


class ReferenceController:
    """The first step of a fresh ``pinnpid::AdaptivePid`` in torch.

    ``settings`` takes the keys of the binding ``pinnpid.AdaptivePid`` (``DEFAULT_SETTINGS``);
    ``constraint`` is None or the plant's Routh-Hurwitz barrier (``pinnpid.SecondOrderRouthHurwitz``,
    e.g. ``pinnpid.BUILTIN_PLANTS["msd"]["stability_constraint"]``, or its torch twin). The reference keeps no controller state: every ``cost`` and ``step``
    is that of a controller just built (or reset), as the C++ controller sees its first sample.
    ``cost_batch`` / ``step_batch`` do the same for B independent controllers at once (one
    batched rollout: the per-case numbers are those of separate runs up to rounding).
    """

    def __init__(self, model_path: Union[str, Path], settings: Mapping[str, Any],
                 constraint: Any = None) -> None:
        self.mlp = TorchMlp.from_file(model_path)
        self.config = resolve_settings(self.mlp, settings)
        if constraint is not None and self.config.gain_count != 3:
            raise ValueError("SecondOrderRouthHurwitz needs the three gains [Kp, Ki, Kd] of a single-input plant")
        self.constraint = SecondOrderRouthHurwitzTorch.like(constraint) if constraint is not None else None
        self.problem = HorizonCost(self.mlp, self.config, self.constraint)

    # -- sizes ------------------------------------------------------------------------------------

    @property
    def horizon(self) -> int:
        return self.config.effective_horizon

    @property
    def gain_count(self) -> int:
        return self.config.gain_count

    @property
    def parameter_count(self) -> int:
        return self.config.parameter_count

    def start_parameters(self) -> np.ndarray:
        """``AdaptivePid::reset``: the start gains, once per gain vector."""
        return np.tile(self.config.start_gains, self.config.gain_vectors)

    # -- inputs -----------------------------------------------------------------------------------

    def reference_columns(self, reference: ArrayLike) -> np.ndarray:
        """``AdaptivePid::load_reference``: columns r_0..r_T as rows (T+1, n); missing columns
        hold the last one. (Non-finite entries are not replaced here: pass finite references.)"""
        r = np.asarray(reference, dtype=np.float64)
        if r.ndim == 1:
            r = r[:, None]
        if r.ndim != 2 or r.shape[0] != self.config.n or r.shape[1] < 1:
            raise ValueError(f"reference must be (n,) or (n, k) with n = {self.config.n}")
        return np.stack([r[:, min(j, r.shape[1] - 1)] for j in range(self.horizon + 1)])

    def initial_input(self) -> np.ndarray:
        """The input held before the first step: initial_input clamped to the input box."""
        return np.clip(self.config.initial_input, self.config.input_lower, self.config.input_upper)

    def initial_conditions(self, x: torch.Tensor, columns: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``AdaptivePid::prepare_initial_conditions`` without a previous measurement::

            e_int_0 = 0,  e_deri_0 = (r_0 - reference_init) / dT - d/dt phi(0, x_0, u_init)

        with d/dt phi by autograd (column t of the Jacobian); x (B, n), columns (B, T+1, n).
        """
        batch = x.shape[0]
        u_init = _tensor(self.initial_input()).expand(batch, -1)
        z = torch.cat([torch.zeros(batch, 1, dtype=DTYPE), x, u_init], dim=1)
        z.requires_grad_(True)
        y = self.mlp.forward(z)
        # d y_i / d t for every row: one reverse sweep per output (the rows are independent).
        dphi_dt = torch.stack([torch.autograd.grad(y[:, i].sum(), z, retain_graph=True)[0][:, 0]
                               for i in range(self.config.n)], dim=1)
        e_int0 = torch.zeros(batch, self.config.n, dtype=DTYPE)
        e_deri0 = (columns[:, 0] - _tensor(self.config.reference_init)) / self.config.dt - dphi_dt
        return e_int0, e_deri0.detach()

    def prepare(self, xs: ArrayLike, references: Sequence[ArrayLike]) -> Prepared:
        """x (B, n) and B references ((n,) or (n, k) each) as the rollout's start."""
        x = _tensor(np.atleast_2d(np.asarray(xs, dtype=np.float64)))
        if x.shape[1] != self.config.n or len(references) != x.shape[0]:
            raise ValueError(f"need states (B, {self.config.n}) and B references")
        columns = _tensor(np.stack([self.reference_columns(r) for r in references]))
        e_int0, e_deri0 = self.initial_conditions(x, columns)
        return Prepared(x, columns, e_int0, e_deri0)

    def rho(self, iteration: int) -> float:
        """The barrier's rho at ``iteration`` (``AdaptivePid::inverse_rho`` before the 1/rho):
        linear in the iteration index over barrier_iterations (0: max_iterations), then held at
        rho_end."""
        c = self.config
        length = c.barrier_iterations if c.barrier_iterations > 0 else c.max_iterations
        fraction = (min(iteration, length - 1) / (length - 1)) if length > 1 else 1.0
        return c.barrier_rho_start + (c.barrier_rho_end - c.barrier_rho_start) * fraction

    def inverse_rho(self, iteration: int) -> float:
        """``AdaptivePid::inverse_rho``: 1/rho(iteration); 0 without a constraint."""
        return 0.0 if self.constraint is None else 1.0 / self.rho(iteration)

    def in_domain(self, x: np.ndarray) -> bool:
        """``AdaptivePid::in_domain``: the state box widened by domain_margin times its width."""
        lo, hi = self.config.state_lower, self.config.state_upper
        margin = self.config.domain_margin * (hi - lo)
        finite = np.isfinite(lo) & np.isfinite(hi)
        with np.errstate(invalid="ignore"):
            inside = (x >= lo - margin) & (x <= hi + margin)
        return bool(np.all(~finite | inside))

    # -- the cost ---------------------------------------------------------------------------------

    def cost(self, x: ArrayLike, reference: ArrayLike, parameters: ArrayLike,
             rho: float = 1.0) -> tuple[float, np.ndarray]:
        """``AdaptivePid::cost``: the horizon cost at ``parameters`` and its gradient (autograd),
        for a fresh controller. The barrier (if any) uses 1/rho."""
        costs, gradients = self.cost_batch(np.asarray(x, dtype=np.float64)[None], [reference],
                                           np.asarray(parameters, dtype=np.float64)[None], rho)
        return float(costs[0]), gradients[0]

    def cost_batch(self, xs: ArrayLike, references: Sequence[ArrayLike], parameters: ArrayLike,
                   rho: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
        """``cost`` of B fresh controllers: xs (B, n), B references, parameters (B, P)."""
        start = self.prepare(xs, references)
        theta = _tensor(np.atleast_2d(parameters))
        if theta.shape != (start.x.shape[0], self.parameter_count):
            raise ValueError(f"parameters needs shape (B, {self.parameter_count})")
        value, gradient = self.cost_and_gradient(theta, start, 1.0 / rho)
        return value.numpy().copy(), gradient.numpy().copy()

    def cost_and_gradient(self, theta: torch.Tensor, start: Prepared,
                          inverse_rho: Union[float, torch.Tensor]) -> tuple[torch.Tensor, torch.Tensor]:
        """One evaluate() with gradient: costs (B,) and gradients (B, P) by autograd."""
        variables = theta.detach().requires_grad_(True)
        value = self.problem(variables, start.x, start.columns, start.e_int0, start.e_deri0, inverse_rho)
        (gradient,) = torch.autograd.grad(value.sum(), variables)
        return value.detach(), gradient

    # -- the optimiser ----------------------------------------------------------------------------

    def make_feasible(self, gains: torch.Tensor) -> torch.Tensor:
        """``AdaptivePid::make_feasible`` for one gain vector (p,): mix infeasible gains towards
        the start gains, weight 1/2, 1/4, ... (40 tries), else take the start gains."""
        if bool(self.problem.feasible(gains)):
            return gains
        anchor = _tensor(self.config.start_gains)
        weight = 0.5
        trial = gains
        for _ in range(40):
            trial = weight * gains + (1.0 - weight) * anchor
            if bool(self.problem.feasible(trial)):
                break
            weight *= 0.5
        return trial if bool(self.problem.feasible(trial)) else anchor

    def adam_update(self, theta: torch.Tensor, gradient: torch.Tensor, moment1: torch.Tensor, moment2: torch.Tensor,
                    step: int) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        """``AdaptivePid::adam_update`` for B rows: one Adam step (t = ``step``, counted from 1),
        clipped to the gain box (NaN keeps the old value), each gain vector with g <= 0 halved
        towards its previous value up to 30 times (else kept).

        Returns the new parameters, both moments and the largest change of each row (B,).
        """
        c = self.config
        b1, b2 = c.adam_beta1, c.adam_beta2
        correction1 = 1.0 - b1 ** step
        correction2 = 1.0 - b2 ** step
        moment1 = b1 * moment1 + (1.0 - b1) * gradient
        moment2 = b2 * moment2 + (1.0 - b2) * gradient * gradient
        update = c.adam_learning_rate * (moment1 / correction1) / (torch.sqrt(moment2 / correction2) + c.adam_epsilon)
        lower = _tensor(np.tile(c.gain_lower, c.gain_vectors))
        upper = _tensor(np.tile(c.gain_upper, c.gain_vectors))
        raw = theta - update
        candidate = torch.where(torch.isnan(raw), theta, torch.clamp(raw, lower, upper))
        if self.constraint is not None:
            p = self.gain_count
            batch = theta.shape[0]
            trial = candidate.reshape(batch, c.gain_vectors, p).clone()
            previous = theta.reshape(batch, c.gain_vectors, p)
            for _ in range(30):
                infeasible = ~self.problem.feasible(trial)
                if not bool(infeasible.any()):
                    break
                trial = torch.where(infeasible.unsqueeze(-1), 0.5 * (trial + previous), trial)
            trial = torch.where(self.problem.feasible(trial).unsqueeze(-1), trial, previous)
            candidate = trial.reshape(batch, -1)
        change = torch.amax(torch.abs(candidate - theta), dim=1)
        return candidate, moment1, moment2, change

    def step(self, x: ArrayLike, reference: ArrayLike, iterations: Optional[int] = None,
             gradient: Optional[GradientFunction] = None) -> dict[str, Any]:
        """``AdaptivePid::step`` -> ``optimise`` for the first sample of a fresh controller, with the
        deterministic stopping rule: at most ``iterations`` (default max_iterations) Adam iterations,
        stopping early once the largest gain change is below gain_tolerance; then the cost at the
        final parameters (1/rho of the last iteration) and u = clip(F_0 E_0) to the input box.

        ``gradient``, if given, replaces autograd: a function of (parameters, rho) (numpy, one
        case) returning the gradient to feed Adam (for example the C++ adjoint
        ``pinnpid.AdaptivePid.cost`` of a fresh controller), which isolates the optimiser from the
        gradient's rounding.

        Returns input, gains, parameters, cost, iterations, termination, status, horizon,
        predicted_states (T+1, n), predicted_inputs (T, m), and the trace: ``trajectory`` (the
        parameters before each iteration and after the last), ``gradients`` (the gradient Adam
        was fed in each iteration) and ``autograd_gradients`` (torch's at the same parameters:
        the same as ``gradients`` unless ``gradient`` is given).
        """
        wrapped = None if gradient is None else (lambda values, rho: gradient(values[0], rho)[None])
        return self.step_batch(np.asarray(x, dtype=np.float64)[None], [reference], iterations, wrapped)[0]

    def step_batch(self, xs: ArrayLike, references: Sequence[ArrayLike], iterations: Optional[int] = None,
                   gradient: Optional[GradientFunction] = None) -> list[dict[str, Any]]:
        """``step`` for B fresh controllers at once (``gradient`` then maps (B, P) parameters and
        rho to (B, P) gradients). Returns one result per controller."""
        c = self.config
        limit = c.max_iterations if iterations is None else int(iterations)
        start = self.prepare(xs, references)
        batch, p, vectors = start.x.shape[0], self.gain_count, c.gain_vectors
        # reset() + warm_start(): the shift of a fresh per-step sequence changes nothing; make
        # every gain vector feasible.
        first = _tensor(self.start_parameters())
        first = torch.cat([self.make_feasible(first[k * p:(k + 1) * p]) for k in range(vectors)])
        theta = first.expand(batch, -1).clone()
        in_domain = np.array([self.in_domain(row) for row in start.x.numpy()])
        active = torch.tensor(in_domain, dtype=torch.bool)  # a copy: updated in place below
        finite = torch.ones(batch, dtype=torch.bool)
        converged = torch.zeros(batch, dtype=torch.bool)
        counts = torch.zeros(batch, dtype=torch.long)
        moment1 = torch.zeros_like(theta)
        moment2 = torch.zeros_like(theta)
        trajectory, fed, own = [theta.clone()], [], []
        for iteration in range(limit):
            if not bool(active.any()):
                break
            inverse_rho = self.inverse_rho(iteration)
            value, g = self.cost_and_gradient(theta, start, inverse_rho)
            own.append(g.clone())
            if gradient is not None:
                g = _tensor(gradient(theta.numpy().copy(), self.rho(iteration) if self.constraint else 1.0))
            bad = active & ~(torch.isfinite(value) & torch.all(torch.isfinite(g), dim=1))
            finite &= ~bad
            active &= ~bad
            fed.append(g.clone())
            candidate, new1, new2, change = self.adam_update(theta, g, moment1, moment2, iteration + 1)
            rows = active.unsqueeze(1)
            theta = torch.where(rows, candidate, theta)
            moment1 = torch.where(rows, new1, moment1)
            moment2 = torch.where(rows, new2, moment2)
            counts += active.long()
            done = active & (change < c.gain_tolerance)
            converged |= done
            active &= ~done
            trajectory.append(theta.clone())
        last = torch.clamp(counts - 1, min=0)
        inverse_rhos = torch.tensor([self.inverse_rho(int(k)) for k in last], dtype=DTYPE)
        with torch.no_grad():
            final = self.problem.rollout(theta, start.x, start.columns, start.e_int0, start.e_deri0, inverse_rhos)
            outputs = self.problem.pid_output(self.problem.gain_vector(theta, 0), start.columns[:, 0] - start.x,
                                              start.e_int0, start.e_deri0).numpy()
            fallback_outputs = self.problem.pid_output(_tensor(c.start_gains).expand(batch, -1),
                                                       start.columns[:, 0] - start.x, start.e_int0,
                                                       start.e_deri0).numpy()
        states = torch.stack(final.states, dim=1).numpy()
        inputs = torch.stack(final.inputs, dim=1).numpy()
        u_previous = self.initial_input()

        def apply(output: np.ndarray) -> np.ndarray:
            # AdaptivePid::apply: safe_clip of the PID output (NaN -> the previous input).
            return np.where(np.isnan(output), u_previous, np.clip(output, c.input_lower, c.input_upper))

        results = []
        for b in range(batch):
            count = int(counts[b])
            empty = np.zeros((0, theta.shape[1]))
            trace = {
                "trajectory": torch.stack([t[b] for t in trajectory[:count + 1]]).numpy(),
                "gradients": torch.stack([g[b] for g in fed[:count]]).numpy() if count else empty,
                "autograd_gradients": torch.stack([g[b] for g in own[:count]]).numpy() if count else empty,
            }
            cost = float(final.cost[b]) if bool(finite[b]) else math.nan
            # As in optimise(): the termination is set before the loop, so a non-finite cost or
            # gradient leaves "iteration_limit" (with the iterations taken before it).
            termination = "converged" if bool(converged[b]) else "iteration_limit"
            good = bool(in_domain[b]) and math.isfinite(cost) and bool(np.all(np.isfinite(states[b])))
            if not good:
                # apply_fallback(): the start gains on the measured error; the parameters go back.
                results.append({
                    "input": apply(fallback_outputs[b]), "gains": c.start_gains.copy(),
                    "parameters": first.numpy().copy(), "cost": math.nan, "iterations": count,
                    "termination": termination if in_domain[b] else "skipped",
                    "status": "non_finite_input_rejected" if in_domain[b] else "measurement_out_of_domain",
                    "horizon": self.horizon, "predicted_states": None, "predicted_inputs": None, **trace})
                continue
            predicted_in_domain = all(self.in_domain(state) for state in states[b, 1:])
            results.append({
                "input": apply(outputs[b]),
                "gains": theta[b, :p].numpy().copy(),
                "parameters": theta[b].numpy().copy(),
                "cost": cost,
                "iterations": count,
                "termination": termination,
                "status": termination if predicted_in_domain else "prediction_out_of_domain",
                "horizon": self.horizon,
                "predicted_states": states[b],
                "predicted_inputs": inputs[b],
                **trace,
            })
        return results
