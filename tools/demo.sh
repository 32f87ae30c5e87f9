#!/usr/bin/env bash
# Sets up everything (Debian packages, .venv, build/) and runs the main job: the paper's
# manipulator regulation experiment, the adaptive PID controller on the shipped PINN
# (models/manipulator.pinn) against the CVODE plant, beside the paper's fixed-gain PID. Prints
# both against the paper's numbers and writes results/demo/{adaptive,fixed}/ (trajectory.csv,
# metrics.json) and results/demo/manipulator-regulation.png. Extra arguments go to pinnpid-sim.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
"$ROOT/tools/setup.sh"
OUT="$ROOT/results/demo"
for controller in adaptive fixed; do
  "$ROOT/build/pinnpid-sim" --scenario manipulator-regulation --controller "$controller" --out "$OUT/$controller" "$@"
done
"$ROOT/.venv/bin/python" "$ROOT/tools/compare_with_paper.py" "$OUT/adaptive" "$OUT/fixed"
"$ROOT/.venv/bin/python" "$ROOT/tools/plot_scenario.py" "$OUT/fixed" "$OUT/adaptive" \
    --out "$OUT/manipulator-regulation.png" --title "manipulator-regulation: fixed vs adaptive PID"
