// Settings of AdaptivePid: every option in one struct, with the paper's values as defaults
// where the paper gives one. Freestanding: no heap, no exceptions, no I/O.
#pragma once

#include <limits>

#include <Eigen/Core>

#include "pinnpid/clock.hpp"
#include "pinnpid/plants/box.hpp"

namespace pinnpid {

// Which entries of the m x 3n gain matrix F (u = F E, E = [e; e_int; e_deri]) are optimised.
enum class GainStructure : int {
  // Kp, Ki, Kd for each actuated coordinate i = 0..m-1, acting on state coordinate i (the
  // paper's case studies: joint angles, MSD position). p = 3 m gains, ordered
  // [Kp_0..Kp_{m-1}, Ki_0..Ki_{m-1}, Kd_0..Kd_{m-1}]. Needs m <= n.
  kPerCoordinate = 0,
  // Every entry of F, row-major: p = 3 n m gains.
  kFullMatrix = 1,
};

// What the derivative gain of kPerCoordinate multiplies.
enum class DerivativeSignal : int {
  // e_deri, the paper's backward difference (e_k - e_{k-1}) / dT of the error, initialised by
  // e_deri_0 = (x_ref_0 - x_ref_init) / dT - d/dt phi(0, x_0, u_init).
  kErrorDifference = 0,
  // The velocity error x_ref[m + i] - x[m + i] of coordinate i (needs n == 2 m, state ordered
  // [positions; velocities]): a derivative on the measured velocity, free of the one-step lag
  // and of the derivative kick at reference steps.
  kVelocityError = 1,
};

// How the gains vary over the prediction horizon.
enum class GainSchedule : int {
  // One gain vector held over the whole horizon (the paper's PID gains).
  kHeld = 0,
  // A gain vector per horizon step; the one of step 0 is applied. p * horizon parameters.
  kPerStep = 1,
  // The paper's literal segment-wise variant: one gain vector, optimised for the one-step-ahead
  // cost J(e_1, u_0) dT + mu Theta(F) (horizon 1, terminal weight dT Q; the stage cost of the
  // measured e_0 is a constant). `horizon` and `terminal_weight` are ignored.
  kOneStepAhead = 2,
};

// Quadrature of the integral of (x_ref_j - phi(tau, x_j, u_j)) over one interval, for e_int.
// phi(0, x_j, u_j) is taken as x_j (exact for kInitialStateResidual models).
enum class Quadrature : int {
  // Endpoints x_j and phi(dT) = x_{j+1}, both already computed: no extra model evaluation.
  kTrapezoid = 0,
  // Adds the midpoint phi(dT / 2): one more model evaluation (and Jacobian) per horizon step.
  kSimpson = 1,
};

// Saturation of the PID output v = F E to the input box inside the optimiser's rollout. The
// applied input is always the hard clip of v.
enum class InputSaturation : int {
  // Hard clip: the gradient through a saturated input is zero.
  kHard = 0,
  // u = lo + s softplus((v - lo) / s) - s softplus((v - hi) / s): the identity to within
  // s e^{-d/s} at distance d from a bound, smooth, so the optimiser sees the bound coming
  // (s = saturation_width * half-width of the box).
  kSmooth = 1,
};

// How the adjoint sweep differentiates the model along the rollout.
enum class ModelDerivative : int {
  // Forward-mode Jacobians (Out x In) at every model evaluation of the rollout, then J^T times
  // the adjoint.
  kForwardJacobian = 0,
  // One reverse-mode vector-Jacobian product per evaluation (a backward pass through the net,
  // about the cost of a forward pass), from activations kept during the rollout. Used when the
  // model provides forward_traced() and vector_jacobian_product() (Mlp does); otherwise
  // kForwardJacobian. Same gradient to rounding, ~30 % less work per iteration (README).
  kVectorJacobianProduct = 1,
};

// What the gain regulariser Theta pulls the gains towards: ||F - F_c||^2.
enum class GainRegularization : int {
  kTowardsZero = 0,          // F_c = 0: the paper's ||F||^2
  kTowardsInitialGains = 1,  // F_c = initial_gains (or the centre of the gain box)
  kTowardsLastGains = 2,     // F_c = the gains applied in the last good step
  // F_c = initial_gains, but 0 for every gain on an error integral (Ki). With the error
  // integral e_int and gains re-optimised each step, the input at rest is Ki e_int: a centre
  // Ki_c != 0 makes the optimiser want e_int = u_rest / Ki_c, which the error must integrate
  // up to, while Ki_c = 0 lets any e_int carry the rest input (Ki = u_rest / e_int, its pull
  // 2 mu Ki shrinking as e_int grows). Measured in docs/results.md (stop 40): it keeps the
  // MSD's late errors that a Ki centre costs, and costs the two tanks theirs.
  kTowardsInitialProportionalDerivative = 3,
};

// Anti-windup strategy of the error integral (with anti_windup on).
enum class AntiWindupStrategy : int {
  // Conditional integration (clamping), in the applied law: an increment of the measured error
  // integral is dropped for a coordinate whose Ki contribution would push an input that
  // saturated in the last step further into saturation. The optimiser's rollout integrates
  // freely.
  kConditionalIntegration = 0,
  // Back-calculation with the tracking time constant T_t (ros2_controllers' back_calculation):
  // the integral term Ki e_int of input i is pulled towards the saturated input,
  //   Ki_i e_int_i += dT / T_t (u_i - v_i)   (u the applied input, v the unclipped PID output),
  // i.e. for kPerCoordinate gains (e_int_i feeds input i only, through Ki_i) the error
  // integral of coordinate i gets e_int_i += dT / (T_t Ki_i) (u_i - v_i), skipped where
  // Ki_i == 0 (as ros2 does), in the rollout (dT, the rollout's saturated u_j and v_j, Ki_i of
  // step j's gain vector; differentiated in the adjoint) and in the applied law (over the span
  // since the last good measurement, with the last step's input, output and gains). For
  // kFullMatrix every input mixes every e_int through a full m x n Ki block, so the input
  // correction has no unique preimage in e_int: refused (settings error).
  kBackCalculation = 1,
};

// What the integral action integrates (kPerCoordinate gains).
enum class IntegralForm : int {
  // The paper's u = Kp e + Ki e_int + Kd e_deri with e_int the error integral: a new Ki scales
  // all that was integrated. With the gains re-optimised every step, the optimiser can then
  // choose Ki so that Ki e_int is whatever input its model asks for, and the integral action no
  // longer removes an offset the model does not predict (measured on two-tank-disturbance:
  // docs/results.md).
  kErrorIntegral = 0,
  // u = Kp e + I + Kd e_deri with I the integral of Ki e (in input units: I_i += Ki_i x the
  // error's increment of coordinate i; in the applied law with the last step's gains, which
  // set_gains replaces), the form of industrial PIDs with gain scheduling and of
  // ros2_controllers (i_term += i dT e): a gain change leaves I as it is, so no choice of
  // gains undoes what has been integrated and the input at rest holds only where the error is
  // zero (for Ki > 0). Back-calculation adds dT / T_t (u - v) to I (no division by Ki), and the
  // bumpless transfers set I directly (also where Ki = 0). kPerCoordinate gains only, and no
  // integral box (integral_lower, integral_upper are in error-integral units).
  kGainWeighted = 1,
};

struct AdamSettings {
  double learning_rate = 1e-2;
  double beta1 = 0.9;
  double beta2 = 0.999;
  double epsilon = 1e-7;
  // Zero the moment estimates at the start of every step (the paper's m = v = 0). Otherwise
  // they carry over with the warm-started gains.
  bool reset_moments_each_step = true;
};

// The method that minimises each step's cost over the gains.
enum class Optimiser : int {
  // Adam, projected onto the gain box (the paper's Algorithm 1), with AdamSettings.
  kAdam = 0,
  // Projected L-BFGS with an Armijo line search (detail/projected_lbfgs.hpp), with
  // LbfgsSettings: its curvature pairs are carried from step to step, so a step starts from the
  // last step's curvature instead of Adam's learning-rate-sized first moves. One cost-and-
  // gradient evaluation per iteration, as Adam's; a rejected trial costs one. With a gain
  // constraint the barrier weight is 1 / rho_end throughout (the ramp is Adam's continuation:
  // a line search compares costs of one function).
  kLbfgs = 1,
};

struct LbfgsSettings {
  int history = 5;                   // curvature pairs kept, 1 .. 5
  double sufficient_decrease = 1e-4;  // Armijo's c1, in (0, 0.5)
  // The largest gain change of a step along the gradient, where no curvature is known (the
  // first step, or after the history was dropped): Adam's default learning rate.
  double first_step = 1e-2;
  int max_backtracks = 10;  // rejected trials along one direction before the history is dropped
};

// The log barrier of a GainConstraint, Theta = ||F||^2 - (1/rho) log g(F), with rho moving
// linearly from rho_start to rho_end over `iterations` Adam iterations of a step (the paper:
// 1e4 -> 1e-3 over the optimisation iterations), then staying at rho_end. The default ramp is
// 100 iterations, not max_iterations: under a time budget a step runs ~100-200 iterations of
// its 16000-20000 cap, and a ramp over the cap would leave rho near 1e4, the barrier weight
// 1/rho near 1e-4 and the gains on the edge of stability (measured on msd-servo-stable:
// smallest margin 7e-4 with the ramp over the cap, 1.0 with 100 iterations).
struct BarrierSettings {
  double rho_start = 1e4;
  double rho_end = 1e-3;
  int iterations = 100;  // 0: max_iterations
};

// A constant-gain observer on the model with an output disturbance d (y = x + d), the
// estimator of offset-free MPC, and a model bias w (a constant added to the model's
// one-interval prediction, x_{k+1} = phi(dT, x_k, u_k) + w, in the observer and in the
// optimiser's rollout). Off by default: the paper's controller acts on the raw measurement y
// with the model as trained. On, each step computes, from the previous estimate and the input
// applied since,
//   x_pred = phi(dT, x_hat, u_prev) + w,   innovation = y - x_pred - d,
//   x_hat  = x_pred + state_gain .* innovation,   d = d + disturbance_gain .* innovation,
//   w      = w + model_bias_gain .* innovation,
// and optimises from x_hat towards the reference shifted by -d (the predicted output x + d
// tracks x_ref); the PID law, its integral and derivative act on that output error too.
// state_gain < 1 averages sensor noise through the model instead of feeding it to the PID law;
// disturbance_gain > 0 integrates a steady offset of the output. model_bias_gain > 0 integrates
// what the model gets wrong in one interval (a trained model's bias near an equilibrium, a
// load, a parameter error): with it the rollout settles where the plant settles, so the
// optimiser cannot tune the integral action away to hold a state the model alone predicts
// (measured on manipulator-regulation: the committed PINN predicts a drift of 7e-4 rad per
// interval at the upright equilibrium, which left a late error of 1e-3 rad; README). state_gain
// = 1 with both other gains 0 is the raw measurement. The first step, and the first after a
// non-finite measurement, start from x_hat = y - d. Gains must lie in [0, 1].
//
// model_bias_from_measurements: w learns from the model's error between two consecutive
// measurements instead, w = w + model_bias_gain .* (y - d - phi(dT, y_prev - d, u_prev) - w),
// one more model evaluation per step. With state_gain < 1 (a noisy sensor) the innovation of
// the filtered estimate answers a persistent model error slowly, or, at a higher bias gain,
// with an oscillation of w; the measurement-to-measurement error is the one-interval model
// error plus the difference of two noise samples, which model_bias_gain averages, so the bias
// learns at the rate its gain says while state_gain filters what the PID law sees.
//
// model_bias_fast_gain > 0 (per coordinate; 0: off) adds a change detector: a second average of
// the same error at this gain runs beside w, and when the two differ by more than
// model_bias_jump times the running RMS of their difference, w takes the fast average's value
// (detail/model_bias_tracker.hpp). So a small model_bias_gain averages the noise out of w at
// rest, and a load or an inflow that appears during operation is followed at the fast gain
// (measured on two-tank-disturbance: docs/results.md). Alone it also follows a persistent error
// that moves with the operating point; model_bias_jump_needs_flag keeps it from that.
//
// model_bias_jump_needs_flag: the detector's jump also needs the measurement monitor to flag
// that coordinate (its innovation beyond innovation_limit x the state box's width), so w jumps
// only where the measurements leave the model's prediction by more than the monitor allows (a
// persistent error counts as its innovation builds up: with state_gain L it grows towards the
// error / L); an operating-point dependent model error at the noise's scale is left to the slow
// average (measured on dc-motor-servo and two-tank-disturbance: docs/results.md). Coordinates
// the monitor does not check (innovation_limit 0, an infinite box) are not gated.
//
// model_bias_running_mean (with model_bias_fast_gain): after a jump of a coordinate's w, w is
// the running mean of that coordinate's samples since, the fast average counted as
// 1 / model_bias_fast_gain of them, until its gain 1 / n falls to model_bias_gain
// (detail/model_bias_tracker.hpp). Without it w learns at its slow gain what the fast average
// had not yet caught up with at the jump, and with state_gain L < 1 the estimate's offset is
// that lag times about (I - (1 - L) J)^-1 (1 - L), J the model's Jacobian in the state (7.2 on
// two-tank-disturbance's first tank: docs/results.md).
//
// estimate_restart (with model_bias_fast_gain): where w jumps, the estimate of that coordinate
// restarts at the measurement, x_hat_i = y_i - d_i, as on the first step: it followed the
// wrong model while the detector caught up.
//
// model_bias_clipped: each coordinate's sample enters w at most the measurement monitor's limit
// (innovation_limit x the state box's width) away from w, so that a stuck sensor or a spike,
// which the monitor flags, moves w by at most gain x limit per step instead of taking w with
// it; a persistent change is still learnt, at that rate at most. No clip where innovation_limit
// is 0 or the box is infinite.
//
// model_distrust_share > 0 (0: off) lets the estimator stop trusting a poor model: an average
// of the steps the measurement monitor flags (kInconsistentMeasurement), over about
// model_distrust_steps steps (an exponential average: no history kept), and while it exceeds
// model_distrust_share the estimate is the measurement, x_hat = y - d (state gain 1), until it
// falls below half the share (with state_gain 1 already, the setting changes nothing). The
// model bias and d learn as before; the rollout still uses the model. With state_gain < 1 the
// estimate follows the model's prediction between measurements, which a model that disagrees
// with most of them takes away from the plant (the dc-motor's poor mismatch models:
// docs/mismatch.md). The monitor checks the prediction from the previous estimate, so while
// distrusted it checks the model from the measurement.
template <typename Scalar, int N, int MaxN = N>
struct StateEstimatorSettings {
  using StateVector = Eigen::Matrix<Scalar, N, 1, Eigen::ColMajor, MaxN, 1>;
  // n states (N, or the runtime size where N is Eigen::Dynamic).
  explicit StateEstimatorSettings(int n = N == Eigen::Dynamic ? 0 : N) : state_size_(n) {}

