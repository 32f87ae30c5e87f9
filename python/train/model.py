"""The PINN: a tanh MLP x(t) = phi(t, x0, u) with the same semantics as the C++ core.

The network evaluates, exactly as `cpp/include/pinnpid/mlp.hpp` does,

    s = (z - input_offset) * input_scale            z = [t, x0, u]
    h = tanh(W_l h + b_l), l = 1..L                 (h_0 = s)
    y_plain = (W_out h + b_out) * output_scale + output_offset
    y = y_plain                                     (form "plain", the paper's)
    y = x0 + t * y_plain                            (form "initial_state_residual")

so the exported weights reproduce the torch model bit-for-bit up to rounding. The residual form
makes phi(0, x0, u) = x0 hold exactly, which the controller relies on (u_0 and the derivative
error term use phi at t = 0).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import torch
from torch import nn

PLAIN = "plain"
INITIAL_STATE_RESIDUAL = "initial_state_residual"
OUTPUT_FORMS = (PLAIN, INITIAL_STATE_RESIDUAL)


@dataclass
class Architecture:
    """Layer sizes and output form of a PINN."""

    input_size: int
    hidden: int
    layers: int
    output_size: int
    output_form: str = INITIAL_STATE_RESIDUAL

    def __post_init__(self) -> None:
        if self.output_form not in OUTPUT_FORMS:
            raise ValueError(f"output_form must be one of {OUTPUT_FORMS}, got {self.output_form!r}")
        if self.output_form == INITIAL_STATE_RESIDUAL and self.input_size < 1 + self.output_size:
            raise ValueError("initial_state_residual needs z = [t, x0 (output_size), u...]")


@dataclass
class Scaling:
    """Affine input and output scaling, stored in the weight file with the weights."""

    input_offset: np.ndarray
    input_scale: np.ndarray
    output_offset: np.ndarray
    output_scale: np.ndarray = field(default_factory=lambda: np.ones(1))

    @staticmethod
    def from_boxes(t_max: float, state_lower: np.ndarray, state_upper: np.ndarray,
                   input_lower: np.ndarray, input_upper: np.ndarray,
                   output_offset: np.ndarray, output_scale: np.ndarray) -> "Scaling":
        """Maps t in [0, t_max] and the state and input boxes onto [-1, 1]."""
        lower = np.concatenate([[0.0], state_lower, input_lower])
        upper = np.concatenate([[t_max], state_upper, input_upper])
        return Scaling(input_offset=0.5 * (lower + upper), input_scale=2.0 / (upper - lower),
                       output_offset=np.asarray(output_offset, dtype=np.float64),
                       output_scale=np.asarray(output_scale, dtype=np.float64))


class PinnMlp(nn.Module):
    """tanh MLP with the C++ core's scaling and output form, plus the exact time derivative.

    `forward(z, with_time_derivative=True)` returns (phi, dphi/dt) by propagating the tangent
    along t through the layers (forward-mode, same cost as a second forward pass). The physics
    residual needs dphi/dt at every collocation point, and doing it this way is several times
    cheaper than one autograd backward per output component. One forward call serves data and
    physics points together, which DistributedDataParallel requires (one forward per backward).
    """

    def __init__(self, arch: Architecture, scaling: Scaling, dtype: torch.dtype = torch.float64,
                 seed: int = 0) -> None:
        super().__init__()
        self.arch = arch
        gen = torch.Generator().manual_seed(seed)
        sizes = [arch.input_size] + [arch.hidden] * arch.layers + [arch.output_size]
        self.weights = nn.ParameterList()
        self.biases = nn.ParameterList()
        for fan_in, fan_out in zip(sizes[:-1], sizes[1:]):
            # Xavier-normal for tanh layers; biases start at zero.
            std = float(np.sqrt(2.0 / (fan_in + fan_out)))
            self.weights.append(nn.Parameter(torch.randn(fan_out, fan_in, generator=gen, dtype=dtype) * std))
            self.biases.append(nn.Parameter(torch.zeros(fan_out, dtype=dtype)))
        for name, value in (("input_offset", scaling.input_offset), ("input_scale", scaling.input_scale),
                            ("output_offset", scaling.output_offset), ("output_scale", scaling.output_scale)):
            tensor = torch.as_tensor(np.asarray(value, dtype=np.float64), dtype=dtype)
            self.register_buffer(name, tensor)
        if self.input_offset.numel() != arch.input_size or self.output_scale.numel() != arch.output_size:
            raise ValueError("scaling sizes do not match the architecture")

    def forward(self, z: torch.Tensor, with_time_derivative: bool = False):
        s = (z - self.input_offset) * self.input_scale
        h = s
        # Tangent of the current layer's activation along t (a batch of vectors).
        dh = None
        if with_time_derivative:
            dh = torch.zeros_like(s)
            dh[:, 0] = self.input_scale[0]
        last = len(self.weights) - 1
        for i, (w, b) in enumerate(zip(self.weights, self.biases)):
            pre = torch.addmm(b, h, w.t())
            dpre = dh @ w.t() if dh is not None else None
            if i == last:
                h, dh = pre, dpre
                break
            h = torch.tanh(pre)
            if dh is not None:
                dh = (1.0 - h * h) * dpre
        y_plain = h * self.output_scale + self.output_offset
        if self.arch.output_form == PLAIN:
            if not with_time_derivative:
                return y_plain
            return y_plain, dh * self.output_scale
        t = z[:, :1]
        x0 = z[:, 1:1 + self.arch.output_size]
        y = x0 + t * y_plain
        if not with_time_derivative:
            return y
        # d/dt [x0 + t * y_plain(t)] = y_plain + t * dy_plain/dt
        return y, y_plain + t * (dh * self.output_scale)

    def numpy_layers(self) -> list[tuple[np.ndarray, np.ndarray]]:
        """(W, b) of every layer as float64 arrays, W with shape (out, in)."""
        return [(w.detach().to(torch.float64).cpu().numpy().copy(),
                 b.detach().to(torch.float64).cpu().numpy().copy())
                for w, b in zip(self.weights, self.biases)]
