// The model bias w of AdaptivePid's state estimator, with an optional change detector
// (StateEstimatorSettings::model_bias_fast_gain): a slow average that also follows a step.
//
// A constant gain trades two things that a plant needs at once: a small gain averages the
// sensor noise out of w (which the rollout adds up over its horizon), a large one follows a
// load or an inflow that appears during operation. So w keeps its slow gain and a second,
// fast average w_f of the same error runs beside it; while they agree within `jump` times the
// spread of w_f - w (its running mean square) w stays the slow average, and when they do not, a
// change has happened and w takes w_f's value. The spread is the mean of (w_f - w)^2 over the
// updates so far, then an average at the slow gain, and is not updated while the two are apart
// (a change must not widen the band that detects it); no jump during the first 1 / gain
// updates, while the spread is still an average of a few samples.
//
// What the band cannot tell apart: a real change from a persistent error that moves with the
// operating point (the model's prediction from noisy measurements through a nonlinear term,
// such as the dc-motor's friction, is biased by an amount that depends on the speed); it
// follows both. So the caller can gate each coordinate's jump (`may_jump`: AdaptivePid passes
// the measurement monitor's flags, StateEstimatorSettings::model_bias_jump_needs_flag).
// Measured in docs/results.md ("The model bias's change detector").
//
// Allocation-free and noexcept: the controller's per-step state, as the other estimator state.
#pragma once

#include <cmath>

namespace pinnpid::detail {

template <class State>
class ModelBiasTracker {
 public:
  using Scalar = typename State::Scalar;

  void reset(int n) noexcept {
    fast_.setZero(n);
    spread_.setZero(n);
    updates_ = 0;
  }

  // One update of `bias` from this step's model error `sample` (its target: w -> sample); a
  // coordinate jumps only where `may_jump` (one bool per coordinate) is set.
  template <class Flags>
  void update(State& bias, const State& sample, const State& gain, const State& fast_gain, Scalar jump,
              const Flags& may_jump) noexcept {
    if (updates_ < kMaxUpdates) ++updates_;
    const Scalar count = Scalar(updates_);
    for (int i = 0; i < bias.size(); ++i) {
      bias(i) += gain(i) * (sample(i) - bias(i));
      if (!(fast_gain(i) > Scalar(0))) continue;
      fast_(i) += fast_gain(i) * (sample(i) - fast_(i));
      const Scalar apart = fast_(i) - bias(i);
      const bool warm = count * gain(i) >= Scalar(1);
      if (warm && apart * apart > jump * jump * spread_(i)) {
        if (may_jump(i)) bias(i) = fast_(i);
      } else {
        const Scalar rate = std::fmax(gain(i), Scalar(1) / count);
        spread_(i) += rate * (apart * apart - spread_(i));
      }
    }
  }

 private:
  static constexpr int kMaxUpdates = 1 << 30;
  State fast_;
  State spread_;
  int updates_ = 0;
};

}  // namespace pinnpid::detail
