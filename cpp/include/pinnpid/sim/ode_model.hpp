// The runtime interface the CVODE simulator integrates, and adapters from the plant classes.
//
// A model is a (possibly hybrid) ODE xdot = f_mode(x, u) with u held constant (ZOH). A smooth
// plant has one mode and no switching functions. A hybrid plant (the manipulator's joint-2
// stick/slip friction) has several smooth modes; the simulator locates the zeros of the current
// mode's switching functions with CVODE's root finding and asks the model for the next mode.
// Everything is double precision at this interface (CVODE's type); the adapters convert when a
// plant is instantiated with another Scalar.
#pragma once

#include <Eigen/Core>

#include <memory>
#include <string>
#include <type_traits>
#include <utility>

namespace pinnpid {

class OdeModel {
 public:
  using ConstVectorRef = Eigen::Ref<const Eigen::VectorXd>;
  using VectorRef = Eigen::Ref<Eigen::VectorXd>;
  using MatrixRef = Eigen::Ref<Eigen::MatrixXd>;
  using ConstIndexVectorRef = Eigen::Ref<const Eigen::VectorXi>;
  using IndexVectorRef = Eigen::Ref<Eigen::VectorXi>;

  virtual ~OdeModel() = default;

  virtual std::string name() const = 0;
  virtual int state_size() const = 0;
  virtual int input_size() const = 0;

  // dx/dt in `mode`. A non-finite result makes CVODE retry with a smaller step and, if that
  // keeps failing, the simulation fails with an error.
  virtual void rhs(int mode, const ConstVectorRef& x, const ConstVectorRef& u,
                   VectorRef xdot) const = 0;
  // d rhs / dx in `mode` (state_size x state_size, column-major storage of the caller).
  virtual void state_jacobian(int mode, const ConstVectorRef& x, const ConstVectorRef& u,
                              MatrixRef dfdx) const = 0;

  // ---- hybrid structure; the defaults describe a smooth model (one mode, no roots)
  virtual int mode_count() const { return 1; }
  virtual std::string mode_name(int mode) const {
    return mode_count() == 1 ? std::string("smooth") : "mode " + std::to_string(mode);
  }
  // The number of switching functions every mode reports (unused ones must stay nonzero).
  virtual int switching_function_count() const { return 0; }
  // The mode to start an interval in, from the state and the held input.
  virtual int initial_mode(const ConstVectorRef& /*x*/, const ConstVectorRef& /*u*/) const {
    return 0;
  }
  virtual void switching_functions(int /*mode*/, const ConstVectorRef& /*x*/,
                                   const ConstVectorRef& /*u*/, VectorRef /*values*/) const {}
  // Per switching function: +1 reports only upward zero crossings, -1 only downward, 0 both.
  virtual void switching_directions(int /*mode*/, IndexVectorRef directions) const {
    directions.setZero();
  }
  // Called when the switching functions flagged nonzero in `fired` reached zero at state x;
  // returns the next mode and may project x onto the switching surface.
  virtual int mode_after_switch(int mode, const ConstIndexVectorRef& /*fired*/,
                                const ConstVectorRef& /*u*/, VectorRef /*x*/) const {
    return mode;
  }
};

namespace detail {

template <class Plant, class = void>
struct is_plant : std::false_type {};
template <class Plant>
struct is_plant<Plant, std::void_t<decltype(Plant::kStateSize), decltype(Plant::kInputSize),
                                   typename Plant::State, typename Plant::Input,
                                   decltype(std::declval<const Plant&>().f(
                                       std::declval<const typename Plant::State&>(),
                                       std::declval<const typename Plant::Input&>())),
                                   decltype(std::declval<const Plant&>().dfdx(
                                       std::declval<const typename Plant::State&>(),
                                       std::declval<const typename Plant::Input&>()))>>
    : std::true_type {};

// A hybrid plant describes its modes with kModeCount, kMaxSwitchingFunctions, mode_name,
// initial_mode, f_in_mode, dfdx_in_mode, switching_functions, switching_directions and
// mode_after_switch (see TwoLinkManipulator).
template <class Plant, class = void>
struct is_hybrid_plant : std::false_type {};
template <class Plant>
struct is_hybrid_plant<Plant,
                       std::void_t<decltype(Plant::kModeCount), decltype(Plant::kMaxSwitchingFunctions)>>
    : std::true_type {};

// Entry-by-entry copy of a small fixed-size result into a runtime-sized Ref. (A plain
// assignment makes Eigen emit a vectorised path for the runtime size, over which GCC 12's
// -Warray-bounds misfires for 2-entry sources.)
template <class Destination, class Source>
void copy_entries(Destination&& destination, const Source& source) noexcept {
  for (Eigen::Index column = 0; column < source.cols(); ++column) {
    for (Eigen::Index row = 0; row < source.rows(); ++row) {
      destination(row, column) = static_cast<typename std::decay_t<Destination>::Scalar>(
          source(row, column));
    }
  }
}

}  // namespace detail

template <class Plant>
inline constexpr bool is_plant_v = detail::is_plant<Plant>::value;
template <class Plant>
inline constexpr bool is_hybrid_plant_v = detail::is_hybrid_plant<Plant>::value;

// Wraps a plant class (MassSpringDamper, TwoLinkManipulator, or any class with the same API)
// as an OdeModel. Smooth plants get one mode and no switching functions; hybrid plants expose
// their modes.
template <class Plant>
class PlantOdeModel final : public OdeModel {
 public:
  static_assert(is_plant_v<Plant>, "PlantOdeModel needs kStateSize, kInputSize, f and dfdx");
  using Scalar = typename Plant::Scalar;
  using State = typename Plant::State;
  using Input = typename Plant::Input;
  static constexpr int kStateSize = Plant::kStateSize;
  static constexpr int kInputSize = Plant::kInputSize;

