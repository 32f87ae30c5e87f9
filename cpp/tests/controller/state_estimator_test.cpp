// The state estimator of AdaptivePid (StateEstimatorSettings): a constant-gain observer on the
// model with an output disturbance and a model bias. The plant here is the committed MSD PINN
// itself (the next state is phi(dT, x, u), plus a constant where a test adds one), so that the
// estimator's model is exact and every difference comes from what the test adds to the
// measurement or the plant.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <limits>
#include <memory>
#include <random>
#include <string>

#include "controller_test_support.hpp"
#include "pinnpid/detail/model_bias_tracker.hpp"

namespace {

using Net = pinnpid_test::MsdNet<double>;
using Controller = pinnpid::AdaptivePid<Net, 20>;
using State = Controller::State;

struct LoopTrace {
  std::vector<State> truth, measured, estimate, disturbance, model_bias;
  std::vector<double> input;
  std::vector<bool> distrusted, flagged;
};

// Closes the loop on the model (plus `plant_bias` per interval in steps [bias_from, bias_until),
// with alternating signs where `alternate`) towards
// z_ref = 0.3 for `steps` steps; the measurement is the true state plus `offset` plus Gaussian
// noise of `sigma` on z (fixed seed), plus `spike` on z at step `spike_at`.
LoopTrace run_loop(const pinnpid::PinnModel<Net>& model, const Controller::Settings& settings, int steps,
                   const State& offset, double sigma, const State& plant_bias = State::Zero(), int bias_from = 0,
                   int spike_at = -1, double spike = 0.0, int bias_until = std::numeric_limits<int>::max(),
                   bool alternate = false) {
  auto controller = std::make_unique<Controller>(model.net, settings);
  Net::Workspace workspace;
  std::mt19937_64 rng(7);
  std::normal_distribution<double> gauss(0.0, 1.0);
  Eigen::Matrix<double, 2, 1> reference(0.3, 0.0);
  State x(-0.2, 0.0);
  LoopTrace trace;
  for (int k = 0; k < steps; ++k) {
    State y = x + offset;
    y(0) += sigma * gauss(rng) + (k == spike_at ? spike : 0.0);
    const auto& r = controller->step(y, reference);
    EXPECT_TRUE(r.input.allFinite());
    trace.truth.push_back(x);
    trace.measured.push_back(y);
    trace.estimate.push_back(r.predicted_states.col(0));
    trace.disturbance.push_back(r.disturbance);
    trace.model_bias.push_back(r.model_bias);
    trace.input.push_back(r.input(0));
    trace.distrusted.push_back(r.model_distrusted);
    trace.flagged.push_back(r.has(pinnpid::StepStatus::kInconsistentMeasurement));
    Net::Input z;
    z << settings.dt, x, r.input;
    Net::Output next;
    model.net.forward(z, next, workspace);
    x = next;
    if (k >= bias_from && k < bias_until) x += (alternate && k % 2 ? -1.0 : 1.0) * plant_bias;
  }
  return trace;
}

Controller::Settings base_settings(const pinnpid::PinnModel<Net>& model) {
  auto s = pinnpid_test::msd_settings(model);
  s.deterministic = true;
  s.max_iterations = 30;
  return s;
}

// base_settings() with the estimator on, the same state gain on both coordinates and the
// disturbance gain on z only.
Controller::Settings estimator_settings(const pinnpid::PinnModel<Net>& model, double state_gain,
                                        double disturbance_gain) {
  auto s = base_settings(model);
  s.estimator.enabled = true;
  s.estimator.state_gain.setConstant(state_gain);
  s.estimator.disturbance_gain << disturbance_gain, 0.0;
  return s;
}

double rms(const std::vector<double>& v, std::size_t from) {
  double sum = 0.0;
  for (std::size_t k = from; k < v.size(); ++k) sum += v[k] * v[k];
  return std::sqrt(sum / static_cast<double>(v.size() - from));
}

TEST(StateEstimator, WithStateGainOneAndNoDisturbanceItActsOnTheMeasurement) {
  const auto model = pinnpid_test::load_msd<double>();
  const auto off = base_settings(model);
  auto on = off;
  on.estimator.enabled = true;  // defaults: state gain 1, disturbance gain 0
  const LoopTrace a = run_loop(model, off, 40, State::Zero(), 0.01);
  const LoopTrace b = run_loop(model, on, 40, State::Zero(), 0.01);
  double largest = 0.0;
  for (std::size_t k = 0; k < a.input.size(); ++k) {
    // x_pred + (y - x_pred) is y to rounding, not bit for bit.
    EXPECT_LT((b.estimate[k] - b.measured[k]).cwiseAbs().maxCoeff(), 1e-14) << "step " << k;
    EXPECT_EQ(b.disturbance[k], State::Zero());
    largest = std::max(largest, std::fabs(a.input[k] - b.input[k]));
  }
  std::printf("largest input difference to the raw-measurement controller: %.3g\n", largest);
  EXPECT_LT(largest, 1e-9);
}

// A constant sensor offset is an output disturbance: the observer learns it and its state
// estimate converges to the true state. Slowly (time constant ~70 steps here, measured): on a
// stable plant an offset of z is told apart from a real displacement only through the spring's
// response to the input.
TEST(StateEstimator, LearnsAConstantSensorOffsetAndEstimatesTheTrueState) {
  const auto model = pinnpid_test::load_msd<double>();
  const auto s = estimator_settings(model, 0.5, 0.2);
  const State offset(0.05, 0.0);
  const LoopTrace t = run_loop(model, s, 400, offset, 0.0);
  for (std::size_t k : {std::size_t{0}, std::size_t{100}, std::size_t{200}, std::size_t{399}}) {
    std::printf("step %3zu: d = %.4f (offset 0.05), |x_hat - x| = %.3g\n", k, t.disturbance[k](0),
                (t.estimate[k] - t.truth[k]).cwiseAbs().maxCoeff());
  }
  const std::size_t last = t.input.size() - 1;
  EXPECT_NEAR(t.disturbance[last](0), 0.05, 1e-3);
  EXPECT_LT((t.estimate[last] - t.truth[last]).cwiseAbs().maxCoeff(), 1e-3);
  EXPECT_LT(std::fabs(t.disturbance[last](0) - 0.05), 0.1 * std::fabs(t.disturbance[100](0) - 0.05));
}

// A plant that differs from the model by a constant per interval (a load the model does not
// know: here a push of 2e-3 m and 2e-2 m/s per interval). The model bias learns the constant
// exactly, so the rollout predicts what the plant does. Offset-free needs one more thing: the
// optimum of the horizon cost must not trade the offset for smaller gains. With Theta centred
// on the initial gains, the integral action carries the load and the offset vanishes; with the
// paper's Theta = ||F||^2 (mu = 1) the exact-model rollout settles 4.9e-3 short of the
// reference (printed, not asserted: measured, a property of that cost, README).
TEST(StateEstimator, ModelBiasLearnsAConstantModelErrorAndTheLoopIsOffsetFree) {
  const auto model = pinnpid_test::load_msd<double>();
  const State push(2e-3, 2e-2);
  auto biased = estimator_settings(model, 1.0, 0.0);
  biased.estimator.model_bias_gain.setConstant(0.3);
  auto anchored = biased;
  anchored.gain_regularization = pinnpid::GainRegularization::kTowardsInitialGains;
  anchored.initial_gains.resize(3);
  anchored.initial_gains << 1.2, 1.0, 1.2;  // the paper's fixed PID
  const LoopTrace paper_theta = run_loop(model, biased, 300, State::Zero(), 0.0, push);
  const LoopTrace t = run_loop(model, anchored, 300, State::Zero(), 0.0, push);
  const std::size_t last = t.input.size() - 1;
  const double offset = std::fabs(t.truth[last](0) - 0.3);
  std::printf("final |z - z_ref|: %.3g with Theta centred on the initial gains, %.3g with ||F||^2; "
              "learnt bias (%.4g, %.4g), true (%.4g, %.4g)\n",
              offset, std::fabs(paper_theta.truth[last](0) - 0.3), t.model_bias[last](0), t.model_bias[last](1),
              push(0), push(1));
  EXPECT_LT((t.model_bias[last] - push).cwiseAbs().maxCoeff(), 1e-3 * push.cwiseAbs().maxCoeff());
  EXPECT_LT((paper_theta.model_bias[last] - push).cwiseAbs().maxCoeff(), 1e-3 * push.cwiseAbs().maxCoeff());
  EXPECT_LT(offset, 1e-6);
  // State gain 1: the estimate is the measurement, and no output disturbance is learnt.
  EXPECT_LT((t.estimate[last] - t.measured[last]).cwiseAbs().maxCoeff(), 1e-14);
  EXPECT_EQ(t.disturbance[last], State::Zero());
}

// model_bias_from_measurements, under sensor noise with a filtering state gain (0.05): the bias
// learns the same constant push from consecutive measurements. The mean over the last 150
// steps is compared (the noise, sigma 1e-3 on z, enters each error sample as the difference of
// two noise samples, so the bias it moves by about gain sigma sqrt(2 / (2 - gain)) = 5e-5, and
// the mean over 150 steps by less: 25 % of the push on z is a bound with a wide margin). The
// innovation of the filtered estimate, at the same gains, is printed beside.
TEST(StateEstimator, ModelBiasFromMeasurementsLearnsTheModelErrorUnderNoise) {
  const auto model = pinnpid_test::load_msd<double>();
  const State push(2e-3, 2e-2);
  auto innovation = estimator_settings(model, 0.05, 0.0);
  innovation.estimator.model_bias_gain.setConstant(0.05);
  auto measurements = innovation;
  measurements.estimator.model_bias_from_measurements = true;
  const double sigma = 1e-3;
  const LoopTrace a = run_loop(model, innovation, 300, State::Zero(), sigma, push);
  const LoopTrace b = run_loop(model, measurements, 300, State::Zero(), sigma, push);
  State mean_a = State::Zero(), mean_b = State::Zero();
  for (std::size_t k = 150; k < 300; ++k) {
    mean_a += a.model_bias[k] / 150.0;
    mean_b += b.model_bias[k] / 150.0;
  }
  std::printf("mean bias over steps 150-299: from measurements (%.4g, %.4g), from the innovation (%.4g, %.4g), "
              "true (%.4g, %.4g); at step 40: (%.4g, %.4g) and (%.4g, %.4g)\n",
              mean_b(0), mean_b(1), mean_a(0), mean_a(1), push(0), push(1), b.model_bias[40](0), b.model_bias[40](1),
              a.model_bias[40](0), a.model_bias[40](1));
  // What it is for: at step 40 the measurements have taught the bias most of the push on z, the
  // filtered innovation a few per cent of it (measured: 86 % and 3 %).
  EXPECT_GT(b.model_bias[40](0), 0.5 * push(0));
  EXPECT_LT(a.model_bias[40](0), 0.5 * push(0));
  EXPECT_LT(std::fabs(mean_b(0) - push(0)), 0.25 * push(0));
  EXPECT_LT(std::fabs(mean_b(1) - push(1)), 0.25 * push(1));
  for (std::size_t k = 0; k < b.input.size(); ++k) ASSERT_TRUE(b.model_bias[k].allFinite()) << "step " << k;
}

// The bias's change detector (model_bias_fast_gain): a push that appears at step 150 is
// followed at the fast gain, while at rest the bias averages the noise as the slow gain alone
// does. Noise sigma 1e-3 on z; push (8e-3, 2e-2) per interval. The slow gain 0.05 alone has
// learnt 1 - 0.95^10 = 40 % of it 10 steps later, the fast average (0.3) 97 %. The error sample's
// noise is the difference of two noise samples, so an average at gain g of it has an RMS of
// about g sigma sqrt(2 / (2 - g)): 5e-5 at 0.05, 3.6e-4 at 0.3, so the push on z is about 5
// times the jump band, 4 x 3.6e-4 (measured: 82 % and 96 % of the push learnt after 10 steps;
// at rest no jump, the same RMS with and without the detector).
TEST(StateEstimator, ModelBiasChangeDetectorFollowsAStepAndAveragesAtRest) {
  const auto model = pinnpid_test::load_msd<double>();
  auto slow = estimator_settings(model, 0.05, 0.0);
  slow.estimator.model_bias_gain.setConstant(0.05);
  slow.estimator.model_bias_from_measurements = true;
  auto tracked = slow;
  tracked.estimator.model_bias_fast_gain.setConstant(0.3);
  const State push(8e-3, 2e-2);
  const int from = 150;
  const LoopTrace a = run_loop(model, slow, 300, State::Zero(), 1e-3, push, from);
  const LoopTrace b = run_loop(model, tracked, 300, State::Zero(), 1e-3, push, from);
  std::vector<double> rest_a, rest_b;
  for (std::size_t k = 60; k < static_cast<std::size_t>(from); ++k) {
    rest_a.push_back(a.model_bias[k](0));
    rest_b.push_back(b.model_bias[k](0));
  }
  State mean_b = State::Zero();
  for (std::size_t k = 200; k < 300; ++k) mean_b += b.model_bias[k] / 100.0;
  const std::size_t after = from + 10;
  std::printf("bias 10 steps after the push: slow (%.4g, %.4g), with the detector (%.4g, %.4g), push (%.4g, %.4g); "
              "RMS of z's bias at rest (steps 60-149): %.3g slow, %.3g with the detector; mean 200-299 (%.4g, %.4g)\n",
              a.model_bias[after](0), a.model_bias[after](1), b.model_bias[after](0), b.model_bias[after](1), push(0),
              push(1), rms(rest_a, 0), rms(rest_b, 0), mean_b(0), mean_b(1));
  EXPECT_LT(a.model_bias[after](0), 0.6 * push(0));
  for (int i = 0; i < 2; ++i) {
    EXPECT_GT(b.model_bias[after](i), 0.75 * push(i)) << "coordinate " << i;
    EXPECT_LT(std::fabs(mean_b(i) - push(i)), 0.25 * push(i)) << "coordinate " << i;
  }
  EXPECT_LT(rms(rest_b, 0), 1.5 * rms(rest_a, 0));
  for (std::size_t k = 0; k < b.input.size(); ++k) ASSERT_TRUE(b.model_bias[k].allFinite()) << "step " << k;
}

// model_bias_running_mean on the tracker itself, noise-free: samples 0, then 1 from update 40
// on, with the jump allowed on that update only (as where the monitor's flag clears once the
// bias has jumped). The jump takes w to the fast average, 0.5; from there the slow gain closes
// the gap by 5 % an update, 1 - w = 0.5 x 0.95^k, and the running mean, the fast average
// counted as 1 / 0.5 = 2 samples, by 1 / n: 1 - w = 0.5 x 2 / (2 + k), until 1 / (2 + k)
// reaches the slow gain (k = 18), then 5 % an update again.
TEST(ModelBiasTracker, RunningMeanAfterAJumpAveragesTheSamplesSince) {
  using Vector = Eigen::Matrix<double, 1, 1>;
  using Flags = Eigen::Matrix<bool, 1, 1>;
  const Vector gain = Vector::Constant(0.05), fast_gain = Vector::Constant(0.5);
  const Vector zero = Vector::Zero(), one = Vector::Ones();
  const Flags allowed = Flags::Constant(true), refused = Flags::Constant(false);
  for (const bool running_mean : {false, true}) {
    pinnpid::detail::ModelBiasTracker<Vector> tracker;
    tracker.reset(1);
    Vector bias = Vector::Zero();
    Flags jumped;
    for (int k = 0; k < 40; ++k) {
      tracker.update(bias, zero, gain, fast_gain, 4.0, allowed, running_mean, jumped);
      ASSERT_FALSE(jumped(0)) << "update " << k;
    }
    tracker.update(bias, one, gain, fast_gain, 4.0, allowed, running_mean, jumped);
    ASSERT_TRUE(jumped(0));
    ASSERT_EQ(bias(0), 0.5);
    double expected_gap = 0.5;
    for (int k = 1; k <= 40; ++k) {
      tracker.update(bias, one, gain, fast_gain, 4.0, refused, running_mean, jumped);
      ASSERT_FALSE(jumped(0)) << "update " << k;
      const double n = 2.0 + k;
      expected_gap *= running_mean && 1.0 / n > 0.05 ? 1.0 - 1.0 / n : 0.95;
      EXPECT_NEAR(1.0 - bias(0), expected_gap, 1e-14) << "update " << k << (running_mean ? ", running mean" : "");
      if (running_mean && k <= 18) {
        EXPECT_NEAR(1.0 - bias(0), 1.0 / n, 1e-14) << "update " << k;
      }
    }
  }
}

// estimate_restart, on the gated change detector's loop (a push of 3 x the monitor's limit from
// step 150): until the push nothing jumps, so the estimate is bit for bit the detector's; on
// each step where z's bias jumps its estimate is its measurement (d = 0 here), where without
// the setting the estimate lags the plant by up to half the push's effect for ten steps
// (measured: a mean error of 0.22 on z over the 30 steps after the push, 0.034 restarted).
TEST(StateEstimator, EstimateRestartsAtTheMeasurementWhereTheBiasJumps) {
  const auto model = pinnpid_test::load_msd<double>();
  auto tracked = estimator_settings(model, 0.05, 0.0);
  tracked.estimator.model_bias_gain.setConstant(0.05);
  tracked.estimator.model_bias_from_measurements = true;
  tracked.estimator.model_bias_fast_gain.setConstant(0.3);
  tracked.estimator.model_bias_jump_needs_flag = true;
  auto restart = tracked;
  restart.estimator.estimate_restart = true;
  const State push = 3.0 * tracked.innovation_limit * (tracked.state_domain.upper - tracked.state_domain.lower);
  const int from = 150;
  const LoopTrace a = run_loop(model, tracked, 200, State::Zero(), 1e-3, push, from);
  const LoopTrace c = run_loop(model, restart, 200, State::Zero(), 1e-3, push, from);
  for (std::size_t k = 0; k < static_cast<std::size_t>(from); ++k) ASSERT_EQ(c.estimate[k], a.estimate[k]) << "step " << k;
  double error_a = 0.0, error_c = 0.0;
  int restarts = 0;
  for (std::size_t k = from; k < static_cast<std::size_t>(from + 30); ++k) {
    error_a += std::fabs(a.estimate[k](0) - a.truth[k](0)) / 30.0;
    error_c += std::fabs(c.estimate[k](0) - c.truth[k](0)) / 30.0;
    if (c.flagged[k] && c.estimate[k](0) == c.measured[k](0)) ++restarts;
    EXPECT_NE(a.estimate[k](0), a.measured[k](0)) << "step " << k;
  }
  std::printf("mean estimate error on z over the 30 steps after the push: %.3g followed, %.3g restarted (%d restarts)\n",
              error_a, error_c, restarts);
  EXPECT_GE(restarts, 1);
  EXPECT_LT(error_c, 0.5 * error_a);
}

// model_bias_jump_needs_flag: a change whose innovation stays within the measurement monitor's
// limit is left to the slow average (the bias bit for bit that of the detector-free estimator,
// where the ungated detector jumps), one beyond it is followed at once as without the gate.
// With the state gain L the innovation of a persistent push p grows towards p / L (the
// estimate lags behind it), so the small push is 0.2 L x the limit; noise-free, so that the
// ungated detector's band (the noise's spread) lets it jump even there.
TEST(StateEstimator, GatedModelBiasJumpFollowsOnlyAChangeTheMonitorFlags) {
  const auto model = pinnpid_test::load_msd<double>();
  const double state_gain = 0.05;
  auto slow = estimator_settings(model, state_gain, 0.0);
  slow.estimator.model_bias_gain.setConstant(0.05);
  slow.estimator.model_bias_from_measurements = true;
  auto ungated = slow;
  ungated.estimator.model_bias_fast_gain.setConstant(0.3);
  auto gated = ungated;
  gated.estimator.model_bias_jump_needs_flag = true;
  const State limit = gated.innovation_limit * (gated.state_domain.upper - gated.state_domain.lower);
  const int from = 150;
  const std::size_t after = from + 10;
  const State small = 0.2 * state_gain * limit, large = 3.0 * limit;
  const LoopTrace small_slow = run_loop(model, slow, 200, State::Zero(), 0.0, small, from);
  const LoopTrace small_ungated = run_loop(model, ungated, 200, State::Zero(), 0.0, small, from);
  const LoopTrace small_gated = run_loop(model, gated, 200, State::Zero(), 0.0, small, from);
  const LoopTrace large_ungated = run_loop(model, ungated, 200, State::Zero(), 1e-3, large, from);
  const LoopTrace large_gated = run_loop(model, gated, 200, State::Zero(), 1e-3, large, from);
  std::printf("monitor's limit (%.3g, %.3g); bias 10 steps after a push of 0.2 L x it: slow %.4g, ungated %.4g, gated "
              "%.4g (of %.4g on z); after 3 x it: ungated %.4g, gated %.4g (of %.4g)\n",
              limit(0), limit(1), small_slow.model_bias[after](0), small_ungated.model_bias[after](0),
              small_gated.model_bias[after](0), small(0), large_ungated.model_bias[after](0),
              large_gated.model_bias[after](0), large(0));
  for (std::size_t k = 0; k < small_gated.model_bias.size(); ++k) {
    ASSERT_EQ(small_gated.model_bias[k], small_slow.model_bias[k]) << "step " << k;
  }
  EXPECT_GT(small_ungated.model_bias[after](0), 0.75 * small(0));
  EXPECT_LT(small_slow.model_bias[after](0), 0.6 * small(0));
  for (int i = 0; i < 2; ++i) {
    EXPECT_GT(large_gated.model_bias[after](i), 0.75 * large(i)) << "coordinate " << i;
    EXPECT_GT(large_ungated.model_bias[after](i), 0.75 * large(i)) << "coordinate " << i;
  }
}

// model_distrust_share: a plant that jumps by +-5 x the monitor's limit on z every interval
// (a model that disagrees with every measurement, while the plant stays in the box) is flagged
// nearly every step; once the average of the flagged steps over about 20 passes 0.5 the
// estimate is the measurement itself, until the plant agrees with the model again and the
// average falls below 0.25. Without a flagged step the loop is bit for bit the loop without
// the setting.
TEST(StateEstimator, DistrustedModelLeavesTheEstimateToTheMeasurement) {
  const auto model = pinnpid_test::load_msd<double>();
  auto trusting = estimator_settings(model, 0.05, 0.0);
  auto distrusting = trusting;
  distrusting.estimator.model_distrust_share = 0.5;
  distrusting.estimator.model_distrust_steps = 20;
  const State limit = trusting.innovation_limit * (trusting.state_domain.upper - trusting.state_domain.lower);
  const LoopTrace quiet = run_loop(model, distrusting, 150, State::Zero(), 0.0);
  const LoopTrace quiet_trusting = run_loop(model, trusting, 150, State::Zero(), 0.0);
  for (std::size_t k = 0; k < quiet.input.size(); ++k) {
    ASSERT_FALSE(quiet.distrusted[k]) << "step " << k;
    ASSERT_EQ(quiet.input[k], quiet_trusting.input[k]) << "step " << k;
  }
  const int from = 50, until = 120;
  const State push(5.0 * limit(0), 0.0);
  const LoopTrace off = run_loop(model, trusting, 250, State::Zero(), 0.0, push, from, -1, 0.0, until, true);
  const LoopTrace on = run_loop(model, distrusting, 250, State::Zero(), 0.0, push, from, -1, 0.0, until, true);
  // The rule, from the monitor's flags: an exponential average over 20 steps, in above 0.5,
  // out below 0.25.
  double share = 0.0;
  bool expected = false;
  std::size_t first = 0, last = 0, flagged = 0;
  for (std::size_t k = 1; k < on.distrusted.size(); ++k) {
    share += ((on.flagged[k] ? 1.0 : 0.0) - share) / 20.0;
    expected = share > 0.5 ? true : (share < 0.25 ? false : expected);
    ASSERT_EQ(on.distrusted[k], expected) << "step " << k << ", share " << share;
    flagged += on.flagged[k];
    if (on.distrusted[k] && first == 0) first = k;
    if (on.distrusted[k]) last = k;
  }
  ASSERT_GT(first, static_cast<std::size_t>(from));
  EXPECT_LT(first, static_cast<std::size_t>(from + 30));
  EXPECT_GT(last, static_cast<std::size_t>(until));
  EXPECT_LT(last, on.distrusted.size() - 1) << "never trusted the model again";
  double error_on = 0.0, error_off = 0.0;
  for (std::size_t k = first; k <= last; ++k) {
    // No disturbance gain: y - d = y, up to the rounding of prediction + (y - prediction).
    const double rounding = 4.0 * std::numeric_limits<double>::epsilon() * (1.0 + on.measured[k].cwiseAbs().maxCoeff());
    ASSERT_LE((on.estimate[k] - on.measured[k]).cwiseAbs().maxCoeff(), rounding) << "step " << k;
  }
  for (std::size_t k = first; k < static_cast<std::size_t>(until); ++k) {
    error_on = std::max(error_on, std::fabs(on.estimate[k](0) - on.truth[k](0)));
    error_off = std::max(error_off, std::fabs(off.estimate[k](0) - off.truth[k](0)));
  }
  std::printf("z jumps by +-%.3g (5 x the monitor's limit) from step %d to %d: %zu steps flagged, distrusted from %zu "
              "to %zu; largest |z_hat - z| while distrusted %.3g, trusting %.3g\n",
              push(0), from, until, flagged, first, last, error_on, error_off);
  EXPECT_LT(error_on, 1e-6 * limit(0));
  EXPECT_GT(error_off, limit(0));
}

// Sensor noise is averaged through the model: the estimate is closer to the truth than the
// measurement, and the applied input varies less than on the raw measurement.
// model_bias_clipped: a sample enters the bias at most the measurement monitor's limit
// (innovation_limit x the box width) away from it, so one spike of 10x the limit on z moves the
// bias by gain x limit instead of gain x spike; a model error below the limit (the constant push
// of ModelBiasLearnsAConstantModelError...) is learnt bit for bit as without the clip.
TEST(StateEstimator, ClippedModelBiasMovesAtMostGainTimesTheMonitorsLimitPerStep) {
  const auto model = pinnpid_test::load_msd<double>();
  auto plain = estimator_settings(model, 1.0, 0.0);
  plain.estimator.model_bias_gain.setConstant(0.3);
  auto clipped = plain;
  clipped.estimator.model_bias_clipped = true;
  const State limit = clipped.innovation_limit * (clipped.state_domain.upper - clipped.state_domain.lower);
  const State push(2e-3, 2e-2);
  ASSERT_TRUE((push.array() < limit.array()).all()) << "limit " << limit.transpose();
  const LoopTrace below = run_loop(model, clipped, 300, State::Zero(), 0.0, push);
  const LoopTrace below_plain = run_loop(model, plain, 300, State::Zero(), 0.0, push);
  EXPECT_EQ(below.model_bias.back(), below_plain.model_bias.back());
  const int at = 40;
  const double spike = 10.0 * limit(0);
  const LoopTrace with = run_loop(model, clipped, 60, State::Zero(), 0.0, State::Zero(), 0, at, spike);
  const LoopTrace without = run_loop(model, plain, 60, State::Zero(), 0.0, State::Zero(), 0, at, spike);
  const double moved = std::fabs(with.model_bias[at](0) - with.model_bias[at - 1](0));
  const double moved_plain = std::fabs(without.model_bias[at](0) - without.model_bias[at - 1](0));
  std::printf("spike %.3g on z (limit %.3g): the bias moved %.3g clipped, %.3g without\n", spike, limit(0), moved,
              moved_plain);
  EXPECT_LE(moved, 0.3 * limit(0) * (1.0 + 1e-12));
  EXPECT_GT(moved_plain, 5.0 * moved);
}

TEST(StateEstimator, AveragesSensorNoiseThroughTheModel) {
  const auto model = pinnpid_test::load_msd<double>();
  const auto off = base_settings(model);
  const auto on = estimator_settings(model, 0.1, 0.0);
  const double sigma = 0.01;
  const LoopTrace raw = run_loop(model, off, 150, State::Zero(), sigma);
  const LoopTrace filtered = run_loop(model, on, 150, State::Zero(), sigma);
  const std::size_t from = 50;  // settled
  std::vector<double> estimate_error, input_change_raw, input_change_filtered;
  for (std::size_t k = from; k < filtered.input.size(); ++k) {
    estimate_error.push_back(filtered.estimate[k](0) - filtered.truth[k](0));
    input_change_raw.push_back(raw.input[k] - raw.input[k - 1]);
    input_change_filtered.push_back(filtered.input[k] - filtered.input[k - 1]);
  }
  const double e = rms(estimate_error, 0), du_raw = rms(input_change_raw, 0), du = rms(input_change_filtered, 0);
  std::printf("rms |z_hat - z| %.3g (sensor sigma %.3g); rms input change %.3g raw, %.3g estimated\n", e, sigma, du_raw, du);
  EXPECT_LT(e, 0.5 * sigma);
  EXPECT_LT(du, 0.5 * du_raw);
}

TEST(StateEstimator, GainsOutsideTheUnitIntervalAreRejected) {
  const auto model = pinnpid_test::load_msd<double>();
  auto s = base_settings(model);
  s.estimator.enabled = true;
  s.estimator.state_gain << 1.5, 0.5;
  try {
    Controller controller(model.net, s);
    FAIL() << "accepted a state gain of 1.5";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("estimator"), std::string::npos) << e.what();
  }
  s.estimator.state_gain << 0.5, 0.5;
  s.estimator.disturbance_gain << -0.1, 0.0;
  EXPECT_THROW(Controller(model.net, s), std::invalid_argument);
  s.estimator.disturbance_gain << 0.1, 0.0;
  s.estimator.model_bias_gain << 0.0, 1.5;
  EXPECT_THROW(Controller(model.net, s), std::invalid_argument);
  s.estimator.model_bias_gain << 0.0, 0.5;
  s.estimator.model_bias_fast_gain << 0.0, 1.5;
  EXPECT_THROW(Controller(model.net, s), std::invalid_argument);
  s.estimator.model_bias_fast_gain << 0.0, 0.5;
  // The message names the setting.
  const auto expect_rejected_naming = [&model](const Controller::Settings& bad, const std::string& name) {
    try {
      Controller controller(model.net, bad);
      ADD_FAILURE() << "accepted a bad " << name;
    } catch (const std::invalid_argument& e) {
      EXPECT_NE(std::string(e.what()).find(name), std::string::npos) << e.what();
    }
  };
  s.estimator.model_bias_jump = 0.0;
  expect_rejected_naming(s, "model_bias_jump");
  s.estimator.model_bias_jump = 4.0;
  s.estimator.model_distrust_share = 1.0;
  expect_rejected_naming(s, "model_distrust_share");
  s.estimator.model_distrust_share = 0.5;
  s.estimator.model_distrust_steps = 0;
  EXPECT_THROW(Controller(model.net, s), std::invalid_argument);
}

// A dropout (non-finite measurement) restarts the observer from the next measurement, less
// the disturbance it had learnt; nothing non-finite reaches the input or the estimate.
TEST(StateEstimator, RestartsAfterADropout) {
  const auto model = pinnpid_test::load_msd<double>();
  const auto s = estimator_settings(model, 0.2, 0.2);
  Controller controller(model.net, s);
  const Eigen::Matrix<double, 2, 1> reference(0.3, 0.0);
  State y(0.1, 0.0);
  State learnt = State::Zero();
  for (int k = 0; k < 10; ++k) learnt = controller.step(State(y(0) + 0.01 * k, 0.0), reference).disturbance;
  const auto& dropped = controller.step(State(std::nan(""), 0.0), reference);
  EXPECT_EQ(dropped.status, pinnpid::StepStatus::kNonFiniteMeasurement);
  EXPECT_TRUE(dropped.input.allFinite());
  const State after(0.2, 0.0);
  const auto& r = controller.step(after, reference);
  EXPECT_TRUE(r.input.allFinite());
  EXPECT_EQ(r.disturbance, learnt);
  EXPECT_LT((State(r.predicted_states.col(0)) - (after - learnt)).cwiseAbs().maxCoeff(), 1e-15);
}

}  // namespace
