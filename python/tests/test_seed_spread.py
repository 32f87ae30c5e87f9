"""tools/seed_spread.py: its numbers recomputed from the runs it makes, on one seed of the tanks."""
from __future__ import annotations

import importlib.util
import sys

import numpy as np
import pytest

import pinnpid
from conftest import SOURCE_DIR

spec = importlib.util.spec_from_file_location("seed_spread", SOURCE_DIR / "tools" / "seed_spread.py")
seed_spread = importlib.util.module_from_spec(spec)
sys.modules[spec.name] = seed_spread  # its dataclass looks its module up
spec.loader.exec_module(seed_spread)


def test_a_seed_row_is_the_runs_window_means(capsys: pytest.CaptureFixture[str]) -> None:
    row = seed_spread.seed_row("two-tank-disturbance", 2, 200.0, 5, {})
    adaptive = pinnpid.run_scenario("two-tank-disturbance", "adaptive", seed=2, deterministic=True, max_iterations=5)
    tuned = pinnpid.run_scenario("two-tank-disturbance", "tuned", seed=2)
    t = adaptive["t"]
    last = t >= 600.0 - 1e-9  # the last 200 s, the end state included
    e = adaptive["reference"][last, 0] - adaptive["x"][last, 0]
    stepped = last & np.isfinite(adaptive["estimate"][:, 0])  # the end row has no estimate
    iae = adaptive["metrics"]["coordinates"][0]["iae"] / tuned["metrics"]["coordinates"][0]["iae"]
    assert stepped.sum() == last.sum() - 1 == 40
    assert row.iae_ratio == pytest.approx(iae, rel=1e-12)
    assert row.signed_error == pytest.approx(e.mean(), rel=1e-9)
    assert row.adaptive_error == pytest.approx(np.abs(e).mean(), rel=1e-9)
    assert row.estimate_error == pytest.approx(
        np.mean(adaptive["estimate"][stepped, 0] - adaptive["x"][stepped, 0]), rel=1e-9)
    assert seed_spread.main(["--scenario", "two-tank-disturbance", "--seeds", "2-3", "--deterministic", "5",
                             "--window", "200"]) == 0
    out = capsys.readouterr().out
    assert "| 2 | " in out and "| 3 | " in out and "IAE bar met on" in out
    assert seed_spread.parse_seeds("4") == [4]
