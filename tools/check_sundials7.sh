#!/usr/bin/env bash
# Builds the CVODE simulator and its GoogleTest suites against Debian 13's SUNDIALS 7 on a
# Debian 12 machine (which has SUNDIALS 6) and runs them. The trixie packages are downloaded
# into a scratch folder and unpacked there; nothing is installed. Not part of the ctest suite:
# it needs the network and takes about a minute.
#
#   tools/check_sundials7.sh [SCRATCH_DIR]     (default /tmp/pinnpid-sundials7)
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
WORK="${1:-/tmp/pinnpid-sundials7}"
mkdir -p "$WORK"/{lists,cache,etc,debs,root,obj}
cat >"$WORK/etc/sources.list" <<'EOF'
deb [signed-by=/usr/share/keyrings/debian-archive-keyring.gpg] http://deb.debian.org/debian trixie main
EOF
APT=(-o "Dir::Etc::sourcelist=$WORK/etc/sources.list" -o "Dir::Etc::sourceparts=-"
     -o "Dir::State::Lists=$WORK/lists" -o "Dir::Cache=$WORK/cache" -o "Debug::NoLocking=1")
apt-get "${APT[@]}" update -qq
(cd "$WORK/debs" && apt-get "${APT[@]}" download -qq libsundials-dev libsundials-core7 \
  libsundials-cvode7 libsundials-nvecserial7 libsundials-sunlinsol5 libsundials-sunmatrix5)
for deb in "$WORK"/debs/*.deb; do dpkg -x "$deb" "$WORK/root"; done
grep -h "define SUNDIALS_VERSION " "$WORK/root/usr/include/sundials/sundials_config.h"

INC="$WORK/root/usr/include"
LIB="$WORK/root/usr/lib/x86_64-linux-gnu"
MPI_INC=/usr/lib/x86_64-linux-gnu/openmpi/include   # trixie's SUNDIALS is an MPI build
FLAGS=(-std=c++17 -O2 -Wall -Wextra -Werror -Wshadow -DEIGEN_MAX_ALIGN_BYTES=32
       "-DPINNPID_SOURCE_DIR=\"$ROOT\"" "-DPINNPID_SHARED_DIR=\"$ROOT/../shared\"" "-DPINNPID_BINARY_DIR=\"$WORK\""
       -isystem "$INC" -isystem "$MPI_INC" -isystem /usr/include/eigen3
       -I"$ROOT/cpp/include" -I"$ROOT/cpp/src/sim" -I"$ROOT/cpp/tests")
g++ "${FLAGS[@]}" -c "$ROOT/cpp/src/sim/zoh_simulator.cpp" -o "$WORK/obj/zoh_simulator.o"
TESTS=(msd_simulation_test manipulator_simulation_test simulator_errors_test)
for t in "${TESTS[@]}"; do
  g++ "${FLAGS[@]}" -Wno-error -c "$ROOT/cpp/tests/plants/$t.cpp" -o "$WORK/obj/$t.o"
done
g++ -o "$WORK/simulator_tests_sundials7" "$WORK"/obj/*.o \
  "$LIB/libsundials_cvode.a" "$LIB/libsundials_sunlinsoldense.a" "$LIB/libsundials_sunmatrixdense.a" \
  "$LIB/libsundials_nvecserial.a" "$LIB/libsundials_core.a" -lgtest_main -lgtest -lmpi_cxx -lmpi -lpthread
"$WORK/simulator_tests_sundials7"
