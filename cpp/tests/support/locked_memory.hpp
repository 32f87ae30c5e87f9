// For the timing tests: memory locked where the process may (root or CAP_IPC_LOCK), so that page
// faults do not land in the measurement, and the machine's interrupt profile printed first.
// Include in one translation unit of a timing test binary.
// Not SCHED_FIFO: a busy real-time task here is throttled by the kernel's RT bandwidth limit
// (sched_rt_runtime_us), measured as 50-60 ms stalls once a second.
#pragma once

#include <gtest/gtest.h>
#include <sys/mman.h>

#include <cstdio>

#include "support/interrupt_profile.hpp"

namespace pinnpid_test {

class LockedMemoryEnvironment : public ::testing::Environment {
 public:
  void SetUp() override {
    const bool locked = mlockall(MCL_CURRENT | MCL_FUTURE) == 0;
    std::printf("timing tests run with memory %s\n", locked ? "locked" : "not locked");
    print_interrupt_profile();
  }
};

inline const ::testing::Environment* const locked_memory_environment =
    ::testing::AddGlobalTestEnvironment(new LockedMemoryEnvironment);

}  // namespace pinnpid_test
