#!/usr/bin/env bash
# Shared setup for tools/demo.sh and tools/test.sh: installs what is missing, then configures
# and builds into build/. Idempotent: a second run installs nothing and rebuilds only what changed.
#
#   tools/setup.sh            # everything
#   PINNPID_SKIP_APT=1 ...    # do not touch Debian packages (e.g. no root)
#   PINNPID_BUILD_DIR=dir     # build somewhere other than build/
set -euo pipefail

ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
BUILD_DIR="${PINNPID_BUILD_DIR:-$ROOT/build}"
VENV="$ROOT/.venv"
JOBS="${PINNPID_JOBS:-$(nproc 2>/dev/null || echo 2)}"

log() { printf '[setup] %s\n' "$*" >&2; }

# --- Debian packages -------------------------------------------------------------------------
# Debian 12 ships SUNDIALS 6.4 / Ipopt 3.11, Debian 13 SUNDIALS 7 / Ipopt 3.14; the code builds
# against both, so the package names are the same on either release.
APT_PACKAGES=(
  g++ cmake ninja-build pkg-config git clang libclang-rt-dev libomp-dev g++-aarch64-linux-gnu qemu-user
  gcc-arm-none-eabi libnewlib-arm-none-eabi libstdc++-arm-none-eabi-newlib
  libeigen3-dev libsundials-dev coinor-libipopt-dev libgtest-dev libbenchmark-dev
  python3 python3-venv python3-dev stress-ng
)

missing_packages() {
  local p
  for p in "${APT_PACKAGES[@]}"; do
    if ! dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed"; then
      printf '%s\n' "$p"
    fi
  done
}

if [[ "${PINNPID_SKIP_APT:-0}" != "1" ]] && command -v dpkg-query >/dev/null; then
  mapfile -t MISSING < <(missing_packages)
  if ((${#MISSING[@]})); then
    log "installing Debian packages: ${MISSING[*]}"
    SUDO=""
    if [[ $(id -u) -ne 0 ]]; then SUDO="sudo"; fi
    export DEBIAN_FRONTEND=noninteractive
    $SUDO apt-get update -qq
    $SUDO apt-get install -y -qq --no-install-recommends "${MISSING[@]}" >/dev/null
  else
    log "Debian packages present"
  fi
fi

# --- Python virtual environment --------------------------------------------------------------
# The venv is built from whichever python3 is first on PATH (it must be the one the pinned
# torch wheel exists for); its packages are reinstalled only when requirements.txt changes.
PYTHON="${PINNPID_PYTHON:-python3}"
if [[ ! -x "$VENV/bin/python" ]]; then
  log "creating virtual environment $VENV"
  "$PYTHON" -m venv "$VENV"
fi
REQ="$ROOT/python/requirements.txt"
STAMP="$VENV/.pinnpid-requirements.sha256"
REQ_HASH="$(sha256sum "$REQ" | cut -d' ' -f1)"
if [[ ! -f "$STAMP" || "$(cat "$STAMP")" != "$REQ_HASH" ]]; then
  log "installing Python packages from python/requirements.txt"
  "$VENV/bin/python" -m pip install --quiet --disable-pip-version-check -r "$REQ" 2>&1 \
    | grep -v "is ignored: it is neither a file nor a directory" >&2 || true
  "$VENV/bin/python" -c "import torch, numpy, pybind11, pytest" \
    || { log "Python packages failed to install"; exit 1; }
  echo "$REQ_HASH" >"$STAMP"
else
  log "Python packages present"
fi

# The package pinnpid (build/python/pinnpid: the compiled core, pinnpid.train, pinnpid.reference)
# becomes importable from .venv/bin/python; nothing else of the tree is on the path.
SITE="$("$VENV/bin/python" -c 'import sysconfig; print(sysconfig.get_paths()["purelib"])')"
printf '%s\n' "$BUILD_DIR/python" >"$SITE/pinnpid-dev.pth"

# --- Configure and build ---------------------------------------------------------------------
PYBIND11_DIR="$("$VENV/bin/python" -m pybind11 --cmakedir)"
if [[ ! -f "$BUILD_DIR/build.ninja" ]]; then
  log "configuring $BUILD_DIR"
  cmake -S "$ROOT" -B "$BUILD_DIR" -G Ninja -DCMAKE_BUILD_TYPE=Release \
    -DPython_EXECUTABLE="$VENV/bin/python" -Dpybind11_DIR="$PYBIND11_DIR" >/dev/null
fi
log "building $BUILD_DIR"
cmake --build "$BUILD_DIR" -j "$JOBS"
