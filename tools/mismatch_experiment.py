#!/usr/bin/env python3
"""Data-driven under model mismatch (issue 17): the paper's claim measured on the built-in plants.

    PYTHONPATH=build/python .venv/bin/python tools/mismatch_experiment.py [--plants manipulator,dc-motor,two-tank]
        [--out results/mismatch] [--jobs 2] [--adam-iters 6000] [--sizes 200,2000,20000]
        [--lam-measured 0.1,0.01,0.001] [--batch N] [--dtype float64|float32] [--figures DIR] [--online-only]
        [--set KEY=VALUE ...]
    PYTHONPATH=build/python .venv/bin/python tools/mismatch_experiment.py --weight-table docs/mismatch.md

For each plant (MISMATCH below: one place per plant) the "real" plant differs from the nominal model
given to training by a parameter error and by an effect the nominal model lacks, and its measured
data carry 3 % sensor noise. Steps:
1. logs of the real plant under operation: a PID (the scenario's fixed gains) following random
   level/angle references with a random input component, the input held over each dT and the state
   sampled 4 times per interval (`log_real_plant`); the training log has max(sizes) intervals with
   3 % multiplicative noise, the smaller sets are its first intervals; a noise-free test log
   (another seed) scores the models;
2. three models from the same budget (Adam iterations, seed, architecture): physics only (the
   nominal model: its physics loss and data simulated from it, no measurement), data only
   (`--data`, `--lam-measured 0`), data + nominal physics (`--data`, `--lam-measured LAM` for each
   of --lam-measured), each data-driven one at every size; the tables say which of them the
   trainer's default physics weight for the size (`physics_weight_for_intervals`) is;
3. per model: one-interval and 20-step self-loop MAE against the real plant on the test log;
   closed-loop IAE, settling and input total variation of the adaptive controller (deterministic,
   100 iterations per step; presets paper and offset-free) on the real plant in the plant's servo
   scenario, beside the fixed PID, the grid-tuned PID and the exact-model MPC (nominal-mpc
   predicting with the real plant's parameters); per data size, the model that a score a user can
   compute without the real plant picks (the trainer's held-out rows; a 20-step self-loop on a
   fresh noisy log of VALIDATION_INTERVALS), beside the best on the test log;
4. the online mismatch: the plant changes during the scenario (ONLINE below), the committed model
   is not retrained: IAE, recovery time and the controller's statuses against the fixed PID.
Every piece is cached under --out (logs .npz, models .pinn with their training report, each
evaluation .json): a rerun does only what is missing, and a killed training resumes from its
checkpoint. The adaptive controller's evaluations (`eval/*-loop-PRESET.json`, `online.json`) carry
a digest of what the controller does (`controller_fingerprint`) and are recomputed where it has
changed; the baselines' (`eval/loop-CONTROLLER.json`) are not: delete them after a change of the
fixed PIDs or the MPC. Prints the markdown tables of docs/mismatch.md and writes one figure per
plant and budget (with the model that a noisy self-loop picks at each size, and the trainer's
default weight's).
"""
from __future__ import annotations

import argparse
import dataclasses
import hashlib
import itertools
import json
import math
import os
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

import pinnpid
from pinnpid.train.config import physics_weight_for_intervals
from pinnpid.train.metrics import measured_self_loop_mae

sys.path.insert(0, str(Path(__file__).resolve().parent))
from control_bars import parse_settings  # noqa: E402  (the tool beside this one: --set as it takes them)

NOISE = 0.03              # multiplicative sensor noise on the measured data, as the scenarios' noise
SAMPLES_PER_INTERVAL = 4  # the log samples the state 4 times per control interval
TEST_INTERVALS = 1000     # noise-free intervals of the test log
SELF_LOOP = 20            # steps of the self-loop MAE (the controller's horizon)
SELF_LOOP_WINDOWS = 50
SEGMENT = 300             # intervals per operation segment of a log (then a new start)
VALIDATION_INTERVALS = 200  # a fresh noisy log (another seed) for choosing among the data-driven models
DEFAULT_SIZES = (200, 2000, 20000)  # measured intervals of the data-driven models
# The physics weights of the data + physics models: the trainer's default at each default size.
DEFAULT_LAMS = tuple(physics_weight_for_intervals(n) for n in DEFAULT_SIZES)
CLOSED_LOOP_ITERATIONS = 100
ITERATIONS_PER_SECOND_NOTE = "deterministic, 100 iterations per step"


@dataclass(frozen=True)
class Mismatch:
    """The experiment on one built-in plant: its nominal model and its real plant."""

    plant: str
    scenario: str                       # the closed-loop test on the real plant
    nominal_preset: str                 # the model given to training: a registered preset ...
    nominal: dict                       # ... with these parameters set
    real_scale: dict                    # the real plant: the defaults with these scaled ...
    real_set: dict                      # ... and these set
    description: str
    online_time: float                  # item 3: the plant changes at this time of the scenario
    online_scale: dict                  # the defaults' parameters scaled from then on
    online_description: str
    reference_span: tuple = ()          # random references of the logs: (low, high) per controlled coordinate

    def real_parameters(self) -> dict:
        return scaled(self.plant, self.real_scale) | self.real_set

    def nominal_text(self) -> str:
        return ",".join(f"{k}={v!r}" for k, v in self.nominal.items())


def scaled(plant: str, factors: dict) -> dict:
    defaults = pinnpid.BUILTIN_PLANTS[plant]["class"]().params
    return {name: defaults[name] * factor for name, factor in factors.items()}


# The manipulator's link-2 payload scales the same four coefficients as its registration's
# with_payload; its nominal model keeps the viscous friction and drops every tanh / Coulomb term.
_PAYLOAD = {"m11_cos": 1.3, "m12_cos": 1.3, "coriolis": 1.3, "gravity_link2": 1.3}
_NO_DRY_FRICTION = {f"friction{j}_tanh_gain_{i}": 0.0 for j in (1, 2) for i in range(3)} | {"friction2_coulomb": 0.0}

