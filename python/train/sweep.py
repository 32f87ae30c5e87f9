"""Physics-weight sweep: train one model per `--lam-measured` value and keep the one whose
multi-step predictions follow a separate measured log best.

    .venv/bin/python -m pinnpid.train.sweep --plant FILE.py:NAME --data train.npz --out OUT.pinn \\
        --select-log held_out_log.npz [--lam-measured-values 0.1,0.01,0.001] [--horizon 20] [TRAINER FLAGS]

Every flag of `python -m pinnpid.train` applies to each candidate (`--resume` included), except
`--lam-measured`, which the sweep sets from `--lam-measured-values` (comma list, each >= 0: 0 is
data only). `--data` is required: lam_measured is the physics weight with measured data.

Why: the weight of the nominal physics against measured data that a plant needs depends on the
data size and on how wrong the nominal model is, and the trainer's own held-out score (a tenth of
the measured rows, one interval each) cannot tell the candidates apart at small sizes, where the
sensor noise puts a floor under it; a 20-step self-loop on a stretch of the log that no candidate
was trained on can (docs/mismatch.md, "Choosing lam without the real plant"). The score is
`pinnpid.train.select`'s (`score_models`): the mean over the coordinates of the self-loop MAE /
width of the state box; the lowest wins, a tie goes to the earlier value of the list.

Files, for `--out models/oven.pinn` and lam 0.01:
- `models/oven.lam0.01.pinn` and its report `models/oven.lam0.01.json` (export_model's), run
  directory `models/oven.lam0.01.run/` (or `RUN_DIR/lam0.01/` with `--run-dir RUN_DIR`): one
  per candidate, so `--resume` resumes each from its own checkpoint;
- `models/oven.pinn` and `models/oven.json`: byte copies of the picked candidate's model and
  report (whose `model` and `config` name the candidate);
- `models/oven.sweep.json`: every candidate's lam, files, self-loop score and the trainer's
  held-out metric, the pick, the log and the horizon.

A killed sweep can be rerun with the same command. A candidate is not trained again when its
.pinn and report exist, the report's stored `config` equals the candidate's configuration (every
TrainConfig field at the plant's interval, as the trainer stores it, but `out` and `run_dir`),
and the report is newer than `--data` and a user plant's FILE.py. Before a candidate is trained
its old .pinn and report are deleted, so that a run killed between the two writes never leaves a
pair that looks finished. Runs as one process (not under torchrun).
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import shutil
import sys
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Callable, Sequence

import numpy as np

import pinnpid

from .cli import build_parser
from .config import TrainConfig
from .measured import boundaries_from_log, load_log
from .metrics import measured_self_loop_mae
from .select import score_models

DEFAULT_VALUES = "0.1,0.01,0.001"
# Fields that only say where files go: a change of them alone does not make a candidate stale.
LOCATION_FIELDS = ("out", "run_dir")


def parse_lam_values(text: str) -> list[float]:
    """The physics weights of a comma list: finite, >= 0, no duplicates, at least one."""
    items = [item.strip() for item in text.split(",")]
    if not text.strip():
        raise ValueError("--lam-measured-values: empty, give a comma list such as 0.1,0.01,0.001")
    values: list[float] = []
    spelt: list[str] = []
    for item in items:
        if not item:
            raise ValueError(f"--lam-measured-values {text!r}: an empty entry")
        try:
            value = float(item)
        except ValueError:
            raise ValueError(f"--lam-measured-values: {item!r} is not a number") from None
        if not math.isfinite(value):
            raise ValueError(f"--lam-measured-values: {item!r} is not finite")
        if value < 0:
            raise ValueError(f"--lam-measured-values: {item!r} is negative (0 is data only)")
        value = abs(value)                       # -0.0 is 0
        if value in values:
            raise ValueError(f"--lam-measured-values: {item!r} is a duplicate of {spelt[values.index(value)]!r}")
        values.append(value)
        spelt.append(item)
    return values


def lam_spelling(lam: float) -> str:
    """A file-safe spelling that tells every float apart: the shortest repr, "1" for 1.0."""
    text = repr(float(lam))
    return text[:-2] if text.endswith(".0") else text


def out_stem(out: str | Path) -> Path:
    """`--out` without its suffix: models/oven.pinn -> models/oven."""
    return Path(out).with_suffix("")


@dataclass(frozen=True)
class Candidate:
    """One physics weight and the configuration that trains it."""

    lam: float
    config: TrainConfig

    @property
    def model(self) -> Path:
        return Path(self.config.out)

    @property
    def report(self) -> Path:
        return self.model.with_suffix(".json")    # export_model's name


def make_candidates(cfg: TrainConfig, lams: Sequence[float]) -> list[Candidate]:
    """Each lam with its own output file and run directory next to `cfg.out`."""
    stem = out_stem(cfg.out)
    candidates = []
    for lam in lams:
        name = f"lam{lam_spelling(lam)}"
        run_dir = str(Path(cfg.run_dir) / name) if cfg.run_dir else ""   # "": the trainer's <out>.run/
        candidates.append(Candidate(lam, replace(cfg, out=f"{stem}.{name}.pinn", run_dir=run_dir, lam_measured=lam)))
    return candidates


def comparable(config: dict) -> dict:
    return {k: v for k, v in config.items() if k not in LOCATION_FIELDS}


def input_files(cfg: TrainConfig) -> list[Path]:
    """The files a candidate is trained from: the measured data and a user plant's FILE.py."""
    files = [Path(cfg.data)]
    if cfg.system not in pinnpid.BUILTIN_PLANTS:
        files.append(Path(cfg.system.rpartition(":")[0]))
    return files


