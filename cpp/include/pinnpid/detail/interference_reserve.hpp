// The interrupt reserve of AdaptivePid's time budget: how much longer than its median a
// measured duration has recently been (an interrupt or timer tick landing in it). A
// multiplicative margin cannot cover such an additive delay when an iteration is short beside
// it: on the 2-core test machine (a KVM guest) a tick costs 20-80 us about 460 times a second,
// against 7-10 us for an MSD iteration (docs/cpp-api.md, "Time budget").
//
// The reserve is the second-largest recent excess, not the largest: a delay that repeats (the
// ticks) sets it, one that happens once (a preemption of several ms) does not, so one stall
// cannot starve the optimiser in later steps. Both are forgotten linearly, by 1/1024 of the
// measured time: a reserve R spans 1024 R of it (100 ms for a 100 us tick, some 50 ticks here),
// so that it holds the large ticks, not only the last one.
#pragma once

#include <cstdint>

namespace pinnpid {
namespace detail {

class InterferenceReserve {
 public:
  std::int64_t reserve() const noexcept { return second_; }

  // A duration `value` measured against the median of its kind (0 where none is trusted: the
  // duration is then only forgotten against).
  void record(std::int64_t value, std::int64_t median) noexcept {
    forget(value / 1024);
    if (median <= 0) return;
    const std::int64_t excess = value - median;
    if (excess > largest_) {
      second_ = largest_;
      largest_ = excess;
    } else if (excess > second_) {
      second_ = excess;
    }
  }

  // Both excesses times 7/8 (with the duration estimates, the budget's remedy for a stale one).
  void shrink() noexcept {
    largest_ -= largest_ / 8;
    second_ -= second_ / 8;
  }

  void clear() noexcept { largest_ = second_ = 0; }

 private:
  void forget(std::int64_t amount) noexcept {
    largest_ = largest_ > amount ? largest_ - amount : 0;
    second_ = second_ > amount ? second_ - amount : 0;
  }

  std::int64_t largest_ = 0;
  std::int64_t second_ = 0;
};

}  // namespace detail
}  // namespace pinnpid
