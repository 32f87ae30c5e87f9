"""Shared fixtures: repository paths and the optional ../shared peer data."""
from __future__ import annotations

import os
from pathlib import Path
from typing import Iterable

import numpy as np
import pytest

SOURCE_DIR = Path(os.environ.get("PINNPID_SOURCE_DIR", Path(__file__).resolve().parents[2]))
SHARED_DIR = Path(os.environ.get("PINNPID_SHARED_DIR", SOURCE_DIR.parent / "shared"))
TEST_DATA = SOURCE_DIR / "cpp" / "tests" / "data"


def msd_log(inputs: Iterable[np.ndarray], x0=(0.5, 0.0)) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """t, x, u of the MSD (CVODE) under `inputs`, each held over one interval and sampled twice per
    interval, noise-free: a log as a user records one (the last input repeated at the end)."""
    import pinnpid

    plant, dt = pinnpid.MassSpringDamper(), pinnpid.BUILTIN_PLANTS["msd"]["dt"]
    x, t, xs, us = np.array(x0, dtype=float), [0.0], [], []
    for u in inputs:
        samples = pinnpid.simulate_zoh(plant, x, u, [dt / 2, dt])
        xs += [x, samples[0]]
        us += [u, u]
        t += [t[-1] + dt / 2, t[-1] + dt]
        x = samples[-1]
    return np.array(t), np.array(xs + [x]), np.array(us + [us[-1]])


@pytest.fixture(scope="session")
def nkfb22_npz() -> Path:
    path = SHARED_DIR / "peer-data" / "nkfb22" / "data.npz"
    if not path.exists():
        pytest.skip(f"NKFB22 peer data not found at {path} (set PINNPID_SHARED_DIR)")
    return path