def is_trained(candidate: Candidate, resolved: TrainConfig) -> bool:
    """Whether the candidate's .pinn and report are those of its configuration (`resolved`: at the
    plant's interval, as the trainer stores it) and newer than the files it was trained from."""
    if not (candidate.model.is_file() and candidate.report.is_file()):
        return False
    try:
        stored = json.loads(candidate.report.read_text(encoding="utf-8"))["config"]
    except (OSError, ValueError, KeyError, TypeError):
        return False
    if not isinstance(stored, dict) or comparable(stored) != comparable(resolved.to_dict()):
        return False
    written = candidate.report.stat().st_mtime
    return all(not f.is_file() or f.stat().st_mtime <= written for f in input_files(resolved))


def check_log(cfg: TrainConfig, log: str | Path, horizon: int) -> int:
    """Refuses, before anything is trained, a log that the candidates could not be scored on; the
    number of self-loop windows it gives."""
    from .trainer import make_plant, with_plant_interval

    plant = make_plant(cfg.system, cfg.plant_preset, cfg.plant_parameters)
    dt = with_plant_interval(cfg, plant).dt
    n = plant.state_size
    t, x, u = load_log(log, n, plant.input_size)     # its errors name the file
    try:
        states, inputs = boundaries_from_log(t, x, u, dt)
        _, windows = measured_self_loop_mae(lambda z: z[:, 1:1 + n], states, inputs, dt, horizon)
    except ValueError as error:
        raise ValueError(f"--select-log {log}: {str(error).removeprefix('log: ')}") from None
    return windows


def train(cfg: TrainConfig, resume: bool, progress_bar: bool) -> None:
    """`python -m pinnpid.train` in this process: train, export the .pinn and its report."""
    from .export import export_model
    from .trainer import Trainer

    trainer = Trainer(cfg, resume=resume)
    try:
        trainer.run(progress_bar=progress_bar)
        export_model(trainer)
    except BaseException:
        trainer.close(synchronize=False)
        raise
    trainer.close()


@dataclass
class Result:
    """A scored candidate."""

    lam: float
    model: str
    report: str
    trained: bool                    # trained by this run (False: its files were up to date)
    score: float                     # horizon-step self-loop MAE / box width, mean over the coordinates
    windows: int
    self_loop_mae_of_box_width: list
    held_out_score: float | None     # the trainer's held-out rows: MAE / box width, mean over the coordinates
    held_out_measured: dict | None   # the report's validation.held_out_measured
    best_selection_metric: float | None
    iterations: dict | None


def pick(results: Sequence[Result]) -> Result:
    """The lowest finite score; the earliest on a tie."""
    finite = [r for r in results if math.isfinite(r.score)]
    if not finite:
        raise ValueError("no candidate has a finite self-loop score: " +
                         ", ".join(f"lam {lam_spelling(r.lam)} {r.score}" for r in results))
    return min(finite, key=lambda r: r.score)