 private:
  int state_size_;  // first: the defaults below are sized by it

 public:
  bool enabled = false;
  StateVector state_gain = StateVector::Ones(state_size_);
  StateVector disturbance_gain = StateVector::Zero(state_size_);
  StateVector model_bias_gain = StateVector::Zero(state_size_);
  bool model_bias_from_measurements = false;
  StateVector model_bias_fast_gain = StateVector::Zero(state_size_);
  Scalar model_bias_jump = Scalar(4);
  bool model_bias_jump_needs_flag = false;
  bool model_bias_running_mean = false;
  bool estimate_restart = false;
  bool model_bias_clipped = false;
  Scalar model_distrust_share = Scalar(0);  // in [0, 1); 0: off
  int model_distrust_steps = 20;            // >= 1
};

// N states and M inputs; N = M = Eigen::Dynamic with capacities MaxN, MaxM for a runtime-sized
// controller (CapacityMlp), whose settings are built with their sizes: every vector below is
// then sized n or m, without heap.
template <typename Scalar, int N, int M, int MaxN = N, int MaxM = M>
struct AdaptivePidSettings {
  static constexpr int kStateSize = N;
  static constexpr int kInputSize = M;
  static constexpr int kMaxGains = 3 * MaxN * MaxM;
  using StateVector = Eigen::Matrix<Scalar, N, 1, Eigen::ColMajor, MaxN, 1>;
  using InputVector = Eigen::Matrix<Scalar, M, 1, Eigen::ColMajor, MaxM, 1>;
  using StateFlags = Eigen::Matrix<bool, N, 1, Eigen::ColMajor, MaxN, 1>;
  // Storage for up to kMaxGains entries, used as a runtime-sized vector: never on the heap.
  using GainVector = Eigen::Matrix<Scalar, Eigen::Dynamic, 1, Eigen::ColMajor, kMaxGains, 1>;

