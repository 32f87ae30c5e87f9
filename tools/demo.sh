#!/usr/bin/env bash
# Sets up everything (Debian packages, .venv, build/) and runs the main job: the paper's
# manipulator regulation experiment, the adaptive PID controller on the shipped PINN
# (models/manipulator.pinn) against the CVODE plant with its default preset, offset-free
# (adaptive), and as the paper states it (adaptive-paper: --preset paper), beside the paper's
# fixed-gain PID (fixed) and the grid-tuned one (tuned). Each run prints its IAE, input total
# variation and late error; the paper's controller and fixed PID are compared with the paper's
# numbers. Writes results/demo/<run>/ (trajectory.csv, metrics.json) and
# results/demo/manipulator-regulation.png. Extra arguments go to every pinnpid-sim run.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
"$ROOT/tools/setup.sh"
OUT="$ROOT/results/demo"
sim() { "$ROOT/build/pinnpid-sim" --scenario manipulator-regulation "$@"; }
for controller in adaptive fixed tuned; do
  sim --controller "$controller" --out "$OUT/$controller" "$@"
done
sim --controller adaptive --preset paper --out "$OUT/adaptive-paper" "$@"
"$ROOT/.venv/bin/python" "$ROOT/tools/compare_with_paper.py" "$OUT/adaptive-paper" "$OUT/fixed"
"$ROOT/.venv/bin/python" "$ROOT/tools/plot_scenario.py" "$OUT/fixed" "$OUT/tuned" "$OUT/adaptive-paper" \
    "$OUT/adaptive" --out "$OUT/manipulator-regulation.png" \
    --title "manipulator-regulation: fixed and tuned PID, adaptive (paper) and adaptive (default: offset-free)"
