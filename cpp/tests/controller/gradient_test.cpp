// The adjoint gradient of the horizon cost against central finite differences of the same cost
// (double, relative error <= 1e-6 in the max norm) on the committed models: both gain schedules
// and the one-step-ahead variant, both quadratures, with and without active saturation, with
// the barrier on; and with the terms beyond the paper (input rate, gain regulariser towards
// the initial gains, smoothness across the gain schedule, a non-zero previous input).
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <random>
#include <string>
#include <vector>

#include "controller_test_support.hpp"

namespace {

using pinnpid::GainSchedule;
using pinnpid::InputSaturation;
using pinnpid::Quadrature;

// A smooth constraint for the manipulator tests: sum of squared gains below 40.
struct GainEnergyConstraint {
  static constexpr bool kActive = true;
  template <typename Scalar>
  Scalar value(const Scalar* gains, int count) const noexcept {
    Scalar sum = 0;
    for (int i = 0; i < count; ++i) sum += gains[i] * gains[i];
    return Scalar(40) - sum;
  }
  template <typename Scalar>
  Scalar value_and_gradient(const Scalar* gains, int count, Scalar* gradient) const noexcept {
    for (int i = 0; i < count; ++i) gradient[i] = -Scalar(2) * gains[i];
    return value(gains, count);
  }
};

struct Case {
  GainSchedule schedule;
  Quadrature quadrature;
  InputSaturation saturation;
  bool saturating;  // choose errors and gains that drive the input into saturation
  std::string name;
  bool extra_terms = false;  // input rate, regulariser centre, gain smoothness (set_extra_terms)
};

std::vector<Case> cases() {
  std::vector<Case> all;
  for (GainSchedule schedule : {GainSchedule::kHeld, GainSchedule::kPerStep, GainSchedule::kOneStepAhead}) {
    for (Quadrature quadrature : {Quadrature::kTrapezoid, Quadrature::kSimpson}) {
      const std::string base = std::string(schedule == GainSchedule::kHeld      ? "Held"
                                           : schedule == GainSchedule::kPerStep ? "PerStep"
                                                                                : "OneStepAhead") +
                               (quadrature == Quadrature::kTrapezoid ? "Trapezoid" : "Simpson");
      all.push_back({schedule, quadrature, InputSaturation::kSmooth, true, base + "SmoothSaturating"});
      all.push_back({schedule, quadrature, InputSaturation::kHard, false, base + "HardUnsaturated"});
      if (quadrature == Quadrature::kTrapezoid) {
        all.push_back({schedule, quadrature, InputSaturation::kSmooth, true, base + "SmoothSaturatingExtraTerms", true});
        all.push_back({schedule, quadrature, InputSaturation::kHard, false, base + "HardUnsaturatedExtraTerms", true});
      }
    }
  }
  return all;
}

// The terms beyond the paper's (P6), with weights large enough to matter in the gradient:
// S (input rate) from a non-zero previous input, Theta centred on the initial gains with a
// scale per gain (the gain box's widths, which differ between Kp, Ki and Kd), the smoothness
// of the per-step schedule, and the pseudo-Huber error penalty (width 0.1: the saturating
// cases' errors far beyond it, the others' within it).
template <class Settings>
void set_extra_terms(Settings& s, double previous_input) {
  s.error_penalty_width.setConstant(0.1);
  s.input_rate_weight.setConstant(1.0);
  s.gain_smoothness_weight = 0.3;
  s.gain_regularization = pinnpid::GainRegularization::kTowardsInitialGains;
  s.gain_regularization_scale = (s.gain_upper - s.gain_lower).cwiseMax(0.1);
  s.initial_input.setConstant(previous_input);
}

// Max-norm relative error of `gradient` against central differences of controller.cost().
template <class Controller, class State, class Reference>
double gradient_error(Controller& controller, const State& x, const Reference& reference,
                      std::vector<double> parameters, double rho, double* largest, double step = 3e-5) {
  const int n = controller.parameter_count();
  std::vector<double> gradient(static_cast<std::size_t>(n));
  controller.cost(x, reference, parameters.data(), gradient.data(), rho);
  double worst = 0.0, scale = 0.0;
  for (int a = 0; a < n; ++a) {
    // Fourth-order central differences: the smooth saturation has third derivatives of order
    // 1/s^2, which a second-order stencil would turn into truncation error above 1e-6.
    const double h = step * std::max(1.0, std::fabs(parameters[static_cast<std::size_t>(a)]));
    const double saved = parameters[static_cast<std::size_t>(a)];
    double f[4];
    const double offsets[4] = {2.0, 1.0, -1.0, -2.0};
    for (int k = 0; k < 4; ++k) {
      parameters[static_cast<std::size_t>(a)] = saved + offsets[k] * h;
      f[k] = controller.cost(x, reference, parameters.data(), nullptr, rho);
    }
    parameters[static_cast<std::size_t>(a)] = saved;
    const double fd = (-f[0] + 8.0 * f[1] - 8.0 * f[2] + f[3]) / (12.0 * h);
    worst = std::max(worst, std::fabs(fd - gradient[static_cast<std::size_t>(a)]));
    scale = std::max(scale, std::fabs(fd));
  }
  *largest = scale;
  return worst / scale;
}

// The gradient check of `controller` at `parameters` (its relative error and the largest
// |dC/dF|) and its cost beside `other`'s at the same gains (a setting in the rollout changes it).
struct CostComparison {
  double error = 0.0, scale = 0.0, with = 0.0, without = 0.0;
};
template <class Controller, class Other, class State, class Reference>
CostComparison compare_costs(Controller& controller, Other& other, const State& x, const Reference& reference,
                             const std::vector<double>& parameters) {
  CostComparison c;
  c.error = gradient_error(controller, x, reference, parameters, 1.0, &c.scale);
  c.with = controller.cost(x, reference, parameters.data());
  c.without = other.cost(x, reference, parameters.data());
  return c;
}

// Whether the last evaluated rollout has an input within 2 % of a bound (saturated).
template <class Controller>
bool rollout_saturates(const Controller& controller, double bound) {
  for (int j = 0; j < controller.horizon(); ++j) {
    if (controller.predicted_input(j).cwiseAbs().maxCoeff() > 0.98 * bound) return true;
  }
  return false;
}

// Gains drawn uniformly from the gain box shrunk by `shrink` around `centre` (per gain).
template <class Controller>
std::vector<double> random_parameters(const Controller& controller, std::mt19937& rng, double shrink,
                                      const std::vector<double>& centre) {
  const auto& s = controller.settings();
  const int p = controller.gain_count();
  std::vector<double> parameters(static_cast<std::size_t>(controller.parameter_count()));
  std::uniform_real_distribution<double> unit(-0.5, 0.5);
  for (std::size_t a = 0; a < parameters.size(); ++a) {
    const int g = static_cast<int>(a) % p;
    const double lo = s.gain_lower(g), hi = s.gain_upper(g);
    parameters[a] = std::clamp(centre[static_cast<std::size_t>(g)] + shrink * (hi - lo) * unit(rng), lo, hi);
  }
  return parameters;
}

class ManipulatorGradient : public ::testing::TestWithParam<Case> {};

TEST_P(ManipulatorGradient, MatchesCentralDifferencesWithBarrier) {
  const Case c = GetParam();
  static const auto model = pinnpid_test::load_manipulator<double>();
  auto settings = pinnpid_test::manipulator_settings(model);
  settings.gain_schedule = c.schedule;
  settings.quadrature = c.quadrature;
  settings.saturation = c.saturation;
  settings.deterministic = true;
  if (c.extra_terms) set_extra_terms(settings, 0.2);
  const GainEnergyConstraint constraint;
  pinnpid::AdaptivePid<pinnpid_test::ManipulatorNet<double>, 20, GainEnergyConstraint> controller(model.net, settings,
                                                                                                  constraint);
  std::mt19937 rng(7);
  for (int trial = 0; trial < 3; ++trial) {
    Eigen::Vector4d x;
    Eigen::Matrix<double, 4, 21> reference = Eigen::Matrix<double, 4, 21>::Zero();
    std::uniform_real_distribution<double> angle(-1.0, 1.0), speed(-0.5, 0.5);
    if (c.saturating) {
      x << -2.0 + 0.3 * angle(rng), 1.5 + 0.3 * angle(rng), speed(rng), speed(rng);
    } else {
      x << 0.02 * angle(rng), 0.02 * angle(rng), 0.02 * speed(rng), 0.02 * speed(rng);
    }
    reference.row(0).setConstant(c.saturating ? 0.0 : 0.01);
    // Saturating: anywhere in the box; unsaturated: near the paper's fixed PID, which keeps a
    // small error small (larger Kd on the difference signal oscillates into saturation).
    const std::vector<double> parameters =
        c.saturating ? random_parameters(controller, rng, 0.8, {1.5, 1.5, 0.0, 0.0, 1.5, 1.5})
                     : random_parameters(controller, rng, 0.02, {2.0, 2.0, 0.3, 0.3, 0.2, 0.2});
    double scale = 0.0;
    const double error = gradient_error(controller, x, reference, parameters, 1.0, &scale);
    controller.cost(x, reference, parameters.data());
    EXPECT_EQ(rollout_saturates(controller, 0.48), c.saturating)
        << "trial " << trial << ", largest |u_0| " << controller.predicted_input(0).cwiseAbs().maxCoeff();
    EXPECT_LE(error, 1e-6) << "trial " << trial << ", gradient max norm " << scale;
    std::printf("[ %s trial %d ] relative gradient error %.2e (max |dC/dF| %.3g)\n", c.name.c_str(), trial, error, scale);
  }
}

INSTANTIATE_TEST_SUITE_P(Cases, ManipulatorGradient, ::testing::ValuesIn(cases()),
                         [](const ::testing::TestParamInfo<Case>& param_info) { return param_info.param.name; });

class MsdGradient : public ::testing::TestWithParam<Case> {};

TEST_P(MsdGradient, MatchesCentralDifferencesWithRouthHurwitzBarrier) {
  const Case c = GetParam();
  static const auto model = pinnpid_test::load_msd<double>();
  auto settings = pinnpid_test::msd_settings(model);
  settings.gain_schedule = c.schedule;
  settings.quadrature = c.quadrature;
  settings.saturation = c.saturation;
  settings.deterministic = true;
  if (c.extra_terms) set_extra_terms(settings, -0.3);
  pinnpid::AdaptivePid<pinnpid_test::MsdNet<double>, 20, pinnpid_test::MsdBarrier> controller(
      model.net, settings, pinnpid_test::MsdBarrier{});
  std::mt19937 rng(11);
  const pinnpid_test::MsdBarrier rh;
  for (int trial = 0; trial < 3; ++trial) {
    std::uniform_real_distribution<double> unit(-1.0, 1.0);
    Eigen::Vector2d x;
    if (c.saturating) {
      x << -1.2 + 0.2 * unit(rng), 0.3 * unit(rng);
    } else {
      x << 0.01 * unit(rng), 0.01 * unit(rng);
    }
    Eigen::Matrix<double, 2, 21> reference = Eigen::Matrix<double, 2, 21>::Zero();
    reference.row(0).setConstant(c.saturating ? 0.5 : 0.0);
    std::vector<double> parameters;
    bool feasible = false;
    while (!feasible) {  // rejection sampling of gains with g(F) > 0.1 for every gain vector
      parameters = random_parameters(controller, rng, c.saturating ? 0.8 : 0.1, {2.5, 2.5, 2.5});
      feasible = true;
      for (std::size_t k = 0; k < parameters.size(); k += 3) feasible = feasible && rh.value(parameters.data() + k, 3) > 0.1;
    }
    double scale = 0.0;
    const double error = gradient_error(controller, x, reference, parameters, 1.0, &scale);
    controller.cost(x, reference, parameters.data());
    EXPECT_EQ(rollout_saturates(controller, 1.0), c.saturating) << "trial " << trial;
    EXPECT_LE(error, 1e-6) << "trial " << trial << ", gradient max norm " << scale;
    std::printf("[ %s trial %d ] relative gradient error %.2e (max |dC/dF| %.3g)\n", c.name.c_str(), trial, error, scale);
  }
}

INSTANTIATE_TEST_SUITE_P(Cases, MsdGradient, ::testing::ValuesIn(cases()),
                         [](const ::testing::TestParamInfo<Case>& param_info) { return param_info.param.name; });

// The estimator's model bias b enters every predicted interval (x_{j+1} = phi + b, the
// Simpson midpoint phi(dT/2) + b/2). It does not depend on the gains, so the adjoint is
// unchanged; this checks that the rollout and the gradient agree with b learnt by two steps.
TEST(ModelBiasGradient, MatchesCentralDifferencesWithALearntBias) {
  static const auto model = pinnpid_test::load_manipulator<double>();
  for (auto quadrature : {pinnpid::Quadrature::kTrapezoid, pinnpid::Quadrature::kSimpson}) {
    auto settings = pinnpid_test::manipulator_settings(model);
    settings.deterministic = true;
    settings.max_iterations = 5;
    settings.quadrature = quadrature;
    settings.innovation_limit = 0.0;
    settings.estimator.enabled = true;
    settings.estimator.model_bias_gain.setConstant(0.5);
    pinnpid::AdaptivePid<pinnpid_test::ManipulatorNet<double>, 20> controller(model.net, settings);
    auto unbiased_settings = settings;
    unbiased_settings.estimator.model_bias_gain.setZero();
    pinnpid::AdaptivePid<pinnpid_test::ManipulatorNet<double>, 20> unbiased(model.net, unbiased_settings);
    const Eigen::Matrix<double, 4, 1> reference(0.01, 0.0, 0.0, 0.0);
    Eigen::Vector4d x(0.02, -0.01, 0.0, 0.0);
    for (auto* c : {&controller, &unbiased}) c->step(x, reference);
    x << 0.05, -0.03, 0.1, -0.05;  // far from what the model predicted: a large innovation
    const auto& r = controller.step(x, reference);
    unbiased.step(x, reference);
    ASSERT_GT(r.model_bias.cwiseAbs().maxCoeff(), 1e-3);
    std::mt19937 rng(11);
    const std::vector<double> parameters = random_parameters(controller, rng, 0.02, {2.0, 2.0, 0.3, 0.3, 0.2, 0.2});
    double scale = 0.0;
    const double error = gradient_error(controller, x, reference, parameters, 1.0, &scale);
    std::printf("[ quadrature %d ] bias (%.3g, %.3g, %.3g, %.3g): relative gradient error %.2e (max |dC/dF| %.3g)\n",
                static_cast<int>(quadrature), r.model_bias(0), r.model_bias(1), r.model_bias(2), r.model_bias(3), error,
                scale);
    EXPECT_LE(error, 1e-6);
    // The bias changes the cost (it is in the rollout), far beyond rounding.
    const double with = controller.cost(x, reference, parameters.data());
    const double without = unbiased.cost(x, reference, parameters.data());
    EXPECT_GT(std::fabs(with - without), 1e-6 * std::fabs(without));
  }
}

// The pseudo-Huber error penalty (on the two angles) is the quadratic one for errors far inside
// its width (to rounding) and grows linearly far outside it: p(e) / e^2 = 2 / (1 + sqrt(1 +
// (e/d)^2)) >= 2 / (2 + |e|/d), so with angle errors below pi the cost of the same rollout is at
// least 2 / (2 + pi/d) of the quadratic one, and below it; halving d lowers it.
TEST(ErrorPenalty, IsQuadraticInsideItsWidthAndLinearFarOutside) {
  static const auto model = pinnpid_test::load_manipulator<double>();
  auto settings = pinnpid_test::manipulator_settings(model);
  settings.deterministic = true;
  settings.regularization_weight = 0.0;  // the error and input terms alone
  const auto cost_with = [&](double width, const Eigen::Vector4d& x) {
    auto s = settings;
    s.error_penalty_width << width, width, 0.0, 0.0;
    pinnpid::AdaptivePid<pinnpid_test::ManipulatorNet<double>, 20> controller(model.net, s);
    const std::vector<double> gains(static_cast<std::size_t>(controller.parameter_count()), 0.5);
    return controller.cost(x, Eigen::Vector4d::Zero(), gains.data());
  };
  const Eigen::Vector4d near(1e-4, -1e-4, 0.0, 0.0), far(-2.0, 1.5, 0.0, 0.0);
  const double quadratic_near = cost_with(0.0, near);
  // 1 - p(e)/e^2 <= (e/d)^2 / 4: below 2.5e-13 for the rollout's |e| < 1 at d = 1e6, near rounding.
  EXPECT_NEAR(cost_with(1e6, near), quadratic_near, 1e-12 * quadratic_near);
  const double quadratic_far = cost_with(0.0, far), wide = cost_with(0.2, far), narrow = cost_with(0.1, far);
  std::printf("cost from [-2, 1.5]: quadratic %.6g, width 0.2 %.6g, width 0.1 %.6g\n", quadratic_far, wide, narrow);
  EXPECT_LT(wide, quadratic_far);
  EXPECT_LT(narrow, 0.8 * wide);
  EXPECT_GT(narrow, 2.0 / (2.0 + 3.1416 / 0.1) * quadratic_far);
  auto bad = settings;
  bad.error_penalty_width(0) = -1.0;
  EXPECT_THROW((pinnpid::AdaptivePid<pinnpid_test::ManipulatorNet<double>, 20>(model.net, bad)), std::invalid_argument);
}

// The PID block's setpoint weights (b on the proportional term, c on the error-difference
// derivative), a feed-forward input and the derivative filter, with a reference step inside the
// horizon so that c matters: the weights change only values, the filter adds its recursion to
// the adjoint; both checked end to end.
TEST(PidBlockGradient, SetpointWeightsFeedforwardAndDerivativeFilterMatchCentralDifferences) {
  static const auto model = pinnpid_test::load_manipulator<double>();
  for (auto [schedule, filter] : {std::pair{GainSchedule::kPerStep, 0.0}, std::pair{GainSchedule::kHeld, 0.0},
                                  std::pair{GainSchedule::kPerStep, 0.5}, std::pair{GainSchedule::kHeld, 0.5}}) {
    auto settings = pinnpid_test::manipulator_settings(model);
    settings.deterministic = true;
    settings.gain_schedule = schedule;
    settings.derivative_filter_time = filter;
    settings.setpoint_weight << 0.5, 0.7, 1.0, 1.0;
    settings.derivative_setpoint_weight << 0.0, 0.3, 1.0, 1.0;
    pinnpid::AdaptivePid<pinnpid_test::ManipulatorNet<double>, 20> controller(model.net, settings);
    auto plain_settings = settings;
    plain_settings.setpoint_weight.setOnes();
    plain_settings.derivative_setpoint_weight.setOnes();
    plain_settings.derivative_filter_time = 0.0;
    pinnpid::AdaptivePid<pinnpid_test::ManipulatorNet<double>, 20> plain(model.net, plain_settings);
    ASSERT_TRUE(controller.set_feedforward(Eigen::Vector2d(0.05, -0.03)));
    Eigen::Matrix<double, 4, 21> reference = Eigen::Matrix<double, 4, 21>::Zero();
    reference.block(0, 5, 2, 16).setConstant(0.02);  // a step at j = 5
    const Eigen::Vector4d x(0.01, -0.01, 0.0, 0.0);
    std::mt19937 rng(5);
    const std::vector<double> parameters = random_parameters(controller, rng, 0.02, {2.0, 2.0, 0.3, 0.3, 0.2, 0.2});
    double scale = 0.0;
    const double error = gradient_error(controller, x, reference, parameters, 1.0, &scale);
    std::printf("[ schedule %d, T_f %.1f ] relative gradient error %.2e (max |dC/dF| %.3g)\n",
                static_cast<int>(schedule), filter, error, scale);
    EXPECT_LE(error, 1e-6);
    const double with = controller.cost(x, reference, parameters.data());
    const double without = plain.cost(x, reference, parameters.data());
    EXPECT_GT(std::fabs(with - without), 1e-6 * std::fabs(without));
    if (filter > 0.0) {  // the filter alone changes the rollout too
      auto unfiltered_settings = settings;
      unfiltered_settings.derivative_filter_time = 0.0;
      pinnpid::AdaptivePid<pinnpid_test::ManipulatorNet<double>, 20> unfiltered(model.net, unfiltered_settings);
      unfiltered.set_feedforward(Eigen::Vector2d(0.05, -0.03));
      const double no_filter = unfiltered.cost(x, reference, parameters.data());
      EXPECT_GT(std::fabs(with - no_filter), 1e-6 * std::fabs(no_filter));
    }
  }
}

// Angle wrap-around in the rollout: the wrapped errors (e, the integral's quadrature, the
// differences) have derivative 1 away from the wrap, so the adjoint is the plain one. A state
// at -3 rad towards a reference at +3 rad: 0.28 rad the short way, and no wrap is crossed over
// the horizon.
TEST(PidBlockGradient, AngleWrapAroundMatchesCentralDifferences) {
  static const auto model = pinnpid_test::load_manipulator<double>();
  for (auto quadrature : {pinnpid::Quadrature::kTrapezoid, pinnpid::Quadrature::kSimpson}) {
    auto settings = pinnpid_test::manipulator_settings(model);
    settings.deterministic = true;
    settings.quadrature = quadrature;
    settings.angle_wraparound << true, true, false, false;
    const Eigen::Vector4d x(-3.0, 0.1, 0.0, 0.0), reference(3.0, 0.0, 0.0, 0.0);
    settings.reference_init = reference;  // no derivative kick from x_ref_init in e_deri_0
    pinnpid::AdaptivePid<pinnpid_test::ManipulatorNet<double>, 20> controller(model.net, settings);
    std::mt19937 rng(3);
    const std::vector<double> parameters = random_parameters(controller, rng, 0.02, {2.0, 2.0, 0.3, 0.3, 0.2, 0.2});
    double scale = 0.0;
    const double error = gradient_error(controller, x, reference, parameters, 1.0, &scale);
    std::printf("[ quadrature %d ] wrapped: relative gradient error %.2e (max |dC/dF| %.3g)\n",
                static_cast<int>(quadrature), error, scale);
    EXPECT_LE(error, 1e-6);
    controller.cost(x, reference, parameters.data());
    EXPECT_LT(controller.predicted_input(0)(0), 0.0);  // towards -pi: the short way
  }
}

// The barrier term itself: -(1/rho) log g enters the gradient with the right sign and scale.
TEST(BarrierGradient, RhoScalesTheBarrierTerm) {
  static const auto model = pinnpid_test::load_msd<double>();
  auto settings = pinnpid_test::msd_settings(model);
  settings.deterministic = true;
  settings.gain_schedule = GainSchedule::kHeld;  // one gain vector: the 3 values below
  pinnpid::AdaptivePid<pinnpid_test::MsdNet<double>, 20, pinnpid_test::MsdBarrier> with(model.net, settings);
  pinnpid::AdaptivePid<pinnpid_test::MsdNet<double>, 20> without(model.net, settings);
  const Eigen::Vector2d x(0.2, 0.0);
  const Eigen::Vector2d reference(0.0, 0.0);
  const double gains[3] = {1.0, 2.0, 0.5};  // g = (0.5 + 0.5)(1 + 1) - 2 = 0: on the boundary
  EXPECT_TRUE(std::isinf(with.cost(x, reference, gains, nullptr, 1.0)));
  const double inside[3] = {1.0, 1.0, 0.5};  // g = 1
  const double rho = 0.25;
  // mu * horizon * (-(1/rho) log g) with log(1) = 0: equal costs at g = 1.
  EXPECT_NEAR(with.cost(x, reference, inside, nullptr, rho), without.cost(x, reference, inside), 1e-12);
  const double near_edge[3] = {1.0, 1.9, 0.5};  // g = 0.1
  const double expected = without.cost(x, reference, near_edge) - 20.0 * std::log(0.1) / rho;
  EXPECT_NEAR(with.cost(x, reference, near_edge, nullptr, rho), expected, 1e-9 * std::fabs(expected));
}

// Theta towards the initial gains' Kp and Kd (Ki towards 0): at F = the initial gains the cost
// exceeds that of Theta towards the initial gains by mu H sum over the Ki of w Ki^2 and by
// nothing else, for the per-coordinate gains and for the full matrix (whose Ki are the e_int
// columns of each row).
TEST(GainRegularizationCentre, IntegralFreeCentreLeavesOnlyTheKiTerms) {
  static const auto model = pinnpid_test::load_manipulator<double>();
  for (auto structure : {pinnpid::GainStructure::kPerCoordinate, pinnpid::GainStructure::kFullMatrix}) {
    auto settings = pinnpid_test::manipulator_settings(model);
    settings.gain_structure = structure;
    settings.deterministic = true;
    settings.gain_schedule = GainSchedule::kHeld;
    const int p = structure == pinnpid::GainStructure::kFullMatrix ? 24 : 6;
    settings.gain_lower.setConstant(p, -2.0);
    settings.gain_upper.setConstant(p, 2.0);
    settings.gain_regularization_scale = Eigen::VectorXd::LinSpaced(p, 0.5, 2.0);
    std::mt19937 rng(11);
    std::uniform_real_distribution<double> unit(-1.0, 1.0);
    settings.initial_gains.resize(p);
    for (int a = 0; a < p; ++a) settings.initial_gains(a) = unit(rng);
    auto integral_free = settings;
    settings.gain_regularization = pinnpid::GainRegularization::kTowardsInitialGains;
    integral_free.gain_regularization = pinnpid::GainRegularization::kTowardsInitialProportionalDerivative;
    pinnpid::AdaptivePid<pinnpid_test::ManipulatorNet<double>> anchored(model.net, settings);
    pinnpid::AdaptivePid<pinnpid_test::ManipulatorNet<double>> pd_centred(model.net, integral_free);
    ASSERT_EQ(pd_centred.settings_error(), nullptr);
    const Eigen::Vector4d x(-1.0, 0.8, 0.3, -0.2);
    const Eigen::Vector4d reference(0.2, 0.0, 0.0, 0.0);
    double ki_terms = 0.0;
    for (int a = 0; a < p; ++a) {
      const bool integral = structure == pinnpid::GainStructure::kFullMatrix ? a % 12 >= 4 && a % 12 < 8
                                                                           : a >= 2 && a < 4;
      const double scale = settings.gain_regularization_scale(a);
      if (integral) ki_terms += std::pow(settings.initial_gains(a) / scale, 2);
    }
    ASSERT_GT(ki_terms, 0.1);
    const double* gains = settings.initial_gains.data();
    const double expected = anchored.cost(x, reference, gains) +
                            settings.regularization_weight * settings.horizon * ki_terms;
    ASSERT_GT(expected - anchored.cost(x, reference, gains), 1e-6 * std::fabs(expected));  // the Ki terms matter
    EXPECT_NEAR(pd_centred.cost(x, reference, gains), expected, 1e-12 * std::fabs(expected))
        << "structure " << static_cast<int>(structure);
  }
}

}  // namespace