  AdaptivePidSettings() : AdaptivePidSettings(N == Eigen::Dynamic ? 0 : N, M == Eigen::Dynamic ? 0 : M) {}
  // n states and m inputs (N and M where those are fixed).
  AdaptivePidSettings(int n, int m) : state_size_(n), input_size_(m) {}

  int state_size() const noexcept { return state_size_; }
  int input_size() const noexcept { return input_size_; }

 private:
  // First: the defaults below are sized by them.
  int state_size_;
  int input_size_;

 public:

  // ---- the problem (P6) ----------------------------------------------------------------------
  int horizon = 20;         // prediction steps T, at most the controller's MaxHorizon
  Scalar dt = Scalar(0.2);  // control interval dT [s]; must be the model's
  StateVector state_weight = StateVector::Ones(state_size_);      // diagonal of Q
  InputVector input_weight = InputVector::Constant(input_size_, Scalar(0.01));  // diagonal of R
  StateVector terminal_weight = StateVector::Ones(state_size_);   // diagonal of Q_T
  // Width d_i of a pseudo-Huber error penalty per state coordinate, in the stage and terminal
  // terms: q_i e_i^2 becomes q_i e_i^2 2 / (1 + sqrt(1 + (e_i / d_i)^2)), which is q_i e_i^2
  // for |e_i| << d_i and 2 q_i d_i |e_i| for |e_i| >> d_i, so that errors beyond d weigh as in
  // the IAE instead of growing quadratically. 0: the paper's quadratic e'Q e.
  StateVector error_penalty_width = StateVector::Zero(state_size_);
  Scalar regularization_weight = Scalar(1);           // mu
  GainRegularization gain_regularization = GainRegularization::kTowardsZero;  // F_c of Theta
  // Scale s_a of each gain in Theta = sum_a ((F_a - F_c,a) / s_a)^2, so that gains of different
  // units (Kp in V/rad beside Kd in V s/rad) are pulled alike, e.g. the largest magnitude
  // each gain's box allows.
  // Empty: s = 1, the paper's ||F - F_c||^2. Each entry finite and > 0.
  GainVector gain_regularization_scale;
  // Diagonal of S in the input-rate term (dT/2) sum_j (u_j - u_{j-1})' S (u_j - u_{j-1}),
  // u_{-1} the input applied in the last interval. 0: the paper's problem, no rate term.
  InputVector input_rate_weight = InputVector::Zero(input_size_);
  // Weight w of w sum_{j>=1} ||F_j - F_{j-1}||^2 across the per-step gain schedule (kPerStep
  // only; the other schedules have one gain vector). 0: none.
  Scalar gain_smoothness_weight = Scalar(0);
  StateVector reference_init = StateVector::Zero(state_size_);    // x_ref_init of e_deri_0
  // Setpoint weights of the PID law (ISA form), per state coordinate, in the rollout and the
  // applied law: the proportional term acts on b .* x_ref - x (and, with kVelocityError, the
  // derivative term on the velocity entries' b .* v_ref - v), the error-difference derivative
  // on the differences of c .* x_ref - x; the integral and the cost always on x_ref - x. b = c
  // = 1: the paper's law. c = 0 removes the derivative kick at a reference step, b < 1 the
  // proportional kick.
  StateVector setpoint_weight = StateVector::Ones(state_size_);             // b
  StateVector derivative_setpoint_weight = StateVector::Ones(state_size_);  // c
  // Time constant T_f [s] of a first-order filter on the error-difference derivative, in the
  // rollout and the applied law: e_deri <- a e_deri + (1 - a) (raw difference), a = T_f / (T_f
  // + dT) (backward Euler). 0: unfiltered, the paper's. The velocity-error derivative is not
  // filtered.
  Scalar derivative_filter_time = Scalar(0);                       // T_f
  // Revolute coordinates: their errors x_ref - x are wrapped into [-pi, pi] (std::remainder by
  // 2 pi) in the PID law, its integral and derivative, and the cost, in the rollout and the
  // applied law, so that the controller turns the short way round. The model still sees the
  // states as they are (its training box). None by default.
  StateFlags angle_wraparound = StateFlags::Constant(state_size_, false);
  // Error deadband (ros2_controllers' error_deadband), per state coordinate: an error
  // e = x_ref - x (wrapped, for a revolute coordinate) with |e| < error_deadband is taken as 0
  // in the P, I and D terms (the proportional error, every point of the integral's quadrature,
  // both ends of the error difference), in the rollout and the applied law; the cost still
  // sees the raw error. The rollout's gradient takes the derivative of the deadband as 0
  // inside the band and 1 outside (exact everywhere but at |e| = band, where the deadband
  // jumps by the band width and the cost has no derivative). 0: off.
  StateVector error_deadband = StateVector::Zero(state_size_);
  // Hard limit r on the change of the applied input per control interval (not per second),
  // |u_k - u_{k-1}| <= r per input, after the input box: u_k = clip(clip(v_k, input_box),
  // u_{k-1} - r, u_{k-1} + r), with u_{k-1} the input applied in the last interval (the initial
  // input after reset(), the last manual input after set_automatic(); the manual input is
  // limited too). In the rollout the same clip follows the box saturation, from u_{-1} = the
  // last applied input, with the treatment `saturation` selects (kHard: a hard clip, zero
  // gradient when limiting; kSmooth: smooth_clip of u_j - u_{j-1} to [-r, r] with s =
  // saturation_width * r). +inf: off.
  InputVector input_rate_limit = InputVector::Constant(input_size_, std::numeric_limits<Scalar>::infinity());

