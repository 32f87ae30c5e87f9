// Built with -fno-exceptions -fno-rtti, like firmware: the generated header and the core it
// includes must compile and run without exceptions, file I/O or heap. Exit status 0 iff the
// header's model passes its test vector.
#include <cstdio>

#include "manipulator_float.hpp"

static_assert(!PINNPID_HAS_SETUP_API, "this target must build the exception-free core");

namespace {
manipulator_float::Net net;             // static storage, as on an MCU
manipulator_float::Net::Workspace workspace;
}  // namespace

int main() {
  if (!manipulator_float::load(net)) {
    std::puts("load failed");
    return 1;
  }
  const double error = manipulator_float::test_vector_max_error(net, workspace);
  std::printf("float model without exceptions: test vector max error %.3e (tolerance %.1e)\n", error,
              pinnpid::test_vector_tolerance<float>());
  return manipulator_float::passes_test_vector(net, workspace) ? 0 : 1;
}