namespace {

// The general m x 3n gain matrix and the velocity-error derivative signal, on the manipulator
// (24 gains), per-step schedule, smooth saturation active.
TEST(StructureGradient, FullMatrixAndVelocityErrorMatchCentralDifferences) {
  static const auto model = pinnpid_test::load_manipulator<double>();
  for (auto structure : {pinnpid::GainStructure::kFullMatrix, pinnpid::GainStructure::kPerCoordinate}) {
    for (auto derivative : {pinnpid::DerivativeSignal::kErrorDifference, pinnpid::DerivativeSignal::kVelocityError}) {
      if (structure == pinnpid::GainStructure::kFullMatrix && derivative == pinnpid::DerivativeSignal::kVelocityError) {
        continue;  // the full matrix already holds the velocity-error entries
      }
      auto settings = pinnpid_test::manipulator_settings(model);
      settings.gain_structure = structure;
      settings.derivative_signal = derivative;
      settings.deterministic = true;
      const int p = structure == pinnpid::GainStructure::kFullMatrix ? 24 : 6;
      settings.gain_lower.setConstant(p, -1.0);
      settings.gain_upper.setConstant(p, 1.0);
      pinnpid::AdaptivePid<pinnpid_test::ManipulatorNet<double>> controller(model.net, settings);
      std::mt19937 rng(5);
      std::uniform_real_distribution<double> unit(-1.0, 1.0);
      std::vector<double> parameters(static_cast<std::size_t>(controller.parameter_count()));
      for (double& v : parameters) v = 0.5 * unit(rng);
      const Eigen::Vector4d x(-1.0, 0.8, 0.3, -0.2);
      const Eigen::Vector4d reference(0.2, 0.0, 0.0, 0.0);
      // The full matrix multiplies e_deri of the velocities (accelerations / dT, tens): the cost
      // is far more curved in those gains, so the stencil needs a smaller step (the error then
      // falls as h^4 from 0.85 at h = 1e-3 to 1e-9 at 1e-6, measured).
      const double step = structure == pinnpid::GainStructure::kFullMatrix ? 1e-6 : 3e-5;
      double scale = 0.0;
      const double error = gradient_error(controller, x, reference, parameters, 1.0, &scale, step);
      std::printf("[ structure %d derivative %d ] %d parameters, relative gradient error %.2e (max |dC/dF| %.3g)\n",
                  static_cast<int>(structure), static_cast<int>(derivative), controller.parameter_count(), error, scale);
      EXPECT_LE(error, 1e-6);
    }
  }
}

}  // namespace

