"""The training package on tiny budgets: learning, export to C++, physics residual, resume, DDP."""
from __future__ import annotations

import dataclasses
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

import pinnpid
from pinnpid.train.config import TrainConfig
from pinnpid.train.export import export_model
from pinnpid.train.physics import torch_dynamics
from pinnpid.train.trainer import Trainer, make_plant, parameter_digest, physics_residual

TINY = dict(system="msd", hidden=16, layers=2, n_data=400, n_phys=1000, fresh_phys_batch=256,
            data_batch=128, validate_every=100, checkpoint_every=100, validation_trajectories=2,
            validation_intervals=10, threads=1)


def tiny_config(tmp_path: Path, **overrides) -> TrainConfig:
    values = dict(TINY, out=str(tmp_path / "msd.pinn"), adam_iters=800, adam_lr=1e-2, adam_lr_final=5e-4)
    values.update(overrides)
    return TrainConfig(**values)


def test_tiny_msd_run_learns_and_exports_to_cpp(tmp_path: Path) -> None:
    trainer = Trainer(tiny_config(tmp_path))
    trainer.run(progress_bar=False)
    history = trainer.progress.history
    untrained, best = history[0]["selection_metric"], trainer.progress.best_metric
    assert best < 0.2 * untrained, f"validation {untrained:.3e} -> {best:.3e}"

    report_path = export_model(trainer)
    report = json.loads(report_path.read_text())
    assert report["iterations"]["total"] == 800 and report["validation"]["plant"] == "msd"

    # The C++ MLP reproduces torch's forward (1e-12) and autograd jacrev (1e-10).
    net = pinnpid.Mlp.load(str(tmp_path / "msd.pinn"))
    model = trainer.model
    model.load_state_dict(trainer.best_state)
    rng = np.random.default_rng(0)
    lo, hi = trainer.box.lower, trainer.box.upper
    z = lo + rng.random((64, 4)) * (hi - lo)
    with torch.no_grad():
        y_torch = model(torch.tensor(z)).numpy()
    np.testing.assert_allclose(net.forward(z), y_torch, rtol=0, atol=1e-12)
    single = lambda v: model(v.unsqueeze(0)).squeeze(0)
    for k in range(8):
        jac = torch.autograd.functional.jacobian(single, torch.tensor(z[k])).numpy()  # reverse mode
        np.testing.assert_allclose(net.jacobian(z[k]), jac, rtol=0, atol=1e-10)

    # A 16x2 network (no fixed-size type compiled for it) drives the controller: 20 closed-loop
    # steps against the CVODE plant move the mass towards the reference, inputs in the box.
    ctl = pinnpid.AdaptivePid(str(tmp_path / "msd.pinn"), {"gain_lower": [0, 0, 0], "gain_upper": [5, 5, 5],
                                                           "state_weight": [1000.0, 1.0], "deterministic": True,
                                                           "max_iterations": 50})
    assert (ctl.state_size, ctl.input_size, ctl.gain_count) == (2, 1, 3)
    plant = pinnpid.MassSpringDamper()
    x, reference = np.array([-0.7, 0.0]), np.array([0.0, 0.0])
    for _ in range(20):
        step = ctl.step(x, reference)
        assert step["status"] in ("iteration_limit", "converged") and abs(step["input"][0]) <= 1.0
        x = pinnpid.simulate_zoh(plant, x, step["input"], [0.2])[-1]
    assert abs(x[0]) < 0.5 * 0.7, f"position after 4 s: {x[0]:.3f}"


def exact_msd_flow(z: torch.Tensor, plant) -> tuple[torch.Tensor, torch.Tensor]:
    """phi and d/dt phi of the exact ZOH solution, by the matrix exponential of [A B; 0 0]."""
    p = plant.params
    aug = torch.zeros(3, 3, dtype=torch.float64)
    aug[0, 1] = 1.0
    aug[1] = torch.tensor([-p["stiffness"] / p["mass"], -p["damping"] / p["mass"], 1.0 / p["mass"]])
    t = z[:, 0]
    xi0 = torch.cat([z[:, 1:3], z[:, 3:4]], dim=1)
    expm = torch.linalg.matrix_exp(aug.unsqueeze(0) * t[:, None, None])
    xi = torch.einsum("bij,bj->bi", expm, xi0)
    dxi = xi @ aug.t()
    return xi[:, :2], dxi[:, :2]


