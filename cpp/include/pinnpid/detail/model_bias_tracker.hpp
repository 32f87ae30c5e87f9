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
// After a jump, w's slow gain would take about 1 / gain updates to learn what the fast average
// had not yet caught up with at the jump (the fast average is part way to the new error when
// the band first sees it). With the running mean, w after a jump is the mean of the samples
// since, counting the fast average as 1 / fast_gain of them: gain 1 / n at the n-th, until
// 1 / n falls to the slow gain (StateEstimatorSettings::model_bias_running_mean).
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
    since_jump_.setZero(n);
    updates_ = 0;
  }

  // One update of `bias` from this step's model error `sample` (its target: w -> sample); a
  // coordinate jumps only where `may_jump` (one bool per coordinate) is set, and `jumped` says
  // where it did. `running_mean`: the running mean after a jump (above).
  template <class Flags>
  void update(State& bias, const State& sample, const State& gain, const State& fast_gain, Scalar jump,
              const Flags& may_jump, bool running_mean, Flags& jumped) noexcept {
    if (updates_ < kMaxUpdates) ++updates_;
    const Scalar count = Scalar(updates_);
    for (int i = 0; i < bias.size(); ++i) {
      jumped(i) = false;
      Scalar bias_gain = gain(i);
      if (since_jump_(i) > Scalar(0)) {
        since_jump_(i) += Scalar(1);
        bias_gain = std::fmax(bias_gain, Scalar(1) / since_jump_(i));
        if (Scalar(1) / since_jump_(i) <= gain(i)) since_jump_(i) = Scalar(0);
      }
      bias(i) += bias_gain * (sample(i) - bias(i));
      if (!(fast_gain(i) > Scalar(0))) continue;
      fast_(i) += fast_gain(i) * (sample(i) - fast_(i));
      const Scalar apart = fast_(i) - bias(i);
      const bool warm = count * gain(i) >= Scalar(1);
      if (warm && apart * apart > jump * jump * spread_(i)) {
        if (may_jump(i)) {
          bias(i) = fast_(i);
          jumped(i) = true;
          if (running_mean) since_jump_(i) = Scalar(1) / fast_gain(i);
        }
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
  State since_jump_;  // samples in w's running mean since its last jump (0: none running)
  int updates_ = 0;
};

}  // namespace pinnpid::detail
