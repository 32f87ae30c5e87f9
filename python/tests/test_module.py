"""The pinnpid module: plants, parameters and the MLP loader, seen from Python."""
from __future__ import annotations

import numpy as np
import pytest
import torch

import pinnpid
from conftest import TEST_DATA
from train import weight_file
from train.physics import torch_dynamics

PLANTS = [pinnpid.MassSpringDamper, pinnpid.TwoLinkManipulator]


def random_points(plant, count: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    lo, hi = plant.state_box
    ulo, uhi = plant.input_box
    return lo + rng.random((count, len(lo))) * (hi - lo), ulo + rng.random((count, len(ulo))) * (uhi - ulo)


def test_module_imports_and_names_its_plants() -> None:
    assert pinnpid.MassSpringDamper().name == "msd"
    assert pinnpid.TwoLinkManipulator().name == "manipulator"
    assert pinnpid.MassSpringDamper.state_size == 2 and pinnpid.TwoLinkManipulator.input_size == 2


def test_parameters_come_from_cpp() -> None:
    msd = pinnpid.MassSpringDamper(M=2.0, D=0.1, K=3.0)
    assert msd.params == {"mass": 2.0, "damping": 0.1, "stiffness": 3.0}
    arm = pinnpid.TwoLinkManipulator().params
    assert arm["gravity"] == 9.80665 and arm["friction2_coulomb"] == 0.492
    assert pinnpid.TwoLinkManipulator(friction=False).params["friction1_viscous"] == 0.0


def test_boxes_match_reference() -> None:
    lo, hi = pinnpid.TwoLinkManipulator().state_box
    np.testing.assert_array_equal(hi, [np.pi, np.pi, 2.5, 2.5])
    np.testing.assert_array_equal(lo, -hi)
    np.testing.assert_array_equal(pinnpid.TwoLinkManipulator().input_box, [[-0.5, -0.5], [0.5, 0.5]])
    np.testing.assert_array_equal(pinnpid.MassSpringDamper().state_box, [[-2.0, -1.0], [2.0, 1.0]])
    np.testing.assert_array_equal(pinnpid.MassSpringDamper().input_box, [[-1.0], [1.0]])


@pytest.mark.parametrize("plant_type", PLANTS)
def test_torch_f_equals_cpp_f(plant_type) -> None:
    """The training physics (torch, parameters read from C++) is the C++ plant's f."""
    plant = plant_type()
    x, u = random_points(plant, 2000, seed=1)
    f_cpp = plant.f(x, u)
    f_torch = torch_dynamics(plant)(torch.tensor(x), torch.tensor(u)).numpy()
    np.testing.assert_allclose(f_torch, f_cpp, rtol=1e-12, atol=1e-12)
    # One sample gives the same as the batch row.
    np.testing.assert_array_equal(plant.f(x[3], u[3]), f_cpp[3])


def test_manipulator_sign_convention_at_zero_velocity() -> None:
    """sign(0) = 0 as numpy has it: at rest in the upright equilibrium nothing moves."""
    arm = pinnpid.TwoLinkManipulator()
    np.testing.assert_array_equal(arm.f(np.zeros(4), np.zeros(2)), np.zeros(4))
    f_torch = torch_dynamics(arm)(torch.zeros(1, 4, dtype=torch.float64), torch.zeros(1, 2, dtype=torch.float64))
    np.testing.assert_array_equal(f_torch.numpy()[0], np.zeros(4))


@pytest.mark.parametrize("plant_type", PLANTS)
def test_jacobians_match_finite_differences(plant_type) -> None:
    plant = plant_type()
    x, u = random_points(plant, 20, seed=2)
    # Keep away from the sign switch, where f is not differentiable.
    if plant.name == "manipulator":
        x[:, 3] = np.where(np.abs(x[:, 3]) < 0.05, 0.3, x[:, 3])
    jx, ju = plant.dfdx(x, u), plant.dfdu(x, u)
    assert jx.shape == (20, plant.state_size, plant.state_size) and ju.shape == (20, plant.state_size, plant.input_size)
    h = 1e-6
    for k in range(20):
        for j in range(plant.state_size):
            e = np.zeros(plant.state_size)
            e[j] = h
            fd = (plant.f(x[k] + e, u[k]) - plant.f(x[k] - e, u[k])) / (2 * h)
            np.testing.assert_allclose(jx[k][:, j], fd, rtol=1e-6, atol=1e-6)
        for j in range(plant.input_size):
            e = np.zeros(plant.input_size)
            e[j] = h
            fd = (plant.f(x[k], u[k] + e) - plant.f(x[k], u[k] - e)) / (2 * h)
            np.testing.assert_allclose(ju[k][:, j], fd, rtol=1e-6, atol=1e-6)


def test_bad_shapes_are_rejected() -> None:
    arm = pinnpid.TwoLinkManipulator()
    with pytest.raises(ValueError, match="expected length 4"):
        arm.f(np.zeros(3), np.zeros(2))
    with pytest.raises(ValueError, match="batch sizes differ"):
        arm.f(np.zeros((3, 4)), np.zeros((2, 2)))


@pytest.mark.parametrize("name", ["msd_4x32x3x2.pinn", "manipulator_7x64x4x4.pinn"])
def test_mlp_reproduces_the_files_test_vector(name: str) -> None:
    path = TEST_DATA / name
    net = pinnpid.Mlp.load(str(path))
    ref = weight_file.read_weight_file(path)
    z = np.array([s.input for s in ref.test_vector])
    y = np.array([s.output for s in ref.test_vector])
    jac = np.array([s.jacobian for s in ref.test_vector])
    np.testing.assert_allclose(net.forward(z), y, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(net.jacobian(z), jac.reshape(net.jacobian(z).shape), rtol=1e-11, atol=1e-11)
    assert net.input_size == z.shape[1] and net.output_size == y.shape[1]
    # The numpy reference implementation of the format agrees on fresh random inputs.
    rng = np.random.default_rng(3)
    zr = rng.standard_normal((50, net.input_size))
    np.testing.assert_allclose(net.forward(zr), weight_file.forward(ref, zr), rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(net.jacobian(zr), weight_file.jacobian(ref, zr), rtol=1e-11, atol=1e-11)


def test_mlp_metadata() -> None:
    net = pinnpid.Mlp.load(str(TEST_DATA / "manipulator_7x64x4x4.pinn"))
    ref = weight_file.read_weight_file(TEST_DATA / "manipulator_7x64x4x4.pinn")
    assert net.dt == ref.dt and net.t_max == ref.t_max and net.plant == ref.plant
    np.testing.assert_array_equal(net.state_box, [ref.state_lower, ref.state_upper])
    np.testing.assert_array_equal(net.input_box, [ref.input_lower, ref.input_upper])


def test_corrupt_file_is_rejected_with_a_clear_message(tmp_path) -> None:
    data = (TEST_DATA / "msd_4x32x3x2.pinn").read_bytes()
    bad = tmp_path / "cut.pinn"
    bad.write_bytes(data[: len(data) // 2])
    with pytest.raises(pinnpid.WeightFileError, match="truncated"):
        pinnpid.Mlp.load(str(bad))
    with pytest.raises(pinnpid.WeightFileError, match="cannot open"):
        pinnpid.Mlp.load(str(tmp_path / "missing.pinn"))
