// For the timing tests: what interrupts this machine's clock shows to a running thread. A spin
// loop reads the steady clock for 0.5 s; every gap between two reads longer than 10 us is an
// interrupt, a timer tick or a preemption that landed in it. Printed at the start of each timing
// binary, so that a log shows the interference its bounds were measured under (the budget's
// interrupt reserve is sized by such gaps: docs/cpp-api.md, "Time budget").
#pragma once

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <vector>

namespace pinnpid_test {

inline void print_interrupt_profile() {
  using Clock = std::chrono::steady_clock;
  std::vector<double> gaps_us;
  gaps_us.reserve(100000);
  const Clock::time_point start = Clock::now();
  Clock::time_point previous = start;
  for (;;) {
    const Clock::time_point now = Clock::now();
    const double gap = std::chrono::duration<double, std::micro>(now - previous).count();
    if (gap > 10.0 && gaps_us.size() < gaps_us.capacity()) gaps_us.push_back(gap);
    previous = now;
    if (now - start > std::chrono::milliseconds(500)) break;
  }
  std::sort(gaps_us.begin(), gaps_us.end());
  const auto count_below = [&](double bound) {
    return static_cast<double>(std::lower_bound(gaps_us.begin(), gaps_us.end(), bound) - gaps_us.begin());
  };
  const double seconds = 0.5;
  std::printf("interrupts seen by a spin loop in %.1f s: %.0f per second longer than 10 us", seconds,
              static_cast<double>(gaps_us.size()) / seconds);
  if (!gaps_us.empty()) {
    std::printf(" (median %.1f us, p99 %.1f us, max %.1f us; %.0f per second longer than 50 us, %.0f longer than 100 us)",
                gaps_us[gaps_us.size() / 2], gaps_us[gaps_us.size() * 99 / 100], gaps_us.back(),
                (static_cast<double>(gaps_us.size()) - count_below(50.0)) / seconds,
                (static_cast<double>(gaps_us.size()) - count_below(100.0)) / seconds);
  }
  std::printf("\n");
}

}  // namespace pinnpid_test