  GainStructure gain_structure = GainStructure::kPerCoordinate;
  DerivativeSignal derivative_signal = DerivativeSignal::kErrorDifference;
  // kPerStep: lower IAE and settling than kHeld in every scenario measured (README,
  // "Closed-loop experiments"), at the price of p * horizon optimisation variables.
  GainSchedule gain_schedule = GainSchedule::kPerStep;
  Quadrature quadrature = Quadrature::kTrapezoid;
  InputSaturation saturation = InputSaturation::kSmooth;
  Scalar saturation_width = Scalar(0.02);  // s of kSmooth, as a fraction of the box half-width
  ModelDerivative model_derivative = ModelDerivative::kVectorJacobianProduct;

  // The actuator's input set U: the applied input is clipped to it.
  Box<Scalar, M, MaxM> input_box{InputVector::Constant(input_size_, Scalar(-1)), InputVector::Constant(input_size_, Scalar(1))};
  // The gain box: after each Adam step every gain is clipped to [gain_lower, gain_upper].
  // Sizes must equal the gain count of gain_structure (3 m or 3 n m).
  GainVector gain_lower;
  GainVector gain_upper;
  // Gains of the first step and after reset(). Empty: the centre of the gain box.
  GainVector initial_gains;
  // Gains of the kMeasurementOutOfDomain fallback, where the model's gains are not trusted
  // (for example a stable fixed PID's), switched to without a bump for kPerCoordinate (the
  // integral back-calculated; kFullMatrix switches without) and held until the state is back
  // inside the training box itself. Empty: the last good gains are held, which can be unstable
  // where the gain box lets a gain change sign (docs/reliability.md). Must lie in the gain box
  // and satisfy the constraint.
  GainVector fallback_gains;
  // Input held before the first good step and on kInvalidSettings (clamped to input_box).
  InputVector initial_input = InputVector::Zero(input_size_);

