// PinnModel: a loaded PINN with the metadata of its weight file (control interval, training
// boxes), and the controller settings that follow from it. Setup time only: needs exceptions
// and (for load_pinn_model) file I/O.
#pragma once

#include "pinnpid/adaptive_pid_settings.hpp"
#include "pinnpid/detail/model_sizes.hpp"
#include "pinnpid/mlp_common.hpp"
#include "pinnpid/plants/box.hpp"

#if PINNPID_HAS_SETUP_API
#include <stdexcept>
#include <string>

#include "pinnpid/mlp_weights.hpp"
#include "pinnpid/weight_file.hpp"

namespace pinnpid {

template <class Net>
struct PinnModel {
  using Scalar = typename Net::Scalar;
  using Sizes = detail::ModelSizes<Net>;
  // Eigen::Dynamic for a runtime-sized Net (CapacityMlp): then state_size() and input_size().
  static constexpr int kStateSize = Sizes::N;
  static constexpr int kInputSize = Sizes::M;
  using Settings = AdaptivePidSettings<Scalar, kStateSize, kInputSize, Sizes::kMaxN, Sizes::kMaxM>;

  Net net;
  std::string plant;
  double dt = 0.0;
  double t_max = 0.0;
  Box<Scalar, kStateSize, Sizes::kMaxN> state_box;
  Box<Scalar, kInputSize, Sizes::kMaxM> input_box;

  int state_size() const noexcept { return Sizes::states(net); }
  int input_size() const noexcept { return Sizes::inputs(net); }

  // The weights as Net (size check, test vector) plus metadata. The file must carry both
  // training boxes: a controller needs them to know where the model can be trusted.
  static PinnModel from_weights(const MlpWeights& weights) {
    PinnModel model;
    model.net = Net::from_weights(weights);
    const int n = model.state_size(), m = model.input_size();
    if (static_cast<int>(weights.state_lower.size()) != n || static_cast<int>(weights.input_lower.size()) != m) {
      throw WeightFileError(WeightFileErrorCode::kSizeMismatch,
                            "a controller model needs its state box (" + std::to_string(n) +
                                " entries) and input box (" + std::to_string(m) + " entries); the file has " +
                                std::to_string(weights.state_lower.size()) + " and " +
                                std::to_string(weights.input_lower.size()));
    }
    if (!(weights.dt > 0.0)) {
      throw WeightFileError(WeightFileErrorCode::kMalformed, "a controller model needs dt > 0");
    }
    model.plant = weights.plant;
    model.dt = weights.dt;
    model.t_max = weights.t_max;
    model.state_box.lower.resize(n);
    model.state_box.upper.resize(n);
    model.input_box.lower.resize(m);
    model.input_box.upper.resize(m);
    for (int i = 0; i < n; ++i) {
      model.state_box.lower(i) = static_cast<Scalar>(weights.state_lower[static_cast<std::size_t>(i)]);
      model.state_box.upper(i) = static_cast<Scalar>(weights.state_upper[static_cast<std::size_t>(i)]);
    }
    for (int i = 0; i < m; ++i) {
      model.input_box.lower(i) = static_cast<Scalar>(weights.input_lower[static_cast<std::size_t>(i)]);
      model.input_box.upper(i) = static_cast<Scalar>(weights.input_upper[static_cast<std::size_t>(i)]);
    }
    return model;
  }

  // Settings defaults tied to the model: dt, the state domain and the input box. The gain box
  // (and everything else scenario-specific) is left to the caller.
  Settings default_settings() const {
    Settings settings(state_size(), input_size());
    settings.dt = static_cast<Scalar>(dt);
    settings.state_domain = state_box;
    settings.input_box = input_box;
    return settings;
  }

  // Throws std::invalid_argument naming the problem where `settings` ask the model for what it
  // was not trained on: an interval beyond its time range t_max, or an input box reaching past
  // its training input box (the optimiser would search where the model extrapolates).
  void check_fits(const Settings& settings) const {
    const double settings_dt = static_cast<double>(settings.dt);
    if (t_max > 0.0 && settings_dt > t_max * (1.0 + 1e-12)) {
      throw std::invalid_argument("settings dt " + std::to_string(settings_dt) + " s exceeds the time range of model '" +
                                  plant + "' (t_max " + std::to_string(t_max) + " s)");
    }
    if (settings.input_box.size() != input_size()) return;  // the controller refuses the size itself
    for (int i = 0; i < input_size(); ++i) {
      if (settings.input_box.lower(i) < input_box.lower(i) || settings.input_box.upper(i) > input_box.upper(i)) {
        throw std::invalid_argument(
            "settings input_box of input " + std::to_string(i) + " [" + std::to_string(double(settings.input_box.lower(i))) +
            ", " + std::to_string(double(settings.input_box.upper(i))) + "] reaches past the training box of model '" +
            plant + "' [" + std::to_string(double(input_box.lower(i))) + ", " + std::to_string(double(input_box.upper(i))) +
            "]");
      }
    }
  }
};

#if !defined(PINNPID_NO_FILE_IO)
template <class Net>
PinnModel<Net> load_pinn_model(const std::string& path) {
  const MlpWeights weights = read_weight_file(path);
  return detail::with_path(path, [&] { return PinnModel<Net>::from_weights(weights); });
}
#endif

}  // namespace pinnpid

#endif  // PINNPID_HAS_SETUP_API
