// The clock AdaptivePid reads for its time budget: a plain function pointer and a context, so a
// test can inject a fake clock and a firmware can pass its cycle counter, with no virtual call
// and no allocation.
#pragma once

#include <cstdint>

#if !defined(PINNPID_NO_STD_CLOCK)
#include <chrono>
#endif

namespace pinnpid {

struct ClockSource {
  // Monotonic time in nanoseconds; only differences are used.
  std::int64_t (*now_ns)(void* context) noexcept = nullptr;
  void* context = nullptr;

  bool valid() const noexcept { return now_ns != nullptr; }
  std::int64_t now() const noexcept { return now_ns(context); }
};

#if !defined(PINNPID_NO_STD_CLOCK)
inline std::int64_t steady_clock_now_ns(void*) noexcept {
  return std::chrono::duration_cast<std::chrono::nanoseconds>(std::chrono::steady_clock::now().time_since_epoch())
      .count();
}

// std::chrono::steady_clock, the default of AdaptivePidSettings.
inline ClockSource steady_clock_source() noexcept { return ClockSource{&steady_clock_now_ns, nullptr}; }
#else
inline ClockSource steady_clock_source() noexcept { return ClockSource{}; }
#endif

}  // namespace pinnpid