  // ---- the model's domain --------------------------------------------------------------------
  // The model's training box (read from the weight file by default_settings()). A measured
  // state outside it, widened on each side by domain_margin times its width, triggers the
  // kMeasurementOutOfDomain fallback; a predicted state there flags kPredictionOutOfDomain.
  Box<Scalar, N, MaxN> state_domain{StateVector::Constant(state_size_, -std::numeric_limits<Scalar>::infinity()),
                                    StateVector::Constant(state_size_, std::numeric_limits<Scalar>::infinity())};
  Scalar domain_margin = Scalar(0.05);
  // Measurement check: a coordinate of the measurement farther than innovation_limit times the
  // domain's width from the model's one-interval prediction (from the previous measurement
  // with the applied input) flags kInconsistentMeasurement. 0 disables the check, as does an
  // infinite domain. The committed models' one-interval errors are < 0.2 % of the widths.
  Scalar innovation_limit = Scalar(0.02);
  // The observer whose estimate the controller acts on (off: the measurement itself).
  StateEstimatorSettings<Scalar, N, MaxN> estimator{state_size_};

  // ---- integral state ------------------------------------------------------------------------
  // Anti-windup of the error integral, with the strategy below (off: the integral winds up).
  bool anti_windup = true;
  // Conditional integration (the default) or back-calculation (see AntiWindupStrategy).
  AntiWindupStrategy anti_windup_strategy = AntiWindupStrategy::kConditionalIntegration;
  // The error integral (the paper's, the default) or the integral of Ki e (see IntegralForm).
  IntegralForm integral_form = IntegralForm::kErrorIntegral;
  // T_t [s] of kBackCalculation: per interval, the integral term closes the fraction dT / T_t
  // of the gap between the saturated input and the unclipped output (T_t >= dT avoids
  // overshooting it). Must be positive (+inf: no tracking). Used only with kBackCalculation.
  Scalar tracking_time_constant = Scalar(1);
  // The box of the error integral e_int, per state coordinate (ros2_controllers' i_clamp_min,
  // i_clamp_max; one-sided where the input box is, e.g. a pump that cannot run backwards). It
  // clamps the error integral, not the Ki e_int term as ros2 does: the gains change every step,
  // and a clamp on the term would let e_int wind up wherever Ki is small. In the applied law
  // (after conditional integration or back-calculation, and in the bumpless manual tracking)
  // and in the rollout, so the optimiser sees it (its adjoint takes d e_int / d(unclamped) = 0
  // where it clamps). Must contain 0, the integral after reset(). Default: none.
  StateVector integral_lower = StateVector::Constant(state_size_, -std::numeric_limits<Scalar>::infinity());
  StateVector integral_upper = StateVector::Constant(state_size_, std::numeric_limits<Scalar>::infinity());