MISMATCH = {
    "manipulator": Mismatch(
        plant="manipulator", scenario="manipulator-servo", nominal_preset="", nominal=_NO_DRY_FRICTION,
        real_scale=_PAYLOAD, real_set={},
        description="link-2 payload +30 % (m11_cos, m12_cos, coriolis, gravity_link2 x 1.3); the nominal model "
                    "has viscous friction only (no tanh or Coulomb terms on either joint)",
        online_time=20.0, online_scale=_PAYLOAD, online_description="link-2 payload +30 % at 20 s",
        reference_span=((-1.5, 1.5), (-1.5, 1.5))),
    "dc-motor": Mismatch(
        plant="dc-motor", scenario="dc-motor-servo", nominal_preset="without_friction", nominal={},
        real_scale={"load_inertia": 1.3}, real_set={},
        description="load inertia +30 %; the nominal model has no Coulomb/Stribeck load friction "
                    "(preset without_friction)",
        online_time=6.0, online_scale={"coulomb_torque": 2.0, "static_torque": 2.0},
        online_description="load friction doubled (Coulomb and static torque x 2) at 6 s, with the second step",
        reference_span=((-1.5, 1.5),)),
    "two-tank": Mismatch(
        plant="two-tank", scenario="two-tank-levels", nominal_preset="", nominal={},
        real_scale={"lower_area": 1.3}, real_set={"pump_dead_zone": 0.3},
        description="lower tank cross-section +30 %; a 0.3 V pump dead zone the nominal model lacks",
        online_time=-1.0, online_scale={"lower_outlet_area": 0.7},
        online_description="lower outlet partly clogged (area x 0.7) at the middle of the run",
        reference_span=((4.0, 16.0),)),
    # A smoke-test case (python/tests/test_mismatch_experiment.py): mass +30 %, damping -40 %.
    "msd": Mismatch(
        plant="msd", scenario="msd-servo", nominal_preset="", nominal={}, real_scale={"mass": 1.3, "damping": 0.6},
        real_set={}, description="mass +30 %, damping -40 %", online_time=10.0, online_scale={"mass": 1.3},
        online_description="mass +30 % at 10 s", reference_span=((-1.0, 1.0),)),
}
DEFAULT_PLANTS = ("manipulator", "dc-motor", "two-tank")


# --- logs of the real plant -----------------------------------------------------------------------

def log_real_plant(case: Mismatch, intervals: int, seed: int, noise: float) -> dict:
    """Intervals of the real plant in operation, as `python -m pinnpid.train --data` reads them.

    A PID with the scenario's fixed gains follows random references (held 20-60 intervals) with a
    random input component (30 % of the input range, redrawn with probability 0.3 per interval);
    every SEGMENT intervals, or where the state leaves the box, the plant restarts from a random
    state. Returns the rows (t, x0, u, x), noisy where noise > 0, and the noise-free trajectory.
    """
    info = pinnpid.BUILTIN_PLANTS[case.plant]
    scenario = pinnpid.scenario_info(case.scenario)
    plant = info["class"](**case.real_parameters())
    (lo, hi), (ulo, uhi) = plant.state_box, plant.input_box
    dt, controlled = info["dt"], list(info["controlled"])
    m = len(controlled)
    gains = np.asarray(scenario["fixed_gains"]).reshape(3, m)   # rows Kp, Ki, Kd; one column per input
    centre, half = 0.5 * (lo + hi), 0.5 * (hi - lo)
    span = np.array(case.reference_span)
    rng = np.random.default_rng(seed)
    times = dt * np.arange(1, SAMPLES_PER_INTERVAL + 1) / SAMPLES_PER_INTERVAL
    t_rows, x0_rows, u_rows, x_rows, starts, inputs, ends = [], [], [], [], [], [], []
    k = SEGMENT
    while len(starts) < intervals:
        if k >= SEGMENT:
            x = centre.copy()
            x[controlled] = rng.uniform(span[:, 0], span[:, 1])
            integral, previous, k, hold = np.zeros(m), None, 0, 0
            dither = np.zeros(m)
        if hold == 0:
            reference, hold = rng.uniform(span[:, 0], span[:, 1]), int(rng.integers(20, 61))
        hold -= 1
        error = reference - x[controlled]
        derivative = np.zeros(m) if previous is None else (error - previous) / dt
        previous = error
        if rng.random() < 0.3:
            dither = 0.3 * (uhi - ulo) * rng.uniform(-0.5, 0.5, m)
        u_pid = gains[0] * error + gains[1] * integral + gains[2] * derivative
        u = np.clip(u_pid + dither, ulo, uhi)
        if np.all(u == u_pid + dither):   # conditional integration: not while saturated
            integral += error * dt
        xs = pinnpid.simulate_zoh(plant, x, u, times)
        if not np.all(np.abs(xs - centre) <= 0.98 * half):
            k = SEGMENT                     # left the box: a new segment, this interval dropped
            continue
        starts.append(x.copy()), inputs.append(u), ends.append(xs)
        x, k = xs[-1].copy(), k + 1
    starts, inputs, ends = np.array(starts), np.array(inputs), np.array(ends)
    measured_starts = starts * (1.0 + noise * rng.standard_normal(starts.shape))
    measured_ends = ends * (1.0 + noise * rng.standard_normal(ends.shape))
    rows = {"t": np.tile(times, intervals), "x0": np.repeat(measured_starts, SAMPLES_PER_INTERVAL, axis=0),
            "u": np.repeat(inputs, SAMPLES_PER_INTERVAL, axis=0), "x": measured_ends.reshape(-1, starts.shape[1])}
    return {"rows": rows, "starts": starts, "inputs": inputs, "ends": ends[:, -1, :]}


def first_intervals(rows: dict, count: int) -> dict:
    return {key: value[:count * SAMPLES_PER_INTERVAL] for key, value in rows.items()}


def add_smaller_training_logs(logs: Path, sizes: list[int]) -> None:
    """Writes each missing `train-SIZE.npz` of `sizes` as the first intervals of the largest one:
    after a fresh log every smaller size, and on a rerun with a size added only that one, so
    that the cached models of the others (the largest log and the models trained on it) stay."""
    largest = None
    for size in sizes:
        path = logs / f"train-{size}.npz"
        if not path.exists():
            largest = largest or dict(np.load(logs / f"train-{max(sizes)}.npz"))
            np.savez(path, **first_intervals(largest, size))


