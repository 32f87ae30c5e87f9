"""Shared fixtures: repository paths and the optional ../shared peer data."""
from __future__ import annotations

import os
from pathlib import Path

import pytest

SOURCE_DIR = Path(os.environ.get("PINNPID_SOURCE_DIR", Path(__file__).resolve().parents[2]))
SHARED_DIR = Path(os.environ.get("PINNPID_SHARED_DIR", SOURCE_DIR.parent / "shared"))
TEST_DATA = SOURCE_DIR / "cpp" / "tests" / "data"


@pytest.fixture(scope="session")
def nkfb22_npz() -> Path:
    path = SHARED_DIR / "peer-data" / "nkfb22" / "data.npz"
    if not path.exists():
        pytest.skip(f"NKFB22 peer data not found at {path} (set PINNPID_SHARED_DIR)")
    return path
