#!/usr/bin/env bash
# Sets up everything (Debian packages, .venv, build/) and runs the whole test suite:
# every GoogleTest case and the pytest suite, all through ctest.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
"$ROOT/tools/setup.sh"
JOBS="${PINNPID_JOBS:-$(nproc 2>/dev/null || echo 2)}"
exec ctest --test-dir "$ROOT/build" --output-on-failure -j "$JOBS" "$@"