def test_physics_residual_vanishes_on_the_exact_solution() -> None:
    plant = pinnpid.MassSpringDamper()
    f = torch_dynamics(plant)
    rng = np.random.default_rng(1)
    z = torch.tensor(np.column_stack([rng.uniform(0, 0.25, 500), rng.uniform(-2, 2, 500),
                                      rng.uniform(-1, 1, 500), rng.uniform(-1, 1, 500)]))
    y, dy = exact_msd_flow(z, plant)
    exact = physics_residual(f, z, y, dy, 2).abs().max().item()
    assert exact < 1e-12
    perturbed = physics_residual(f, z, y * 1.01 + 0.001, dy, 2).abs().max().item()
    assert perturbed > 1e-3


def test_nominal_plant_parameters_reach_the_physics_loss(tmp_path: Path) -> None:
    # --plant-parameters builds the nominal model: its physics residual vanishes on that plant's
    # exact flow and not on the default plant's.
    trainer = Trainer(tiny_config(tmp_path, plant_parameters="mass=2.0,damping=0.25", adam_iters=1))
    assert trainer.plant.params["mass"] == 2.0 and trainer.plant.params["damping"] == 0.25
    rng = np.random.default_rng(2)
    z = torch.tensor(np.column_stack([rng.uniform(0, 0.25, 200), rng.uniform(-2, 2, 200),
                                      rng.uniform(-1, 1, 200), rng.uniform(-1, 1, 200)]))
    residual = lambda plant: physics_residual(trainer.f, z, *exact_msd_flow(z, plant), 2).abs().max().item()
    assert residual(trainer.plant) < 1e-12
    assert residual(pinnpid.MassSpringDamper()) > 1e-3
    for bad, message in [("mass", "expected NAME=VALUE"), ("mass=heavy", "the value of 'mass' is not a number"),
                         ("mas=2", "unknown parameter 'mas'")]:
        with pytest.raises((ValueError, TypeError), match=message):
            Trainer(tiny_config(tmp_path / bad, plant_parameters=bad))
    with pytest.raises(ValueError, match="built-in plants only"):
        make_plant("oven.py:oven", parameters="gain=2")


def test_resume_gives_the_same_weights_as_an_uninterrupted_run(tmp_path: Path) -> None:
    straight = Trainer(tiny_config(tmp_path / "a", adam_iters=120, checkpoint_every=40, lbfgs_iters=10,
                                   lbfgs_points=300))
    straight.run(progress_bar=False)

    cfg = tiny_config(tmp_path / "b", adam_iters=120, checkpoint_every=40, lbfgs_iters=10, lbfgs_points=300)
    cfg.stop_after = 70  # "killed" mid-Adam: the checkpoint at stop is what a resume finds
    Trainer(cfg).run(progress_bar=False)
    cfg.stop_after = 125  # and once more inside the L-BFGS phase
    Trainer(cfg, resume=True).run(progress_bar=False)
    cfg.stop_after = 0
    resumed = Trainer(cfg, resume=True)
    assert resumed.progress.total_iterations == 125
    resumed.run(progress_bar=False)
    assert resumed.progress.total_iterations == straight.progress.total_iterations == 130
    assert parameter_digest(resumed.model) == parameter_digest(straight.model)
    # A checkpoint continues only its own problem: a budget may change, the physics weight not.
    with pytest.raises(ValueError, match=r"other settings \(lam: 1.0 -> 0.5\)"):
        Trainer(dataclasses.replace(cfg, lam=0.5, adam_iters=200), resume=True)


def test_ddp_two_cpu_ranks_end_with_identical_weights(tmp_path: Path) -> None:
    out = tmp_path / "ddp" / "msd.pinn"
    # PYTHONFAULTHANDLER: a rank that aborts prints every thread's Python stack (where it died).
    env = dict(os.environ, OMP_NUM_THREADS="1", PYTHONFAULTHANDLER="1")
    env["PYTHONPATH"] = os.pathsep.join(sys.path)
    cmd = [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node=2", "-m", "pinnpid.train",
           "--system", "msd", "--out", str(out), "--hidden", "8", "--layers", "2", "--n-data", "200",
           "--n-phys", "400", "--fresh-phys-batch", "128", "--data-batch", "64", "--adam-iters", "20",
           "--lbfgs-iters", "3", "--lbfgs-points", "200", "--validate-every", "10", "--checkpoint-every", "10",
           "--validation-trajectories", "1", "--validation-intervals", "5", "--threads", "1", "--no-progress"]
    result = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    run_dir = out.with_suffix(".run")
    digests = [(run_dir / f"rank{r}.sha256").read_text().strip() for r in range(2)]
    assert digests[0] == digests[1] and len(digests[0]) == 64
    assert out.exists() and pinnpid.Mlp.load(str(out)).output_size == 2
