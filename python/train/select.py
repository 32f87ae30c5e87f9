"""Model selection on a measured log: of several models of one plant, the one whose multi-step
predictions follow the log best.

    .venv/bin/python -m pinnpid.train.select --log LOG.npz MODEL.pinn MODEL.pinn ... [--horizon 20] [--json]

The score is `validate --log`'s: `horizon`-step self-loops from every interval boundary of the
log (t (K,), x (K, n), u (K, m), uniformly sampled, the input held over each dT), started from
the measured state and compared with the measured states, as the mean over the coordinates of
MAE / width of the state box. What it is for: the physics weight of data + nominal physics
(`--lam-measured`) that a plant needs depends on the data size and on how wrong the nominal
model is, and the trainer's own held-out score (single intervals of noisy data) cannot tell the
candidates apart at small sizes; this one can (docs/mismatch.md, "Choosing lam without the real
plant"). Train the candidates on one part of the log, select on another. Trains nothing.
"""
from __future__ import annotations

import argparse
import json
import sys
from typing import Sequence

import numpy as np

import pinnpid

from .validate import measured_self_loop


def score_models(models: Sequence[str], log: str, horizon: int = 20) -> list[dict]:
    """`measured_self_loop` of each model, with its mean relative score; the models must be of one
    plant (the same states, inputs and dT)."""
    results, first = [], None
    for path in models:
        net = pinnpid.Mlp.load(str(path))
        signature = (net.plant, net.dt, len(net.state_box[0]), len(net.input_box[0]))
        if first is None:
            first = signature
        elif signature != first:
            raise ValueError(f"{path}: a model of plant {signature[0]!r} (dT {signature[1]:g} s, {signature[2]} states, "
                             f"{signature[3]} inputs) among models of {first[0]!r} (dT {first[1]:g} s, {first[2]} states, "
                             f"{first[3]} inputs)")
        case = measured_self_loop(net, log, horizon)
        results.append({"model": str(path), "score": float(np.mean(case["mae_of_box_width"])), **case})
    return results


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m pinnpid.train.select", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("models", nargs="+", help=".pinn weight files of one plant")
    parser.add_argument("--log", required=True, help="a measured log .npz (t, x, u), not used to train the models")
    parser.add_argument("--horizon", type=int, default=20, help="intervals per self-loop (default 20, the controller's horizon)")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    args = parser.parse_args(argv)
    try:
        results = score_models(args.models, args.log, args.horizon)
    except (ValueError, pinnpid.WeightFileError) as error:  # DataError is a ValueError
        print(f"select: {error}", file=sys.stderr)
        return 2
    best = min(results, key=lambda r: r["score"])
    if args.json:
        print(json.dumps({"picked": best["model"], "models": results}))
    else:
        print(f"{args.horizon}-step self-loop on {args.log} ({best['windows']} windows), MAE / box width:")
        for r in results:
            print(f"  {r['score']:.4e}  {r['model']}{'  <- picked' if r is best else ''}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