def sweep(cfg: TrainConfig, lams: Sequence[float], log: str | Path, horizon: int = 20, resume: bool = False,
          progress_bar: bool = False, echo: Callable[[str], None] = print) -> dict:
    """Trains the candidates that are not up to date, scores all on `log`, copies the best to
    `cfg.out` (report beside it) and writes the sweep report; returns that report."""
    from .trainer import make_plant, with_plant_interval

    if not cfg.data:
        raise ValueError("the sweep needs measured data (--data FILE.npz): lam_measured is the physics weight "
                         "with measured data")
    if not lams:
        raise ValueError("no physics weights to sweep")
    if int(os.environ.get("WORLD_SIZE", "1")) > 1:
        raise ValueError("the sweep runs as one process: train the candidates under torchrun with "
                         "python -m pinnpid.train, then pick with python -m pinnpid.train.select")
    check_log(cfg, log, horizon)
    plant = make_plant(cfg.system, cfg.plant_preset, cfg.plant_parameters)
    candidates = make_candidates(cfg, lams)
    trained = {}
    for c in candidates:
        if is_trained(c, with_plant_interval(c.config, plant)):
            echo(f"lam {lam_spelling(c.lam)}: {c.model} is up to date, not trained again")
            trained[c.lam] = False
            continue
        echo(f"lam {lam_spelling(c.lam)}: training {c.model}")
        c.model.unlink(missing_ok=True)
        c.report.unlink(missing_ok=True)
        train(c.config, resume, progress_bar)
        trained[c.lam] = True

    scores = score_models([str(c.model) for c in candidates], str(log), horizon)
    results = []
    for c, s in zip(candidates, scores):
        report = json.loads(c.report.read_text(encoding="utf-8"))
        held = report.get("validation", {}).get("held_out_measured")
        results.append(Result(
            lam=c.lam, model=str(c.model), report=str(c.report), trained=trained[c.lam], score=s["score"],
            windows=s["windows"], self_loop_mae_of_box_width=s["mae_of_box_width"],
            held_out_score=float(np.mean(held["mae_of_box_width"])) if held else None, held_out_measured=held,
            best_selection_metric=report.get("best_selection_metric"), iterations=report.get("iterations")))
    best = pick(results)

    out = Path(cfg.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(best.model, out)
    shutil.copyfile(best.report, out.with_suffix(".json"))
    summary = {
        "picked": {"lam": best.lam, "model": best.model},
        "out": str(out), "out_report": str(out.with_suffix(".json")),
        "log": str(log), "horizon": horizon, "data": cfg.data,
        "score": f"{horizon}-step self-loop on the log from every interval boundary: MAE / state box width, "
                 "mean over the coordinates (pinnpid.train.select); the lowest is picked",
        "held_out_score": "the trainer's held-out measured rows (validation.held_out_measured of the report): "
                          "MAE / state box width, mean over the coordinates; not used to pick",
        "candidates": [dataclasses.asdict(r) for r in results],
    }
    sweep_path = Path(f"{out_stem(out)}.sweep.json")
    sweep_path.write_text(json.dumps(summary, indent=2) + "\n", encoding="utf-8")
    summary["sweep_report"] = str(sweep_path)
    return summary


def format_table(summary: dict) -> str:
    rows = summary["candidates"]
    lines = [f"{summary['horizon']}-step self-loop on {summary['log']} ({rows[0]['windows']} windows), "
             "MAE / box width; the trainer's held-out rows beside it:",
             f"  {'lam':>8}  {'self-loop':>10}  {'held-out':>10}  model"]
    for r in rows:
        held = f"{r['held_out_score']:.4e}" if r["held_out_score"] is not None else "-"
        mark = "  <- picked" if r["model"] == summary["picked"]["model"] else ""
        lines.append(f"  {lam_spelling(r['lam']):>8}  {r['score']:.4e}  {held:>10}  {r['model']}"
                     f"{'' if r['trained'] else ' (up to date)'}{mark}")
    lines.append(f"wrote {summary['out']}, {summary['out_report']} and {summary['sweep_report']}")
    return "\n".join(lines)


def build_sweep_parser() -> argparse.ArgumentParser:
    parser = build_parser()
    parser.prog = "python -m pinnpid.train.sweep"
    parser.description = __doc__
    parser.set_defaults(lam_measured=None)       # set per candidate; given explicitly, it is refused
    for action in parser._actions:
        if action.dest == "lam_measured":
            action.help = "not here: each candidate's is one of --lam-measured-values"
    parser.add_argument("--lam-measured-values", default=DEFAULT_VALUES,
                        help=f"comma list of physics weights, each >= 0 (0: data only); default: {DEFAULT_VALUES}")
    parser.add_argument("--select-log", required=True,
                        help="a measured log .npz (t, x, u) that is not in --data: the candidates are scored on it")
    parser.add_argument("--horizon", type=int, default=20,
                        help="intervals per self-loop on --select-log (default 20, the controller's horizon)")
    return parser


def config_from_args(args: argparse.Namespace) -> TrainConfig:
    """The TrainConfig of the trainer's flags; lam_measured is the dataclass default until each
    candidate sets its own."""
    values = {f.name: getattr(args, f.name) for f in dataclasses.fields(TrainConfig)
              if f.name not in ("extra", "lam_measured")}
    return TrainConfig(**values)


def main(argv: Sequence[str] | None = None) -> int:
    args = build_sweep_parser().parse_args(argv)
    try:
        if args.lam_measured is not None:
            raise ValueError("--lam-measured: the sweep sets it per candidate, give --lam-measured-values instead")
        if not args.data:
            raise ValueError("--data FILE.npz is required: the sweep is over lam_measured, the physics weight "
                             "with measured data")
        lams = parse_lam_values(args.lam_measured_values)
        summary = sweep(config_from_args(args), lams, args.select_log, args.horizon, resume=args.resume,
                        progress_bar=not args.no_progress and sys.stderr.isatty(),
                        echo=lambda line: print(line, file=sys.stderr))
    except (ValueError, pinnpid.WeightFileError) as error:  # DataError and PlantError are ValueErrors
        print(f"sweep: {error}", file=sys.stderr)
        return 2
    print(format_table(summary))
    return 0


if __name__ == "__main__":
    sys.exit(main())
