// The last 8 measured durations of one kind of work (an optimiser iteration, the final
// evaluation) for AdaptivePid's time budget, with their median kept up to date: the budget check
// reads it before every iteration, so it is computed once per new sample, not per read.
#pragma once

#include <array>
#include <cstddef>
#include <cstdint>

namespace pinnpid {
namespace detail {

class DurationHistory {
 public:
  // The median of the recorded durations (0 while none is recorded). A median, not a maximum:
  // one preempted iteration must not inflate the estimate, or the budget check would refuse
  // every iteration from then on and the estimate would never be refreshed.
  std::int64_t median() const noexcept { return median_; }

  // Whether most samples were measured since the last shrink(), so that the median lies between
  // two measured durations: only then is a duration's excess over it an interrupt, not an
  // artefact of the shrinking (the interrupt reserve reads only such excesses).
  bool settled() const noexcept { return fresh_ > kSize / 2; }

  void add(std::int64_t duration_ns) noexcept {
    samples_[static_cast<std::size_t>(slot_)] = duration_ns;
    slot_ = (slot_ + 1) % kSize;
    if (fresh_ < kSize) ++fresh_;
    update_median();
  }

  // Every sample times 7/8 (the budget's remedy for a stale estimate).
  void shrink() noexcept {
    for (std::int64_t& value : samples_) value -= value / 8;
    fresh_ = 0;
    update_median();
  }

 private:
  static constexpr int kSize = 8;

  // Zeros are slots not yet filled.
  void update_median() noexcept {
    std::array<std::int64_t, kSize> sorted{};
    int count = 0;
    for (std::int64_t value : samples_) {
      if (value <= 0) continue;
      int i = count++;
      for (; i > 0 && sorted[static_cast<std::size_t>(i - 1)] > value; --i) {
        sorted[static_cast<std::size_t>(i)] = sorted[static_cast<std::size_t>(i - 1)];
      }
      sorted[static_cast<std::size_t>(i)] = value;
    }
    median_ = count == 0 ? 0 : sorted[static_cast<std::size_t>(count / 2)];
  }

  std::array<std::int64_t, kSize> samples_{};
  int slot_ = 0;
  int fresh_ = 0;  // samples added since the last shrink(), at most kSize
  std::int64_t median_ = 0;
};

}  // namespace detail
}  // namespace pinnpid
