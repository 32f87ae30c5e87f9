#!/usr/bin/env bash
# Sets up everything (Debian packages, .venv, build/) and runs the main job.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
"$ROOT/tools/setup.sh"
exec "$ROOT/build/pinnpid-demo" "$@"
