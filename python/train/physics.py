"""The plants' right-hand sides f(x, u) in torch, for the physics residual.

Every constant comes from the C++ plant through `plant.params` (the pinnpid module), so the
torch f and the C++ f share one source of parameter values; `python/tests` checks the two agree
to rounding at random points. The expressions follow REFERENCE.md section 3 term by term.
"""
from __future__ import annotations

from typing import Callable

import torch

Dynamics = Callable[[torch.Tensor, torch.Tensor], torch.Tensor]


def msd_dynamics(params: dict) -> Dynamics:
    mass, damping, stiffness = params["mass"], params["damping"], params["stiffness"]

    def f(x: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
        z, zd = x[:, 0], x[:, 1]
        zdd = (u[:, 0] - damping * zd - stiffness * z) / mass
        return torch.stack([zd, zdd], dim=1)

    return f


def manipulator_dynamics(params: dict) -> Dynamics:
    p = dict(params)

    def f(x: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
        a, b, da, db = x[:, 0], x[:, 1], x[:, 2], x[:, 3]
        cb, sb = torch.cos(b), torch.sin(b)
        rotor = p["motor_inertia"] * p["gear_ratio"]
        rotor2 = rotor * p["gear_ratio"]
        m11 = rotor2 + p["m11_cos"] * cb + p["m11_constant"]
        m12 = rotor + p["m12_cos"] * cb + p["m12_constant"]
        m22 = rotor2 + p["m22_constant"]
        h = p["coriolis"]
        k1 = -h * sb * (2.0 * da * db + db * db)
        k2 = h * sb * da * da
        g = p["gravity"]
        s_ab = torch.sin(a + b)
        f1 = p["friction1_viscous"] * da
        f2 = p["friction2_viscous"] * db + p["friction2_coulomb"] * torch.sign(db)
        for j in range(3):
            f1 = f1 + p[f"friction1_tanh_gain_{j}"] * torch.tanh(p[f"friction1_tanh_rate_{j}"] * da)
            f2 = f2 + p[f"friction2_tanh_gain_{j}"] * torch.tanh(p[f"friction2_tanh_rate_{j}"] * db)
        q1 = g * (p["gravity_link1"] * torch.sin(a) + p["gravity_link2"] * s_ab) - f1
        q2 = g * p["gravity_link2"] * s_ab - f2
        r1 = -k1 + q1 + p["input_gain1"] * u[:, 0]
        r2 = -k2 + q2 + p["input_gain2"] * u[:, 1]
        det = m11 * m22 - m12 * m12
        dda = (m22 * r1 - m12 * r2) / det
        ddb = (m11 * r2 - m12 * r1) / det
        return torch.stack([da, db, dda, ddb], dim=1)

    return f


def torch_dynamics(plant) -> Dynamics:
    """torch f(x, u) (batches of rows) for a pinnpid plant object, from its own parameters."""
    if plant.name == "msd":
        return msd_dynamics(plant.params)
    if plant.name == "manipulator":
        return manipulator_dynamics(plant.params)
    raise ValueError(f"no torch dynamics for plant {plant.name!r}")
