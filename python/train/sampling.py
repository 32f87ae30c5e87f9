"""Latin Hypercube samples over (0, t_max] x X x U, and the held-out validation trajectories."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.stats import qmc


@dataclass(frozen=True)
class SampleBox:
    """The training domain: t in [0, t_max], the state box X and the input box U."""

    t_max: float
    state_lower: np.ndarray
    state_upper: np.ndarray
    input_lower: np.ndarray
    input_upper: np.ndarray

    @property
    def lower(self) -> np.ndarray:
        return np.concatenate([[0.0], self.state_lower, self.input_lower])

    @property
    def upper(self) -> np.ndarray:
        return np.concatenate([[self.t_max], self.state_upper, self.input_upper])

    @property
    def state_size(self) -> int:
        return len(self.state_lower)

    @property
    def input_size(self) -> int:
        return len(self.input_lower)


def latin_hypercube(box: SampleBox, count: int, seed: int, t_min: float = 0.0) -> np.ndarray:
    """`count` rows z = [t, x0, u], stratified in every coordinate (scipy's LHS, fixed seed).

    `t_min` > 0 excludes t = 0 for data samples, whose label at t = 0 is trivially x0.
    """
    unit = qmc.LatinHypercube(d=len(box.lower), seed=np.random.default_rng(seed)).random(count)
    lower = box.lower.copy()
    lower[0] = t_min
    return lower + unit * (box.upper - lower)


def uniform(box: SampleBox, count: int, rng: np.random.Generator) -> np.ndarray:
    """`count` independent uniform rows z = [t, x0, u] (fresh collocation points each step)."""
    return box.lower + rng.random((count, len(box.lower))) * (box.upper - box.lower)
