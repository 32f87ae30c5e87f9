// Real-time setup of the calling thread for a control loop on Linux, and a periodic wake-up.
//
// A step that keeps its budget in CPU time can still miss it in wall time when the scheduler
// gives its core to another process (README, Reliability: what that costs on a busy machine,
// with and without this, and the command that measures it). enter_realtime() does what a
// control loop needs:
//   - SCHED_FIFO at `priority`: no ordinary (CFS) process preempts the loop;
//   - affinity to one CPU: no migration, the caches stay warm;
//   - mlockall(MCL_CURRENT | MCL_FUTURE): no page fault on a page that was swapped or never
//     touched;
//   - a pre-faulted stack of `stack_prefault_bytes`, so the first deep call does not fault.
// Each is refused with a message naming what failed and what it needs (root, CAP_SYS_NICE and
// RLIMIT_RTPRIO for SCHED_FIFO; CAP_IPC_LOCK or RLIMIT_MEMLOCK for mlockall): a loop that asked
// for real time must not run silently without it.
//
// A SCHED_FIFO thread that never sleeps is throttled by the kernel's RT bandwidth limit
// (/proc/sys/kernel/sched_rt_runtime_us, by default 950 ms of every second: a 50 ms stall once
// a second). A control loop sleeps between steps: PeriodicWake sleeps to absolute deadlines
// (clock_nanosleep, TIMER_ABSTIME, CLOCK_MONOTONIC), so the period does not drift with the work.
//
// Setup time (enter_realtime) may allocate; PeriodicWake::wait() is noexcept and allocates
// nothing.
#pragma once

#if defined(__linux__)

#include <errno.h>
#include <pthread.h>
#include <sched.h>
#include <sys/mman.h>
#include <time.h>

#include <cstddef>
#include <cstdint>
#include <cstring>
#include <string>

namespace pinnpid {

struct RealtimeSettings {
  // SCHED_FIFO priority, 1..99 (sched_get_priority_max); 0 leaves the scheduling policy alone.
  int priority = 80;
  // The CPU to pin the thread to; -1 leaves the affinity alone.
  int cpu = -1;
  // mlockall(MCL_CURRENT | MCL_FUTURE).
  bool lock_memory = true;
  // Stack touched once at setup (it must be below the thread's stack size, 8 MiB by default).
  std::size_t stack_prefault_bytes = 256 * 1024;
};

namespace detail {

// Touches `bytes` of stack below the caller's frame, so those pages are mapped (and, after
// mlockall, locked) before the loop runs. noinline: the block must be a frame of its own.
__attribute__((noinline)) inline void prefault_stack(std::size_t bytes) noexcept {
  volatile unsigned char* block = static_cast<volatile unsigned char*>(__builtin_alloca(bytes));
  for (std::size_t i = 0; i < bytes; i += 4096) block[i] = 0;
  block[bytes - 1] = 0;
}

inline std::string errno_text(int error) { return std::strerror(error); }

}  // namespace detail

// Puts the calling thread into real-time mode. Returns an empty string on success, otherwise
// what failed and why; a failed step leaves the ones before it in place.
inline std::string enter_realtime(const RealtimeSettings& settings) {
  if (settings.cpu >= 0) {
    if (settings.cpu >= CPU_SETSIZE) return "CPU " + std::to_string(settings.cpu) + " is beyond CPU_SETSIZE";
    cpu_set_t set;
    CPU_ZERO(&set);
    CPU_SET(settings.cpu, &set);
    const int error = pthread_setaffinity_np(pthread_self(), sizeof(set), &set);
    if (error != 0) {
      return "cannot pin the thread to CPU " + std::to_string(settings.cpu) + ": " + detail::errno_text(error) +
             " (is it online and in this process's cpuset?)";
    }
  }
  if (settings.lock_memory && mlockall(MCL_CURRENT | MCL_FUTURE) != 0) {
    return "cannot lock memory (mlockall): " + detail::errno_text(errno) +
           " (needs root, CAP_IPC_LOCK or a large enough RLIMIT_MEMLOCK: ulimit -l)";
  }
  if (settings.stack_prefault_bytes > 0) detail::prefault_stack(settings.stack_prefault_bytes);
  if (settings.priority != 0) {
    const int lowest = sched_get_priority_min(SCHED_FIFO), highest = sched_get_priority_max(SCHED_FIFO);
    if (settings.priority < lowest || settings.priority > highest) {
      return "SCHED_FIFO priority " + std::to_string(settings.priority) + " is outside " + std::to_string(lowest) +
             ".." + std::to_string(highest);
    }
    sched_param parameter{};
    parameter.sched_priority = settings.priority;
    const int error = pthread_setschedparam(pthread_self(), SCHED_FIFO, &parameter);
    if (error != 0) {
      return "cannot set SCHED_FIFO priority " + std::to_string(settings.priority) + ": " + detail::errno_text(error) +
             " (needs root or CAP_SYS_NICE and an RLIMIT_RTPRIO of at least the priority: ulimit -r)";
    }
  }
  return {};
}

// Wakes the caller at start + k * period (CLOCK_MONOTONIC). wait() returns the number of whole
// periods that had already passed when it was called (0 when the loop kept up); a late loop
// resumes on the next future boundary instead of running a burst of catch-up steps.
class PeriodicWake {
 public:
  explicit PeriodicWake(std::int64_t period_ns) noexcept : period_ns_(period_ns > 0 ? period_ns : 1) {
    clock_gettime(CLOCK_MONOTONIC, &next_);
  }

  std::int64_t wait() noexcept {
    advance(period_ns_);
    timespec now{};
    clock_gettime(CLOCK_MONOTONIC, &now);
    const std::int64_t late = nanoseconds(now) - nanoseconds(next_);
    std::int64_t missed = 0;
    if (late > 0) {
      missed = late / period_ns_ + 1;
      advance(missed * period_ns_);
    }
    while (clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &next_, nullptr) == EINTR) {
    }
    return missed;
  }

 private:
  static std::int64_t nanoseconds(const timespec& t) noexcept {
    return static_cast<std::int64_t>(t.tv_sec) * 1000000000 + t.tv_nsec;
  }
  void advance(std::int64_t ns) noexcept {
    const std::int64_t total = nanoseconds(next_) + ns;
    next_.tv_sec = static_cast<time_t>(total / 1000000000);
    next_.tv_nsec = static_cast<long>(total % 1000000000);
  }

  std::int64_t period_ns_;
  timespec next_{};
};

}  // namespace pinnpid

#endif  // __linux__