  explicit PlantOdeModel(Plant plant) : plant_(std::move(plant)) {}

  const Plant& plant() const noexcept { return plant_; }

  std::string name() const override { return Plant::name(); }
  int state_size() const override { return kStateSize; }
  int input_size() const override { return kInputSize; }

  void rhs(int mode, const ConstVectorRef& x, const ConstVectorRef& u,
           VectorRef xdot) const override {
    const State state = x.template cast<Scalar>();
    const Input input = u.template cast<Scalar>();
    if constexpr (is_hybrid_plant_v<Plant>) {
      detail::copy_entries(xdot, plant_.f_in_mode(state, input, mode));
    } else {
      static_cast<void>(mode);
      detail::copy_entries(xdot, plant_.f(state, input));
    }
  }

  void state_jacobian(int mode, const ConstVectorRef& x, const ConstVectorRef& u,
                      MatrixRef dfdx) const override {
    const State state = x.template cast<Scalar>();
    const Input input = u.template cast<Scalar>();
    if constexpr (is_hybrid_plant_v<Plant>) {
      detail::copy_entries(dfdx, plant_.dfdx_in_mode(state, input, mode));
    } else {
      static_cast<void>(mode);
      detail::copy_entries(dfdx, plant_.dfdx(state, input));
    }
  }

  int mode_count() const override {
    if constexpr (is_hybrid_plant_v<Plant>) {
      return Plant::kModeCount;
    } else {
      return 1;
    }
  }

  std::string mode_name(int mode) const override {
    if constexpr (is_hybrid_plant_v<Plant>) {
      return Plant::mode_name(mode);
    } else {
      return OdeModel::mode_name(mode);
    }
  }

  int switching_function_count() const override {
    if constexpr (is_hybrid_plant_v<Plant>) {
      return Plant::kMaxSwitchingFunctions;
    } else {
      return 0;
    }
  }

  int initial_mode(const ConstVectorRef& x, const ConstVectorRef& u) const override {
    if constexpr (is_hybrid_plant_v<Plant>) {
      return plant_.initial_mode(x.template cast<Scalar>(), u.template cast<Scalar>());
    } else {
      return OdeModel::initial_mode(x, u);
    }
  }

  void switching_functions(int mode, const ConstVectorRef& x, const ConstVectorRef& u,
                           VectorRef values) const override {
    if constexpr (is_hybrid_plant_v<Plant>) {
      detail::copy_entries(values, plant_.switching_functions(x.template cast<Scalar>(),
                                                              u.template cast<Scalar>(), mode));
    } else {
      OdeModel::switching_functions(mode, x, u, values);
    }
  }

  void switching_directions(int mode, IndexVectorRef directions) const override {
    if constexpr (is_hybrid_plant_v<Plant>) {
      detail::copy_entries(directions, Plant::switching_directions(mode));
    } else {
      OdeModel::switching_directions(mode, directions);
    }
  }

  int mode_after_switch(int mode, const ConstIndexVectorRef& fired, const ConstVectorRef& u,
                        VectorRef x) const override {
    if constexpr (is_hybrid_plant_v<Plant>) {
      State state = x.template cast<Scalar>();
      const typename Plant::SwitchingDirections fired_fixed = fired;
      const int next = plant_.mode_after_switch(mode, fired_fixed, state,
                                                u.template cast<Scalar>());
      detail::copy_entries(x, state);
      return next;
    } else {
      return OdeModel::mode_after_switch(mode, fired, u, x);
    }
  }

 private:
  Plant plant_;
};

template <class Plant>
std::shared_ptr<const OdeModel> make_ode_model(const Plant& plant) {
  return std::make_shared<const PlantOdeModel<Plant>>(plant);
}

}  // namespace pinnpid