namespace {

// Back-calculation anti-windup in the rollout: e_int_i += dT / (T_t Ki_i) (u_i - v_i) adds
// the saturation gap to the adjoint (through u and v) and a 1/Ki term to dC/dKi. The
// manipulator far from its reference with the smooth saturation active (u - v is not 0 there),
// both quadratures and schedules; Ki drawn in [0.9, 2.1], away from the Ki = 0 skip.
TEST(PidBlockGradient, BackCalculationAntiWindupMatchesCentralDifferences) {
  static const auto model = pinnpid_test::load_manipulator<double>();
  for (auto schedule : {GainSchedule::kHeld, GainSchedule::kPerStep}) {
    for (auto quadrature : {Quadrature::kTrapezoid, Quadrature::kSimpson}) {
      auto settings = pinnpid_test::manipulator_settings(model);
      settings.deterministic = true;
      settings.gain_schedule = schedule;
      settings.quadrature = quadrature;
      auto conditional_settings = settings;
      settings.anti_windup_strategy = pinnpid::AntiWindupStrategy::kBackCalculation;
      settings.tracking_time_constant = 0.5;
      pinnpid::AdaptivePid<pinnpid_test::ManipulatorNet<double>, 20> controller(model.net, settings);
      pinnpid::AdaptivePid<pinnpid_test::ManipulatorNet<double>, 20> conditional(model.net, conditional_settings);
      const Eigen::Vector4d x(-1.6, 1.2, 0.1, -0.1);
      const Eigen::Vector4d reference(0.0, 0.0, 0.0, 0.0);
      std::mt19937 rng(9);
      const std::vector<double> parameters = random_parameters(controller, rng, 0.2, {1.5, 1.5, 1.5, 1.5, 0.3, 0.3});
      const CostComparison c = compare_costs(controller, conditional, x, reference, parameters);
      EXPECT_TRUE(rollout_saturates(controller, 0.48));
      std::printf("[ schedule %d quadrature %d ] back-calculation: relative gradient error %.2e (max |dC/dF| %.3g), "
                  "cost %.6g (free integral %.6g)\n",
                  static_cast<int>(schedule), static_cast<int>(quadrature), c.error, c.scale, c.with, c.without);
      EXPECT_LE(c.error, 1e-6);
      EXPECT_GT(std::fabs(c.with - c.without), 1e-3 * std::fabs(c.without));  // it is in the rollout
    }
  }
}

// IntegralForm::kGainWeighted in the rollout: I_{j+1} = I_j + Ki_j q_j (q_j the quadrature's
// increment), v_j = Kp_j e_j + I_j + Kd_j e_deri_j. After 4 frozen-gain steps held near the
// reference (unsaturated, so that the integral grows and the initial I is not 0), the cost at
// a state far from it; both schedules and quadratures, conditional
// integration and back-calculation (I += dT / T_t (u - v), no 1/Ki), the deadband's branch of
// the quadrature with the Simpson cases; smooth saturation active. The cost differs from the
// error-integral form's at the same gains (it is in the rollout).
TEST(PidBlockGradient, GainWeightedIntegralMatchesCentralDifferences) {
  static const auto model = pinnpid_test::load_manipulator<double>();
  for (auto schedule : {GainSchedule::kHeld, GainSchedule::kPerStep}) {
    for (auto quadrature : {Quadrature::kTrapezoid, Quadrature::kSimpson}) {
      for (bool back_calculation : {false, true}) {
        auto settings = pinnpid_test::manipulator_settings(model);
        settings.deterministic = true;
        settings.gain_schedule = schedule;
        settings.quadrature = quadrature;
        if (quadrature == Quadrature::kSimpson) settings.error_deadband.setConstant(0.01);
        if (back_calculation) {
          settings.anti_windup_strategy = pinnpid::AntiWindupStrategy::kBackCalculation;
          settings.tracking_time_constant = 0.5;
        }
        auto paper_settings = settings;
        settings.integral_form = pinnpid::IntegralForm::kGainWeighted;
        pinnpid::AdaptivePid<pinnpid_test::ManipulatorNet<double>, 20> controller(model.net, settings);
        pinnpid::AdaptivePid<pinnpid_test::ManipulatorNet<double>, 20> paper(model.net, paper_settings);
        const Eigen::Vector4d x(-1.6, 1.2, 0.1, -0.1);
        const Eigen::Vector4d reference(0.0, 0.0, 0.0, 0.0);
        const Eigen::Vector4d near(-0.2, 0.15, 0.0, 0.0);
        Eigen::VectorXd held(6);
        held << 1.0, 1.0, 1.0, 1.0, 0.3, 0.3;  // Kp, Ki, Kd of both joints
        for (auto* c : {&controller, &paper}) {
          ASSERT_TRUE(c->set_gains(held, false));
          for (int k = 0; k < 4; ++k) c->step(near, reference);
          c->freeze_gains(false);
        }
        ASSERT_GT(controller.integral_error().head<2>().cwiseAbs().minCoeff(), 1e-2);
        std::mt19937 rng(17);
        const std::vector<double> parameters = random_parameters(controller, rng, 0.2, {1.5, 1.5, 1.5, 1.5, 0.3, 0.3});
        const CostComparison c = compare_costs(controller, paper, x, reference, parameters);
        EXPECT_TRUE(rollout_saturates(controller, 0.48));
        std::printf("[ schedule %d quadrature %d back-calculation %d ] gain-weighted integral: relative gradient "
                    "error %.2e (max |dC/dF| %.3g), cost %.6g (error integral %.6g)\n",
                    static_cast<int>(schedule), static_cast<int>(quadrature), back_calculation ? 1 : 0, c.error,
                    c.scale, c.with, c.without);
        EXPECT_LE(c.error, 1e-6);
        // The saturated inputs dominate the cost (measured: 6e-5 to 8e-3 of it differs), far
        // above the cost's rounding (1e-13 of it).
        EXPECT_GT(std::fabs(c.with - c.without), 1e-5 * std::fabs(c.without));
      }
    }
  }
}

// The output rate limit in the rollout: u_j = u_{j-1} + sat_r(w_j - u_{j-1}), smooth and
// hard as the box saturation, from a non-zero previous input, with the input-rate weight S on
// (its du terms go through the chain du_j / du_{j-1} = 1 - rs_j). The limit is active in every
// case (checked), and every predicted change is within r.
TEST(PidBlockGradient, OutputRateLimitMatchesCentralDifferences) {
  static const auto model = pinnpid_test::load_manipulator<double>();
  struct RateCase {
    GainSchedule schedule;
    InputSaturation saturation;
    bool saturating;
  };
  for (const RateCase c : {RateCase{GainSchedule::kHeld, InputSaturation::kSmooth, true},
                           RateCase{GainSchedule::kPerStep, InputSaturation::kSmooth, true},
                           RateCase{GainSchedule::kHeld, InputSaturation::kHard, false},
                           RateCase{GainSchedule::kPerStep, InputSaturation::kHard, false}}) {
    auto settings = pinnpid_test::manipulator_settings(model);
    settings.deterministic = true;
    settings.gain_schedule = c.schedule;
    settings.saturation = c.saturation;
    settings.input_rate_weight.setConstant(1.0);
    const double previous = c.saturating ? 0.3 : 0.05;
    settings.initial_input.setConstant(previous);
    const double r = c.saturating ? 0.1 : 0.01;  // hard: limiting the first few steps only
    settings.input_rate_limit.setConstant(r);
    pinnpid::AdaptivePid<pinnpid_test::ManipulatorNet<double>, 20> controller(model.net, settings);
    auto unlimited_settings = settings;
    unlimited_settings.input_rate_limit.setConstant(std::numeric_limits<double>::infinity());
    pinnpid::AdaptivePid<pinnpid_test::ManipulatorNet<double>, 20> unlimited(model.net, unlimited_settings);
    Eigen::Vector4d x;
    Eigen::Vector4d reference(0.0, 0.0, 0.0, 0.0);
    std::vector<double> parameters;
    std::mt19937 rng(13);
    if (c.saturating) {
      x << -1.6, 1.2, 0.1, -0.1;
      parameters = random_parameters(controller, rng, 0.5, {1.5, 1.5, 0.0, 0.0, 1.5, 1.5});
    } else {
      x << 0.02, -0.01, 0.0, 0.0;
      reference(0) = 0.01;
      parameters = random_parameters(controller, rng, 0.02, {2.0, 2.0, 0.3, 0.3, 0.2, 0.2});
    }
    // Held gains through the smooth rate clip (s = 0.02 r = 2e-3) over the whole horizon: the
    // cost is far more curved in them (max |dC/dF| 6.5e4), so the stencil needs a smaller step
    // (measured: relative error 5.8 at h = 1e-4, 4e-2 at 1e-5, 3e-10 at 3e-6 and 1e-6).
    const double step = c.schedule == GainSchedule::kHeld && c.saturating ? 1e-6 : 3e-5;
    double scale = 0.0;
    const double error = gradient_error(controller, x, reference, parameters, 1.0, &scale, step);
    const double with = controller.cost(x, reference, parameters.data());
    double largest_change = 0.0;
    Eigen::Vector2d before(previous, previous);
    for (int j = 0; j < controller.horizon(); ++j) {
      largest_change = std::max(largest_change, (controller.predicted_input(j) - before).cwiseAbs().maxCoeff());
      before = controller.predicted_input(j);
    }
    const double without = unlimited.cost(x, reference, parameters.data());
    double unlimited_change = 0.0;
    before.setConstant(previous);
    for (int j = 0; j < unlimited.horizon(); ++j) {
      unlimited_change = std::max(unlimited_change, (unlimited.predicted_input(j) - before).cwiseAbs().maxCoeff());
      before = unlimited.predicted_input(j);
    }
    std::printf("[ schedule %d saturation %d ] rate limit %.3g: relative gradient error %.2e (max |dC/dF| %.3g), "
                "largest change %.4g (unlimited %.4g)\n",
                static_cast<int>(c.schedule), static_cast<int>(c.saturation), r, error, scale, largest_change,
                unlimited_change);
    EXPECT_LE(error, 1e-6);
    EXPECT_LE(largest_change, r * (1.0 + 1e-12));
    EXPECT_GT(unlimited_change, 1.5 * r);  // the limit is active
    EXPECT_GT(std::fabs(with - without), 1e-6 * std::fabs(without));
  }
}

// The error deadband in the rollout: errors with |e| < band are 0 in the P term, the
// quadrature points of the integral and both ends of the difference; dz' = 0 inside, 1
// outside. The joint errors decay through the band over the horizon, so both sides occur;
// the band is chosen (from a list) so that no rollout error used by dz lies within 2e-4 of
// the band edge, where the deadband jumps and finite differences would straddle it (the
// perturbed rollouts move the errors by ~1e-6).
TEST(PidBlockGradient, ErrorDeadbandMatchesCentralDifferences) {
  static const auto model = pinnpid_test::load_manipulator<double>();
  for (auto schedule : {GainSchedule::kHeld, GainSchedule::kPerStep}) {
    auto settings = pinnpid_test::manipulator_settings(model);
    settings.deterministic = true;
    settings.gain_schedule = schedule;
    settings.quadrature = Quadrature::kTrapezoid;  // every point dz acts on is a predicted state
    const Eigen::Vector4d x(0.06, -0.05, 0.0, 0.0);
    const Eigen::Vector4d reference(0.0, 0.0, 0.0, 0.0);
    settings.reference_init = reference;
    pinnpid::AdaptivePid<pinnpid_test::ManipulatorNet<double>, 20> plain(model.net, settings);
    std::mt19937 rng(21);
    const std::vector<double> parameters = random_parameters(plain, rng, 0.02, {2.0, 2.0, 0.3, 0.3, 0.2, 0.2});
    bool found = false;
    for (double band : {0.02, 0.025, 0.03, 0.015, 0.035, 0.01, 0.04}) {
      auto banded = settings;
      banded.error_deadband << band, band, 0.0, 0.0;
      pinnpid::AdaptivePid<pinnpid_test::ManipulatorNet<double>, 20> controller(model.net, banded);
      const double with = controller.cost(x, reference, parameters.data());
      // Distance of every |r - x_j| (j = 0..T: e_j, and the quadrature's r_j - x_{j+1}, the
      // reference being constant) of the joints from the band edge; and whether both sides occur.
      double margin = 1e9;
      int inside = 0, outside = 0;
      for (int j = 0; j <= controller.horizon(); ++j) {
        for (int i = 0; i < 2; ++i) {
          const double e = std::fabs(reference(i) - controller.predicted_state(j)(i));
          margin = std::min(margin, std::fabs(e - band));
          (e < band ? inside : outside) += 1;
        }
      }
      if (margin < 2e-4 || inside == 0 || outside == 0) continue;
      found = true;
      double scale = 0.0;
      const double error = gradient_error(controller, x, reference, parameters, 1.0, &scale);
      const double without = plain.cost(x, reference, parameters.data());
      std::printf("[ schedule %d ] deadband %.3g (%d errors inside, %d outside, margin %.2e): relative gradient error "
                  "%.2e (max |dC/dF| %.3g)\n",
                  static_cast<int>(schedule), band, inside, outside, margin, error, scale);
      EXPECT_LE(error, 1e-6);
      EXPECT_GT(std::fabs(with - without), 1e-6 * std::fabs(without));
      break;
    }
    EXPECT_TRUE(found) << "no band with a margin of 2e-4 from every rollout error";
  }
}

// The error integral's box in the rollout: e_int_{j+1} = clip(e_int_j + dT (e_j + e_{j+1}) / 2,
// lower, upper), its adjoint masked where it clamps. The joints' errors start at 1.6 and -1.2,
// so their integrals reach the box within the horizon: some entries clamped, some inside, every
// unclamped value at least 2e-4 from the edge it would cross (the stencil must not straddle the
// kink), with trapezoid quadrature (the unclamped value is then e_int_j + dT (e_j + e_{j+1}) / 2).
TEST(PidBlockGradient, IntegralBoxMatchesCentralDifferences) {
  static const auto model = pinnpid_test::load_manipulator<double>();
  for (auto schedule : {GainSchedule::kHeld, GainSchedule::kPerStep}) {
    auto settings = pinnpid_test::manipulator_settings(model);
    settings.deterministic = true;
    settings.gain_schedule = schedule;
    settings.quadrature = Quadrature::kTrapezoid;
    const Eigen::Vector4d x(-1.6, 1.2, 0.1, -0.1);
    const Eigen::Vector4d reference(0.0, 0.0, 0.0, 0.0);
    pinnpid::AdaptivePid<pinnpid_test::ManipulatorNet<double>, 20> plain(model.net, settings);
    std::mt19937 rng(5);
    const std::vector<double> parameters = random_parameters(plain, rng, 0.2, {1.5, 1.5, 1.5, 1.5, 0.3, 0.3});
    bool found = false;
    for (double upper : {0.9, 0.8, 1.0, 0.7, 1.1, 0.6}) {
      auto boxed = settings;
      boxed.integral_lower << -upper / 2, -upper / 2, -1e9, -1e9;  // one-sided in effect on joint 1
      boxed.integral_upper << upper, upper, 1e9, 1e9;
      pinnpid::AdaptivePid<pinnpid_test::ManipulatorNet<double>, 20> controller(model.net, boxed);
      const double with = controller.cost(x, reference, parameters.data());
      double margin = 1e9;
      int clamped = 0, inside = 0;
      for (int j = 0; j < controller.horizon(); ++j) {
        for (int i = 0; i < 2; ++i) {
          const double e0 = reference(i) - controller.predicted_state(j)(i);
          const double e1 = reference(i) - controller.predicted_state(j + 1)(i);
          const double free = controller.predicted_integral(j)(i) + 0.5 * settings.dt * (e0 + e1);
          const double lo = boxed.integral_lower(i), hi = boxed.integral_upper(i);
          margin = std::min({margin, std::fabs(free - lo), std::fabs(free - hi)});
          (free < lo || free > hi ? clamped : inside) += 1;
          const double expected = std::clamp(free, lo, hi);
          if (std::fabs(controller.predicted_integral(j + 1)(i) - expected) > 1e-12) {
            ADD_FAILURE() << "e_int_" << j + 1 << "(" << i << ") = " << controller.predicted_integral(j + 1)(i)
                          << ", clip of the trapezoid sum " << expected;
          }
        }
      }
      if (margin < 2e-4 || clamped == 0 || inside == 0) continue;
      found = true;
      double scale = 0.0;
      const double error = gradient_error(controller, x, reference, parameters, 1.0, &scale);
      const double without = plain.cost(x, reference, parameters.data());
      std::printf("[ schedule %d ] integral box [-%.2g, %.2g] (%d entries clamped, %d inside, margin %.2e): relative "
                  "gradient error %.2e (max |dC/dF| %.3g), cost %.6g (free integral %.6g)\n",
                  static_cast<int>(schedule), upper / 2, upper, clamped, inside, margin, error, scale, with, without);
      EXPECT_LE(error, 1e-6);
      EXPECT_GT(std::fabs(with - without), 1e-3 * std::fabs(without));  // it is in the rollout
      break;
    }
    EXPECT_TRUE(found) << "no box with a margin of 2e-4 from every unclamped integral";
  }
}

}  // namespace