  // ---- the optimiser -------------------------------------------------------------------------
  Optimiser optimiser = Optimiser::kAdam;
  AdamSettings adam;
  LbfgsSettings lbfgs;
  BarrierSettings barrier;
  int max_iterations = 16000;         // the paper's cap for the manipulator
  Scalar gain_tolerance = Scalar(1e-6);  // converged when max |F^(i) - F^(i-1)| < this

  // ---- the time budget -----------------------------------------------------------------------
  // step() returns within budget_us microseconds of its start: before each iteration it
  // estimates the cost of that iteration plus the final evaluation (each the median of the
  // last 8 measured, times 1 + budget_margin, plus a reserve for interrupts: the second-largest
  // recent excess of a measured duration over its median, capped at a quarter of the budget)
  // and stops if they would overrun. Only an interrupt longer than the reserve, or a
  // preemption, during the last iteration can make a step overrun. 0: 10 % of dt.
  double budget_us = 0.0;
  double budget_margin = 0.25;
  // Deterministic mode: the clock is never read; only max_iterations and gain_tolerance stop
  // the optimiser, so equal inputs give bit-identical results. compute_us is then 0.
  bool deterministic = false;
  ClockSource clock = steady_clock_source();

  double effective_budget_us() const noexcept {
    return budget_us > 0.0 ? budget_us : 1e5 * static_cast<double>(dt);  // 10 % of dt [us]
  }
};

}  // namespace pinnpid
