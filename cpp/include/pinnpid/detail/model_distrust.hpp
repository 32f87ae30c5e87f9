// Whether AdaptivePid's state estimator distrusts its model (StateEstimatorSettings::
// model_distrust_share): an exponential average of the steps the measurement monitor flags,
// over about `steps` steps, with a hysteresis, in above `share` and out below half of it, so
// that a share near the threshold does not switch the estimate every step. No history kept:
// allocation-free and noexcept, the controller's per-step state.
#pragma once

namespace pinnpid::detail {

template <typename Scalar>
class ModelDistrust {
 public:
  void reset() noexcept {
    share_ = Scalar(0);
    distrusted_ = false;
  }

  // One step's flag; distrusted() then says whether the model is distrusted from this step on.
  void update(bool flagged, Scalar share, int steps) noexcept {
    share_ += (Scalar(flagged ? 1 : 0) - share_) / Scalar(steps);
    if (share_ > share) {
      distrusted_ = true;
    } else if (share_ < Scalar(0.5) * share) {
      distrusted_ = false;
    }
  }

  bool distrusted() const noexcept { return distrusted_; }

 private:
  Scalar share_ = Scalar(0);
  bool distrusted_ = false;
};

}  // namespace pinnpid::detail