# --- training ---------------------------------------------------------------------------------------

@dataclass
class Job:
    kind: str
    size: int            # measured intervals (0: physics only)
    model: Path
    command: list = field(default_factory=list)
    lam: float | None = None  # the physics weight with measured data (0: data only); None: physics only


@dataclass(frozen=True)
class Budget:
    """The training budget every model of a plant gets."""

    adam_iters: int
    batch: int = 0          # data rows and fresh physics points per Adam step; 0: the trainer's (4096)
    dtype: str = "float64"
    seed: int = 0

    def name(self) -> str:
        return (f"adam{self.adam_iters}" + (f"-batch{self.batch}" if self.batch else "")
                + (f"-{self.dtype}" if self.dtype != "float64" else "") + f"-seed{self.seed}")


def data_physics_kind(lam: float) -> str:
    return f"data+physics, lam {lam:g}"


def training_jobs(case: Mismatch, out: Path, sizes: list[int], budget: Budget,
                  lams: tuple[float, ...] = DEFAULT_LAMS) -> list[Job]:
    every = str(max(100, budget.adam_iters // 20))
    base = [sys.executable, "-m", "pinnpid.train", "--plant", case.plant, "--threads", "1", "--seed", str(budget.seed),
            "--adam-iters", str(budget.adam_iters), "--dtype", budget.dtype, "--validate-every", every,
            "--checkpoint-every", every, "--no-progress"]
    if budget.batch:
        base += ["--data-batch", str(budget.batch), "--fresh-phys-batch", str(budget.batch)]
    if case.nominal_preset:
        base += ["--plant-preset", case.nominal_preset]
    if case.nominal:
        base += ["--plant-parameters", case.nominal_text()]
    jobs = [Job("physics", 0, out / "models" / "physics.pinn")]
    for size in sizes:
        data = str(out / "logs" / f"train-{size}.npz")
        jobs.append(Job("data", size, out / "models" / f"data-{size}.pinn", ["--data", data, "--lam-measured", "0"],
                        lam=0.0))
        for lam in lams:
            jobs.append(Job(data_physics_kind(lam), size, out / "models" / f"data+physics-lam{lam:g}-{size}.pinn",
                            ["--data", data, "--lam-measured", repr(lam)], lam=lam))
    for job in jobs:
        job.command = base + ["--out", str(job.model)] + job.command
        if job.model.with_suffix(".run").joinpath("checkpoint.pt").exists():
            job.command.append("--resume")
    return jobs


def run_training(job: Job) -> float:
    """Trains `job` unless its model exists; returns its wall time [s] (from its report if cached)."""
    report = job.model.with_suffix(".json")
    if not (job.model.exists() and report.exists()):
        job.model.parent.mkdir(parents=True, exist_ok=True)
        log = job.model.with_suffix(".log")
        started = time.time()
        with open(log, "a") as out:
            result = subprocess.run(job.command, stdout=out, stderr=subprocess.STDOUT)
        if result.returncode != 0:
            raise RuntimeError(f"training {job.model} failed (exit {result.returncode}); see {log}")
        print(f"  trained {job.model.name} in {time.time() - started:.0f} s", flush=True)
    return float(json.loads(report.read_text()).get("wall_time_s", math.nan))


# --- model accuracy against the real plant ------------------------------------------------------------

def chained_intervals(starts: np.ndarray, ends: np.ndarray) -> np.ndarray:
    """Whether interval k + 1 of a log starts where interval k ends (False at a new segment)."""
    return np.all(np.isclose(ends[:-1], starts[1:], rtol=0, atol=1e-12), axis=1)


def model_accuracy(model: Path, test: dict, dt: float, half_width: np.ndarray) -> dict:
    """One-interval and SELF_LOOP-step self-loop MAE on the noise-free test log, per coordinate and
    as the mean over coordinates of MAE / half-width of the state box."""
    net = pinnpid.Mlp.load(str(model))
    starts, inputs, ends = test["starts"], test["inputs"], test["ends"]
    z = np.column_stack([np.full(len(starts), dt), starts, inputs])
    one = np.mean(np.abs(net.forward(z) - ends), axis=0)
    # Windows of SELF_LOOP consecutive intervals inside one segment (the ends chain into the starts).
    chained = chained_intervals(starts, ends)
    errors = []
    for k in np.linspace(0, len(starts) - SELF_LOOP - 1, SELF_LOOP_WINDOWS).astype(int):
        if not chained[k:k + SELF_LOOP - 1].all():
            continue
        x = starts[k]
        for j in range(SELF_LOOP):
            x = net.forward(np.concatenate([[dt], x, inputs[k + j]]))
            errors.append(np.abs(x - ends[k + j]))
    loop = np.mean(errors, axis=0)
    return {"one_interval_mae": one.tolist(), "self_loop_mae": loop.tolist(), "self_loop_windows": len(errors) // SELF_LOOP,
            "one_interval_relative": float(np.mean(one / half_width)), "self_loop_relative": float(np.mean(loop / half_width))}


def nominal_accuracy(case: Mismatch, test: dict, dt: float, half_width: np.ndarray) -> dict:
    """The nominal equations themselves (CVODE) as the predictor: the floor a perfect physics-only model reaches."""
    plant = pinnpid.BUILTIN_PLANTS[case.plant]["class"](preset=case.nominal_preset or None, **case.nominal)
    predicted = np.array([pinnpid.simulate_zoh(plant, x, u, [dt])[-1] for x, u in zip(test["starts"], test["inputs"])])
    one = np.mean(np.abs(predicted - test["ends"]), axis=0)
    return {"one_interval_mae": one.tolist(), "one_interval_relative": float(np.mean(one / half_width))}


# --- closed loop on the real plant ---------------------------------------------------------------------

def loop_metrics(result: dict) -> dict:
    coordinates = result["metrics"]["coordinates"]
    settling = [s for c in coordinates for s in c["settling_time_s"]]
    settled = [s for s in settling if s is not None and math.isfinite(s)]
    return {"iae": sum(c["iae"] for c in coordinates),
            "settling_mean_s": float(np.mean(settled)) if settled else math.nan,
            "unsettled_segments": len(settling) - len(settled),
            "input_total_variation": float(sum(result["metrics"]["input_total_variation"])),
            "late_error": float(np.mean([e for c in coordinates for e in c["late_error"]]))}


# --set KEY=VALUE: run_scenario keys for every run of the adaptive controller with the
# `offset-free` preset (a key a run already names keeps its own value). A probe of another
# default: the evaluations are recomputed under their new digest, so give it --out on a copy of
# the cache, or the next run without --set recomputes them again.
OFFSET_FREE_OPTIONS: dict = {}


def closed_loop(case: Mismatch, controller: str, **options) -> dict:
    if controller == "adaptive" and options.get("preset", "offset-free") == "offset-free":
        options = {**OFFSET_FREE_OPTIONS, **options}
    return pinnpid.run_scenario(case.scenario, controller, deterministic=True,
                                max_iterations=CLOSED_LOOP_ITERATIONS, **options)


_FINGERPRINTS: dict[tuple[str, str, str], str] = {}  # (plant, preset, options as JSON)


def controller_fingerprint(case: Mismatch, preset: str, **options) -> str:
    """What the adaptive controller with `preset` (and `options`) does, as a digest of the inputs
    of two closed loops of the committed model on the real plant: the scenario as the evaluations
    run it, and the same from a start 10 % of the state box's width beyond its upper corner, so
    that the out-of-domain fallback acts (it does not in the first on any plant), and of the
    settings the report names. An evaluation cached under another digest ran another controller
    (a preset, estimator, cost or fallback changed since, or a build that rounds otherwise) and
    is recomputed; computed once per plant, preset and options. The online table's variants of
    the presets (online_rows) are covered where they run the presets' code."""
    key = (case.plant, preset, json.dumps(options, sort_keys=True))
    if key not in _FINGERPRINTS:
        lo, hi = (np.asarray(bound, dtype=float) for bound in pinnpid.BUILTIN_PLANTS[case.plant]["class"]().state_box)
        digest = hashlib.sha256()
        for start in ({}, {"x0": list(hi + 0.1 * (hi - lo))}):
            result = closed_loop(case, "adaptive", plant_parameters=case.real_parameters(), preset=preset, **start,
                                 **options)
            digest.update(np.ascontiguousarray(result["input"]).tobytes())
        digest.update(json.dumps(result["metrics"]["settings"], sort_keys=True).encode())
        _FINGERPRINTS[key] = digest.hexdigest()[:16]
    return _FINGERPRINTS[key]


def cached(path: Path, compute, valid=lambda value: True) -> dict:
    """The JSON at `path`, or `compute()` written there where it is missing or not `valid`."""
    if path.exists():
        value = json.loads(path.read_text())
        if valid(value):
            return value
    value = compute()
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(value, indent=1))
    return value


# --- the online mismatch -------------------------------------------------------------------------------

def recovery(changed: dict, unchanged: dict, controlled: list[int], start: float, band: np.ndarray) -> tuple[float, float]:
    """From `start` until the excess error |e_changed| - |e_unchanged| of every controlled coordinate
    stays within `band` up to the next reference change (or the end), NaN: never; and the largest
    excess error (relative to the band) in that window."""
    t = changed["t"]
    error = lambda r: np.abs(r["reference"][:, controlled] - r["x"][:, controlled])
    excess = error(changed) - error(unchanged)
    reference = changed["reference"][:, controlled]
    later_steps = [t[k] for k in range(1, len(t)) if t[k] > start + 1e-9 and np.any(reference[k] != reference[k - 1])]
    until = later_steps[0] if later_steps else t[-1]
    window = (t >= start - 1e-9) & (t <= until + 1e-9)
    recovered = math.nan
    for k in np.flatnonzero(window):
        if np.any(excess[k] > band):
            recovered = math.nan
        elif math.isnan(recovered):
            recovered = float(t[k] - start)
    return recovered, float(np.max(excess[window] / band))


def online_rows(case: Mismatch) -> list[tuple[str, str, dict]]:
    """The controllers of the online mismatch: (label, controller, run_scenario options)."""
    info = pinnpid.scenario_info(case.scenario)
    rows = [("fixed PID", "fixed", {}), ("tuned PID", "tuned", {}),
            ("adaptive, paper", "adaptive", {"preset": "paper"}),
            ("adaptive, offset-free", "adaptive", {"preset": "offset-free"}),
            # The estimator's model bias alone (state gain 1: the measurement; bias gain 0.3):
            # learns a persistent model error such as the change (docs/results.md, the two tanks).
            ("adaptive, paper + model bias", "adaptive", {"preset": "paper", "estimator": (1.0, 0.0, 0.3)})]
    if info["noise"] > 0:
        # The offset-free preset's noisy-sensor estimator without the bias's change detector
        # (docs/results.md, "The model bias's change detector").
        rows.append(("adaptive, offset-free without the bias's change detector", "adaptive",
                     {"estimator": (0.05, 0.0, 0.05), "bias_from_measurements": True}))
        # What a jump of the bias restarts (docs/results.md, "What a jump of the bias restarts").
        for restart in ("mean", "both"):
            rows.append((f"adaptive, offset-free, bias restart {restart}", "adaptive", {"bias_restart": restart}))
    return rows


def online_mismatch(case: Mismatch) -> dict:
    info = pinnpid.scenario_info(case.scenario)
    controlled = list(info["controlled"])
    start = case.online_time if case.online_time >= 0 else 0.5 * info["duration"]
    change = [(start, scaled(case.plant, case.online_scale))]
    out = {"change": case.online_description, "time": start}
    for label, controller, options in online_rows(case):
        unchanged = closed_loop(case, controller, **options)
        changed = closed_loop(case, controller, plant_changes=change, **options)
        reference = unchanged["reference"][:, controlled]
        # 2 % of the scenario's largest reference excursion (the initial error included), on every coordinate.
        span = np.max(reference.max(axis=0) - reference.min(axis=0) + np.abs(info["x0"][controlled] - reference[0]))
        band = np.full(len(controlled), 0.02 * span)
        after = changed["t"] >= start - 1e-9
        statuses = {}
        for status in np.asarray(changed["status"])[after][:-1]:   # the last row is the end state
            statuses[status] = statuses.get(status, 0) + 1
        iae_after = float(np.sum(np.abs(changed["reference"][after][:, controlled]
                                        - changed["x"][after][:, controlled])) * info["dt"])
        iae_after_unchanged = float(np.sum(np.abs(unchanged["reference"][after][:, controlled]
                                                  - unchanged["x"][after][:, controlled])) * info["dt"])
        recovered, worst = recovery(changed, unchanged, controlled, start, band)
        out[label] = {"iae": loop_metrics(changed)["iae"], "iae_unchanged": loop_metrics(unchanged)["iae"],
                      "iae_after_change": iae_after, "iae_after_change_unchanged": iae_after_unchanged,
                      "recovery_s": recovered, "max_excess_in_bands": worst,
                      "band": band.tolist(), "statuses_after_change": statuses,
                      "input_total_variation": loop_metrics(changed)["input_total_variation"]}
    return out


# --- one plant -----------------------------------------------------------------------------------------

def run_plant(case: Mismatch, out: Path, sizes: list[int], budget: Budget, jobs: int, online_only: bool,
              lams: tuple[float, ...] = DEFAULT_LAMS) -> dict:
    info = pinnpid.BUILTIN_PLANTS[case.plant]
    dt = info["dt"]
    lo, hi = info["class"]().state_box
    half = 0.5 * (hi - lo)
    summary: dict = {"plant": case.plant, "scenario": case.scenario, "mismatch": case.description,
                     "real_parameters": case.real_parameters(), "nominal_preset": case.nominal_preset,
                     "nominal_parameters": case.nominal, "noise": NOISE, "sizes": sizes, "budget": dataclasses.asdict(budget)}
    # Recomputed where a cached file lacks a row (one added since it was written) or ran another
    # controller.
    presets = ("paper", "offset-free")
    controllers = {preset: controller_fingerprint(case, preset) for preset in presets}
    summary["online"] = cached(out / "online.json", lambda: {**online_mismatch(case), "controllers": controllers},
                               valid=lambda online: all(label in online for label, _, _ in online_rows(case))
                               and online.get("controllers") == controllers)
    if online_only:
        return summary

    logs = out / "logs"
    if not (logs / f"train-{max(sizes)}.npz").exists() or not (logs / "test.npz").exists():
        logs.mkdir(parents=True, exist_ok=True)
        started = time.time()
        train = log_real_plant(case, max(sizes), seed=budget.seed + 1, noise=NOISE)
        test = log_real_plant(case, TEST_INTERVALS, seed=budget.seed + 2, noise=0.0)
        np.savez(logs / "test.npz", starts=test["starts"], inputs=test["inputs"], ends=test["ends"])
        np.savez(logs / f"train-{max(sizes)}.npz", **train["rows"])   # the smaller ones: below
        print(f"  logs of the real plant in {time.time() - started:.0f} s", flush=True)
    add_smaller_training_logs(logs, sizes)
    test = dict(np.load(logs / "test.npz"))
    if not (logs / "validation.npz").exists():
        log = log_real_plant(case, VALIDATION_INTERVALS, seed=budget.seed + 3, noise=NOISE)
        np.savez(logs / "validation.npz", starts=log["starts"], ends=log["ends"], inputs=log["inputs"],
                 measured_starts=log["rows"]["x0"][::SAMPLES_PER_INTERVAL],
                 measured_ends=log["rows"]["x"][SAMPLES_PER_INTERVAL - 1::SAMPLES_PER_INTERVAL])
    validation = dict(np.load(logs / "validation.npz"))

    pending = training_jobs(case, out, sizes, budget, lams)
    with ThreadPoolExecutor(max_workers=jobs) as pool:
        walls = list(pool.map(run_training, pending))

    real = case.real_parameters()
    summary["nominal_equations"] = cached(out / "eval" / "nominal-equations.json",
                                          lambda: nominal_accuracy(case, test, dt, half))
    baselines = {}
    for label, controller in (("fixed PID", "fixed"), ("tuned PID", "tuned"), ("exact-model MPC", "nominal-mpc")):
        baselines[label] = cached(out / "eval" / f"loop-{controller}.json",
                                  lambda c=controller: loop_metrics(closed_loop(case, c, plant_parameters=real)))
    summary["baselines"] = baselines
    models = []
    for job, wall in zip(pending, walls):
        name = job.model.stem
        accuracy = cached(out / "eval" / f"{name}-accuracy.json", lambda: model_accuracy(job.model, test, dt, half))
        loops = {preset: cached(out / "eval" / f"{name}-loop-{preset}.json",
                                lambda p=preset: {**loop_metrics(closed_loop(case, "adaptive", model=str(job.model),
                                                                             plant_parameters=real, preset=p)),
                                                  "controller": controllers[p]},
                                valid=lambda loop, p=preset: loop.get("controller") == controllers[p])
                 for preset in presets}
        scores = {}
        if job.size:
            scores = cached(out / "eval" / f"{name}-validation.json",
                            lambda: {"held_out": held_out_error(job.model),
                                     "noisy_self_loop": noisy_self_loop_error(job.model, validation, dt, half)})
        models.append({"kind": job.kind, "size": job.size, "lam": job.lam, "model": str(job.model),
                       "train_wall_s": wall,
                       "accuracy": accuracy, "closed_loop": loops, **scores})
    summary["models"] = models
    return summary


def held_out_error(model: Path) -> float | None:
    """The trainer's score on its held-out measured rows (noisy, as measured), as the mean over
    coordinates of MAE / half-width of the state box (the test log's unit); None without data."""
    held = json.loads(model.with_suffix(".json").read_text())["validation"].get("held_out_measured")
    return None if not held else 2.0 * float(np.mean(held["mae_of_box_width"]))


def noisy_self_loop_error(model: Path, log: dict, dt: float, half_width: np.ndarray) -> float:
    """SELF_LOOP-step self-loop MAE on a noisy log, as a user scores a model on a stretch of their
    own log (`python -m pinnpid.train.select`: `metrics.measured_self_loop_mae`), over each
    stretch of chained intervals of the log. Mean over coordinates of MAE / half-width of the
    state box."""
    net = pinnpid.Mlp.load(str(model))
    starts, inputs = log["starts"], log["inputs"]
    breaks = np.flatnonzero(~chained_intervals(starts, log["ends"])) + 1
    total, windows = np.zeros(starts.shape[1]), 0
    for run in np.split(np.arange(len(starts)), breaks):
        if len(run) < SELF_LOOP:
            continue
        states = np.vstack([log["measured_starts"][run[0]], log["measured_ends"][run]])
        mae, count = measured_self_loop_mae(net.forward, states, inputs[run], dt, SELF_LOOP)
        total, windows = total + count * mae, windows + count
    return float(np.mean(total / windows / half_width))


SELECTION_SCORES = (("held_out", "the trainer's held-out rows"), ("noisy_self_loop", "a 20-step self-loop on a noisy log"))


def selection(summary: dict) -> list[dict]:
    """Per data size: the data-driven model a user would pick by each score of SELECTION_SCORES
    (the lowest), beside the best one on the noise-free test log of the real plant."""
    rows = []
    for size in summary["sizes"]:
        candidates = [m for m in summary["models"] if m["size"] == size and m.get("held_out") is not None]
        if not candidates:
            continue
        picked = {score: min(candidates, key=lambda m, s=score: m[s]) for score, _ in SELECTION_SCORES}
        best = min(candidates, key=lambda m: m["accuracy"]["one_interval_relative"])
        rows.append({"size": size, "candidates": candidates, "picked": picked, "best": best})
    return rows


def default_weight_models(summary: dict) -> list[dict]:
    """Per data size whose default physics weight (physics_weight_for_intervals) was trained: that
    model, and its one-interval and self-loop MAE over the best data-driven model's of the size."""
    rows = []
    for size in summary["sizes"]:
        candidates = [m for m in summary["models"] if m["size"] == size]
        model = next((m for m in candidates if m.get("lam") == physics_weight_for_intervals(size)), None)
        if model is None:
            continue
        best = {key: min(m["accuracy"][key] for m in candidates)
                for key in ("one_interval_relative", "self_loop_relative")}
        rows.append({"size": size, "model": model,
                     "one_interval_ratio": model["accuracy"]["one_interval_relative"] / best["one_interval_relative"],
                     "self_loop_ratio": model["accuracy"]["self_loop_relative"] / best["self_loop_relative"]})
    return rows


def page_cells(text: str, lams: tuple[float, ...] = DEFAULT_LAMS) -> dict:
    """The cells of a results page made of this tool's tables (docs/mismatch.md): per `### ` section
    and data size, each data-driven model's one-interval and self-loop MAE by its physics weight
    (0: data only) and the noisy self-loop's pick ("sweep"), read back from the printed rows.
    Sections without every weight at every size are left out."""
    kinds = {"data": 0.0, **{data_physics_kind(lam): lam for lam in lams}}
    cells: dict = {}
    section = None
    for line in text.splitlines():
        if line.startswith("### "):
            section = line[4:].strip()
            continue
        columns = [c.strip() for c in line.strip().strip("|").split("|")]
        if section is None or len(columns) < 4:
            continue
        if columns[0] in kinds and columns[1].isdigit():      # a model row
            cell = cells.setdefault(section, {}).setdefault(int(columns[1]), {})
            cell[kinds[columns[0]]] = (float(columns[2]), float(columns[3]))
        elif columns[0].isdigit() and len(columns) == 6:      # a selection row: column 5 is the noisy self-loop's pick
            one, loop = columns[4].rsplit(": ", 1)[1].split(" / ")
            cells.setdefault(section, {}).setdefault(int(columns[0]), {})["sweep"] = (float(one), float(loop))
    return {section: by_size for section, by_size in cells.items()
            if all(set(lams) | {0.0} <= set(cell) for cell in by_size.values())}


def physics_weight_table(text: str) -> str:
    """Per section and size of a results page: the MAE of the trainer's default weight, of fixed
    weights and of the sweep's pick over the best data-driven model of the cell (one interval /
    self-loop); their geometric means and worst ratios over every cell; and the two assignments of
    one weight per size with the best geometric mean on each score."""
    cells = page_cells(text)
    sizes = sorted({size for by_size in cells.values() for size in by_size})
    choices = {"the default (20 / N)": physics_weight_for_intervals,
               **{f"a fixed {lam:g}": (lambda size, lam=lam: lam) for lam in DEFAULT_LAMS},
               "the sweep's pick": lambda size: "sweep"}

    def ratio(cell: dict, key) -> tuple[float, float] | None:
        if key not in cell:
            return None
        return tuple(cell[key][k] / min(v[k] for name, v in cell.items() if name != "sweep") for k in (0, 1))

    def ratios(pick) -> list[tuple[float, float]]:
        found = (ratio(cell, pick(size)) for by_size in cells.values() for size, cell in by_size.items())
        return [r for r in found if r is not None]

    def geometric_mean(values: list[float]) -> float:
        return math.exp(sum(map(math.log, values)) / len(values))

    lines = ["| section | " + " | ".join(f"{name} at {', '.join(map(str, sizes))}" for name in choices) + " |",
             "| --- " * (len(choices) + 1) + "|"]
    for section, by_size in cells.items():
        row = [", ".join("-" if r is None else f"{r[0]:.2f} / {r[1]:.2f}"
                         for r in (ratio(by_size[size], pick(size)) for size in sorted(by_size)))
               for pick in choices.values()]
        lines.append(f"| {section} | " + " | ".join(row) + " |")
    lines.append("")
    for name, pick in choices.items():
        values = ratios(pick)
        lines.append(f"- {name}: {len(values)} cells; " + ", ".join(
            f"{score} {geometric_mean([v[k] for v in values]):.3f} and {max(v[k] for v in values):.2f}"
            for k, score in ((0, "one interval"), (1, "self-loop"))) + " (geometric mean and worst)")
    weights = (0.0, *DEFAULT_LAMS)
    ranked = []
    for assignment in itertools.product(weights, repeat=len(sizes)):
        values = ratios(dict(zip(sizes, assignment)).get)
        ranked.append(([geometric_mean([v[k] for v in values]) for k in (0, 1)],
                       [max(v[k] for v in values) for k in (0, 1)], assignment))
    for k, score in ((0, "one interval"), (1, "self-loop")):
        for what, order in (("geometric means", lambda r: (r[0][k], r[1][k])), ("worst ratios", lambda r: (r[1][k], r[0][k]))):
            best = sorted(ranked, key=order)[:2]
            lines.append(f"- of the {len(ranked)} assignments of one of {', '.join(f'{w:g}' for w in weights)} to the "
                         f"sizes {', '.join(map(str, sizes))}, the best {what} on the {score}: " + "; ".join(
                             f"{', '.join(f'{w:g}' for w in a)} (mean {g[k]:.4f}, worst {m[k]:.3f})" for g, m, a in best))
    return "\n".join(lines) + "\n"


# --- tables and figures ------------------------------------------------------------------------------

def fmt(value: float, digits: int = 3) -> str:
    return "-" if value is None or (isinstance(value, float) and not math.isfinite(value)) else f"{value:.{digits}g}"


def markdown(summary: dict) -> str:
    lines = [f"### {summary['plant']}: {summary['mismatch']}", ""]
    if "models" in summary:
        lines += ["| model | measured intervals | one-interval MAE (% of box) | 20-step self-loop MAE (% of box) | "
                  "IAE paper | IAE offset-free | settling offset-free [s] | input TV offset-free | train [s] |",
                  "| --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
        for m in summary["models"]:
            a, paper, free = m["accuracy"], m["closed_loop"]["paper"], m["closed_loop"]["offset-free"]
            lines.append(f"| {m['kind']} | {m['size'] or '-'} | {fmt(100 * a['one_interval_relative'])} | "
                         f"{fmt(100 * a['self_loop_relative'])} | {fmt(paper['iae'])} | {fmt(free['iae'])} | "
                         f"{fmt(free['settling_mean_s'])}{' (+%d unsettled)' % free['unsettled_segments'] if free['unsettled_segments'] else ''} | "
                         f"{fmt(free['input_total_variation'])} | {fmt(m['train_wall_s'], 4)} |")
        nominal = summary["nominal_equations"]
        lines.append(f"| nominal equations (CVODE) | - | {fmt(100 * nominal['one_interval_relative'])} | | | | | | |")
        for label, b in summary["baselines"].items():
            settling = fmt(b["settling_mean_s"]) + (f" (+{b['unsettled_segments']} unsettled)" if b["unsettled_segments"] else "")
            lines.append(f"| {label} on the real plant | - | | | {fmt(b['iae'])} | | {settling} | "
                         f"{fmt(b['input_total_variation'])} | |")
        def test_scores(m: dict) -> str:
            return f"{fmt(100 * m['accuracy']['one_interval_relative'])} / {fmt(100 * m['accuracy']['self_loop_relative'])}"

        lines += ["", "Choosing among the data-driven models without the real plant: the model each score picks "
                  "(scores: MAE, % of box, against noisy measurements) and its one-interval / self-loop MAE on the "
                  "test log, beside the best on the test log:", "",
                  "| measured intervals | " + " | ".join(f"scores: {label} | picked" for _, label in SELECTION_SCORES)
                  + " | best on the test log |", "| --- " * (2 * len(SELECTION_SCORES) + 2) + "|"]
        for r in selection(summary):
            cells = []
            for score, _ in SELECTION_SCORES:
                cells.append(", ".join(f"{m['kind']} {fmt(100 * m[score])}" for m in r["candidates"]))
                cells.append(f"{r['picked'][score]['kind']}: {test_scores(r['picked'][score])}")
            lines.append(f"| {r['size']} | " + " | ".join(cells) + f" | {r['best']['kind']}: {test_scores(r['best'])} |")
        defaults = default_weight_models(summary)
        if defaults:
            lines += ["", "The trainer's default physics weight (20 / N within [0.001, 0.1], "
                      "`physics_weight_for_intervals`) per size, its one-interval / self-loop MAE and their ratio "
                      "to the best data-driven model of the size: " + "; ".join(
                          f"{r['size']} intervals, lam {r['model']['lam']:g}: {test_scores(r['model'])} %, "
                          f"{r['one_interval_ratio']:.2f} / {r['self_loop_ratio']:.2f} x" for r in defaults) + "."]
        lines.append("")
    online = summary["online"]
    lines += [f"Online mismatch, {online['change']} (committed model, not retrained):", "",
              f"| controller | IAE from {fmt(online['time'])} s, unchanged plant | IAE from then, changed plant | "
              "max excess error (bands) | recovery [s] | statuses after the change |",
              "| --- | --- | --- | --- | --- | --- |"]
    for label, r in online.items():
        if not isinstance(r, dict) or label == "controllers":
            continue
        statuses = ", ".join(f"{k} {v}" for k, v in sorted(r["statuses_after_change"].items()))
        lines.append(f"| {label} | {fmt(r['iae_after_change_unchanged'])} | {fmt(r['iae_after_change'])} | "
                     f"{fmt(r['max_excess_in_bands'], 2)} | {fmt(r['recovery_s'])} | {statuses} |")
    return "\n".join(lines) + "\n"


def figure(summary: dict, path: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    physics = next(m for m in summary["models"] if m["kind"] == "physics")
    kinds = [k for k in dict.fromkeys(m["kind"] for m in summary["models"]) if k != "physics"]
    for kind, style, colour in zip(kinds, ("s--", "o-", "^-.", "v:", "d-"), ("tab:blue", "tab:orange", "tab:cyan",
                                                                           "tab:olive", "tab:brown")):
        rows = [m for m in summary["models"] if m["kind"] == kind]
        sizes = [m["size"] for m in rows]
        axes[0].plot(sizes, [100 * m["accuracy"]["one_interval_relative"] for m in rows], style, color=colour,
                     label=f"{kind}, one interval")
        axes[0].plot(sizes, [100 * m["accuracy"]["self_loop_relative"] for m in rows], style, color=colour, alpha=0.4,
                     label=f"{kind}, 20-step self-loop")
        axes[1].plot(sizes, [m["closed_loop"]["paper"]["iae"] for m in rows], style, color=colour,
                     label=f"adaptive, {kind}")
    # What a user gets without the real plant: per size, the data-driven model that a 20-step
    # self-loop on a noisy log picks (python -m pinnpid.train.sweep; selection()).
    picked = [(r["size"], r["picked"]["noisy_self_loop"]) for r in selection(summary)]
    if picked:
        sizes = [size for size, _ in picked]
        axes[0].plot(sizes, [100 * m["accuracy"]["one_interval_relative"] for _, m in picked], "*-", color="k", ms=10,
                     lw=2, alpha=0.7, label="picked by a noisy self-loop, one interval")
        axes[1].plot(sizes, [m["closed_loop"]["paper"]["iae"] for _, m in picked], "*-", color="k", ms=10, lw=2,
                     alpha=0.7, label="adaptive, the picked model")
    defaults = default_weight_models(summary)
    if defaults:
        sizes = [r["size"] for r in defaults]
        style = dict(color="tab:pink", ms=9, lw=2, alpha=0.8)
        axes[0].plot(sizes, [100 * r["model"]["accuracy"]["one_interval_relative"] for r in defaults], "P--", **style,
                     label="the trainer's default weight (20 / N), one interval")
        axes[1].plot(sizes, [r["model"]["closed_loop"]["paper"]["iae"] for r in defaults], "P--", **style,
                     label="adaptive, the default weight's model")
    axes[0].axhline(100 * physics["accuracy"]["one_interval_relative"], color="k", lw=1, label="physics only, one interval")
    axes[0].axhline(100 * physics["accuracy"]["self_loop_relative"], color="k", lw=1, ls=":", label="physics only, self-loop")
    axes[0].axhline(100 * summary["nominal_equations"]["one_interval_relative"], color="tab:gray", lw=1, ls="-.",
                    label="nominal equations, one interval")
    axes[1].axhline(physics["closed_loop"]["paper"]["iae"], color="k", lw=1, label="adaptive, physics only")
    for (label, b), colour in zip(summary["baselines"].items(), ("tab:red", "tab:purple", "tab:green")):
        axes[1].axhline(b["iae"], color=colour, lw=1, ls="--", label=label)
    axes[0].set(xscale="log", yscale="log", xlabel="measured intervals", ylabel="MAE, % of the state box",
                title=f"{summary['plant']}: model error on the real plant")
    axes[1].set(xscale="log", yscale="log", xlabel="measured intervals", ylabel="IAE",
                title=f"{summary['scenario']}, real plant (preset paper)")
    for ax in axes:
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=7)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--plants", default=",".join(DEFAULT_PLANTS), help=f"of {', '.join(MISMATCH)}")
    parser.add_argument("--out", default="results/mismatch")
    parser.add_argument("--jobs", type=int, default=max(1, (os.cpu_count() or 1)), help="trainings at once (1 thread each)")
    parser.add_argument("--adam-iters", type=int, default=6000)
    parser.add_argument("--batch", type=int, default=0, help="data rows and physics points per Adam step (0: the trainer's)")
    parser.add_argument("--dtype", default="float64", choices=("float64", "float32"))
    parser.add_argument("--sizes", default=",".join(str(n) for n in DEFAULT_SIZES))
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--figures", default="docs/figures", help="where mismatch-PLANT-BUDGET.png goes ('' for none)")
    parser.add_argument("--online-only", action="store_true", help="only the online mismatch (item 3)")
    parser.add_argument("--lam-measured", default=",".join(f"{lam:g}" for lam in DEFAULT_LAMS),
                        help="physics weights of the data + physics models, comma-separated (the loss balance)")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                        help="run_scenario keys for the adaptive controller's offset-free runs (a probe: "
                             "with --out on a copy of the cache)")
    parser.add_argument("--weight-table", metavar="PAGE",
                        help="print the physics-weight comparison over the tables of PAGE (docs/mismatch.md), run nothing")
    args = parser.parse_args(argv)
    OFFSET_FREE_OPTIONS.update(parse_settings(args.set))
    if args.weight_table:
        print(physics_weight_table(Path(args.weight_table).read_text()), end="")
        return 0
    sizes = sorted(int(s) for s in args.sizes.split(","))
    plants = [p for p in args.plants.split(",") if p]
    unknown = [p for p in plants if p not in MISMATCH or p not in pinnpid.BUILTIN_PLANTS]
    if unknown:
        parser.error(f"unknown plant(s) {', '.join(unknown)} (known: {', '.join(p for p in MISMATCH if p in pinnpid.BUILTIN_PLANTS)})")
    started = time.time()
    for plant in plants:
        case = MISMATCH[plant]
        budget = Budget(args.adam_iters, args.batch, args.dtype, args.seed)
        out = Path(args.out) / plant / budget.name()
        print(f"{plant}: {case.description} -> {out}", flush=True)
        lams = tuple(float(v) for v in args.lam_measured.split(","))
        summary = run_plant(case, out, sizes, budget, args.jobs, args.online_only, lams)
        (out / "summary.json").write_text(json.dumps(summary, indent=1))
        table = markdown(summary)
        (out / "table.md").write_text(table)
        print(table, flush=True)
        if args.figures and not args.online_only:
            figure(summary, Path(args.figures) / f"mismatch-{plant}-{budget.name()}.png")
    print(f"wall time {time.time() - started:.0f} s", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
