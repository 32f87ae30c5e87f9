#!/usr/bin/env bash
# Sets up everything (Debian packages, .venv, build/) and runs the whole test suite:
# every GoogleTest case and the pytest suite, all through ctest.
#
#   tools/test.sh [ctest args...]     the suite in build/
#   tools/test.sh --sanitize [...]    the C++ suite built with AddressSanitizer and
#                                     UndefinedBehaviorSanitizer in build-sanitize/ (no Python
#                                     module, no benchmarks; what is left out and why: below)
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
JOBS="${PINNPID_JOBS:-$(nproc 2>/dev/null || echo 2)}"
if [[ "${1:-}" == "--sanitize" ]]; then
  shift
  "$ROOT/tools/setup.sh"
  SAN="$ROOT/build-sanitize"
  if [[ ! -f "$SAN/build.ninja" ]]; then
    cmake -S "$ROOT" -B "$SAN" -G Ninja -DCMAKE_BUILD_TYPE=RelWithDebInfo \
      -DPINNPID_SANITIZE=address,undefined -DPINNPID_BUILD_PYTHON=OFF -DPINNPID_BUILD_BENCH=OFF
  fi
  cmake --build "$SAN" -j "$JOBS"
  source "$ROOT/tools/sanitizer_env.sh"
  # Left out: the timing tests (sanitized code is several times slower), the fuzzer, the
  # ThreadSanitizer check and the installed-package test (they build their own binaries), and
  # the instruction counts (valgrind cannot run ASan binaries; the qemu count builds its own).
  exec ctest --test-dir "$SAN" --output-on-failure -j "$JOBS" -LE timing \
    -E "WeightFileFuzzer|ThreadSanitizer|consumer_project|InstructionCounts" "$@"
fi
"$ROOT/tools/setup.sh"
exec ctest --test-dir "$ROOT/build" --output-on-failure -j "$JOBS" "$@"
