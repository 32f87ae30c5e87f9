"""tools/make_test_models.py --check: tolerant where torch's kernels may differ, exact elsewhere.

The committed C++ fixtures hold torch-evaluated test vectors whose last digits depend on the
kernels torch picks on a CPU; the check compares them to FIXTURE_TOLERANCE and everything else
exactly. These cases show that it still fails on a real difference.
"""
from __future__ import annotations

import copy
import sys

import numpy as np
import pytest

from conftest import SOURCE_DIR

sys.path.insert(0, str(SOURCE_DIR / "tools"))
import make_test_models  # noqa: E402  (needs the path above)

FIXTURE = make_test_models.FIXTURES[0]
PATH = make_test_models.OUTPUT_DIR / FIXTURE.file_name


@pytest.fixture(scope="module")
def generated():
    return make_test_models.build(FIXTURE)


def test_committed_fixture_passes(generated) -> None:
    assert make_test_models.differences(PATH, generated) == ""


def test_test_vector_beyond_rounding_fails(generated) -> None:
    changed = copy.deepcopy(generated)
    changed.test_vector[3].jacobian[1, 2] += 1e-10 * max(1.0, abs(changed.test_vector[3].jacobian[1, 2]))
    assert "test vector differs" in make_test_models.differences(PATH, changed)


def test_one_ulp_in_a_weight_fails(generated) -> None:
    changed = copy.deepcopy(generated)
    changed.weights[2][5, 7] = np.nextafter(changed.weights[2][5, 7], np.inf)
    assert "parameter array 2 differs" in make_test_models.differences(PATH, changed)


def test_metadata_change_fails(generated) -> None:
    changed = copy.deepcopy(generated)
    changed.dt = 0.25
    assert make_test_models.differences(PATH, changed) == "dt differs"
