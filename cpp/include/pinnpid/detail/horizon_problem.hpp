// The horizon cost of (P6) and its gradient with respect to the gains: the self-loop rollout of
// the model under the PID law, and a hand-written adjoint (reverse) sweep that reuses the
// model Jacobians of the rollout. All storage is fixed-size and lives in the object.
//
// Rollout, j = 0..T-1 (x_0, e_int_0, e_deri_0 given; r_j the reference columns):
//   e_j = r_j - x_j,  E_j = [dz(e_j) - (1 - b) r_j; e_int_j; e_deri_j],  v_j = F_j E_j + u_ff,
//   w_j = sat(v_j)      (b, c: setpoint weights; u_ff: the feed-forward input, held)
//   u_j = u_{j-1} + sat_r(w_j - u_{j-1})   (the rate limit |u_j - u_{j-1}| <= r, u_{-1} the
//                 input applied in the last interval; u_j = w_j without one)
//   x_{j+1} = phi(dT, x_j, u_j) + b      (b: the estimated model bias, constant; zero by default)
//   e_int_{j+1} = e_int_j + sum_q w_q dz(r_j - phi(tau_q, x_j, u_j) - (tau_q / dT) b)
//                 + [back-calculation] k_j .* (u_j - v_j)
//                 (quadrature, phi(0) = x_j; without a deadband dT r_j - sum_q w_q (...))
//   e_deri_{j+1} = a e_deri_j + (1 - a) [(dz(e_{j+1}) - dz(e_j)) / dT - (1 - c) (r_{j+1} - r_j) / dT]
//                 (a = T_f / (T_f + dT) of the derivative filter; 0 without one)
// With angle wrap-around, every error of a revolute coordinate (e_j, the quadrature's
// r_j - phi, the difference e_{j+1} - e_j) is wrapped into [-pi, pi]; its derivative is 1 away
// from the wrap, so the adjoint is unchanged.
// dz is the error deadband (dz(e) = 0 where |e| < band, e elsewhere; the identity without
// one); the adjoint takes dz' = 0 inside the band and 1 outside (D_j below: the 0/1 mask of
// each error dz acts on), exact except at |e| = band itself. The cost sees the raw e_j.
// sat_r is the clip of the change to [-r, r], hard or smooth (width saturation_width * r) as
// `saturation` selects for the box; rs_j = sat_r'(w_j - u_{j-1}), so du_j/dw_j = rs_j and
// du_j/du_{j-1} = 1 - rs_j.
// Back-calculation (AntiWindupStrategy::kBackCalculation, kPerCoordinate only): for input i
// and its coordinate i, k_j(i) = dT / (T_t Ki_j(i)) (0 where Ki_j(i) = 0), so that
// Ki_j(i) e_int moves by dT / T_t (u_j(i) - v_j(i)); it depends on the gains through Ki_j.
// IntegralForm::kGainWeighted (kPerCoordinate only): e_int_i holds the integral term I_i of
// input i itself, which enters v_j with coefficient 1 instead of Ki_j(i), and its increment
// is Ki_j(i) times the quadrature q_j(i) above: e_int_{j+1}(i) = e_int_j(i) + Ki_j(i) q_j(i)
// (+ k_j(i) (u_j(i) - v_j(i)) with k_j = dT / T_t). In the adjoint the quadrature's terms see
// Ki_j .* gi instead of gi, dC/dKi_j(i) = gi(i) q_j(i), and v_j adds nothing to dC/dKi_j.
// Cost C = sum_j [dT/2 (e_j'Q e_j + u_j'R u_j + du_j'S du_j) + mu Theta(F_j)] + 1/2 e_T'Q_T e_T
//          + w sum_{j>=1} ||F_j - F_{j-1}||^2,
// with du_j = u_j - u_{j-1} (u_{-1} the input applied in the last interval) and
// Theta(F) = ||F - F_c||^2 - (1/rho) log g(F) when a constraint is active (F_c: the centre of
// GainRegularization). S = 0, w = 0 and F_c = 0 give the paper's (P6). With an error penalty
// width d (per coordinate), e'Q e stands for sum_i q_i p_i(e_i), p(e) = 2 d^2 (sqrt(1 + (e/d)^2)
// - 1), and Q e below for Q psi(e), psi(e) = p'(e)/2 = e / sqrt(1 + (e/d)^2).
//
// Adjoint: with (gx, gi, gd) = dC/d(x_{j+1}, e_int_{j+1}, e_deri_{j+1}), the adjoint of the
// model output phi(dT) is gy = gx - (1 - a) D_{j+1} gd/dT - w_end D_end,j gi, and
//   dC/dx_j     = A_j' gy + (1 - a) D_j gd/dT - w_0 D_j gi - dT Q e_j - D_j gE_e
//   dC/de_int_j = gi + gE_i,   dC/de_deri_j = gE_d + a gd,
//   dC/du_j = B_j' gy + dT R u_j + dT S (du_j - du_{j+1}) (+ midpoint; du_T = 0)
//             + k_j .* gi + (1 - rs_{j+1}) dC/du_{j+1}
//   dC/dw_j = rs_j dC/du_j,  dC/dv_j = sat'(v_j) dC/dw_j - k_j .* gi,
//   gE = F_j' dC/dv_j,  dC/dF_j = dC/dv_j E_j' + mu dTheta/dF_j
//   (+ back-calculation: dC/dKi_j(i) -= gi(i) k_j(i) (u_j(i) - v_j(i)) / Ki_j(i))
//   (+ the error integral's box: gi is first multiplied by its mask, 1 where e_int_{j+1} is
//   inside the box and 0 where it clamps, so every use above is of the unclamped value)
// where A_j, B_j are the blocks d phi / d x0 and d phi / d u of the model Jacobian (the model
// bias, the setpoint-weight terms and u_ff do not depend on the gains or the states, so they
// add nothing to the adjoint).
#pragma once

#include <array>
#include <cmath>
#include <initializer_list>
#include <limits>
#include <type_traits>
#include <utility>

#include <Eigen/Core>

#include "pinnpid/adaptive_pid_settings.hpp"
#include "pinnpid/detail/input_saturation.hpp"
#include "pinnpid/detail/model_sizes.hpp"

namespace pinnpid {
namespace detail {

// Whether Model offers reverse-mode vector-Jacobian products (Mlp's forward_traced and
// vector_jacobian_product with its Trace).
template <class M, class = void>
struct has_vector_jacobian_product : std::false_type {};
template <class M>
struct has_vector_jacobian_product<
    M, std::void_t<typename M::Trace,
                   decltype(std::declval<const M&>().vector_jacobian_product(
                       std::declval<const typename M::Input&>(), std::declval<const typename M::Trace&>(),
                       std::declval<const typename M::Output&>(), std::declval<typename M::Input&>()))>>
    : std::true_type {};

struct NoTrace {};

template <class Model, int MaxHorizon, class Constraint>
class HorizonProblem {
  static constexpr bool kHasVjp = has_vector_jacobian_product<Model>::value;
  struct NoTraceHolder {
    using Trace = NoTrace;
  };
  using Trace = typename std::conditional_t<kHasVjp, Model, NoTraceHolder>::Trace;

 public:
  using Scalar = typename Model::Scalar;
  using Sizes = ModelSizes<Model>;
  // N, M: the state and input sizes, Eigen::Dynamic for a runtime-sized model (capacities
  // kMaxN, kMaxM); n(), m() are the sizes either way.
  static constexpr int N = Sizes::N;
  static constexpr int M = Sizes::M;
  static constexpr int kMaxN = Sizes::kMaxN;
  static constexpr int kMaxM = Sizes::kMaxM;
  static_assert(M == Eigen::Dynamic || M >= 1, "the model input must be [t, x (kOutputSize entries), u (at least one entry)]");
  static_assert(MaxHorizon >= 1, "MaxHorizon must be at least 1");
  static constexpr int kMaxGains = 3 * kMaxN * kMaxM;
  static constexpr int kMaxParameters = kMaxGains * MaxHorizon;

  using Settings = AdaptivePidSettings<Scalar, N, M, kMaxN, kMaxM>;
  using State = Eigen::Matrix<Scalar, N, 1, Eigen::ColMajor, kMaxN, 1>;
  using InputVector = Eigen::Matrix<Scalar, M, 1, Eigen::ColMajor, kMaxM, 1>;
  using ErrorVector = Eigen::Matrix<Scalar, times_three(N), 1, Eigen::ColMajor, 3 * kMaxN, 1>;
  using ReferenceColumns = CapacityMatrix<Scalar, N, MaxHorizon + 1, kMaxN, MaxHorizon + 1>;
  using StateFlags = typename Settings::StateFlags;

  int n() const noexcept { return N == Eigen::Dynamic ? n_ : N; }
  int m() const noexcept { return M == Eigen::Dynamic ? m_ : M; }

  // The model, its sizes, and every vector sized and zeroed (before configure(), and on its own
  // where the settings are invalid, so that the accessors below are sized all the same).
  void set_model(const Model& model) noexcept {
    model_ = &model;
    n_ = Sizes::states(model);
    m_ = Sizes::inputs(model);
    for (State* x : {&q_, &q_terminal_, &penalty_width_, &bias_, &p_setpoint_off_, &d_setpoint_off_, &deadband_}) {
      x->setZero(n());
    }
    for (InputVector* x : {&r_, &rate_weight_, &u_previous_, &feedforward_, &input_lower_, &input_upper_}) x->setZero(m());
    saturation_scale_.setOnes(m());
    rate_limit_.setConstant(m(), std::numeric_limits<Scalar>::infinity());
    rate_scale_.setOnes(m());
    wrap_.setConstant(n(), false);
    integral_lower_.setConstant(n(), -std::numeric_limits<Scalar>::infinity());
    integral_upper_.setConstant(n(), std::numeric_limits<Scalar>::infinity());
    for (State& x : integral_mask_) x.setOnes(n());
    reference_.setZero(n(), MaxHorizon + 1);
    for (State& x : x_) x.setZero(n());
    for (State& x : e_) x.setZero(n());
    for (State& x : ei_) x.setZero(n());
    for (State& x : ed_) x.setZero(n());
    for (State& x : pe_) x.setZero(n());
    for (State& x : mask_) x.setOnes(n());
    for (State& x : end_mask_) x.setOnes(n());
    for (State& x : mid_mask_) x.setOnes(n());
    for (ErrorVector& x : error_) x.setZero(3 * n());
    for (InputVector& x : v_) x.setZero(m());
    for (InputVector& x : u_) x.setZero(m());
    for (InputVector& x : slope_) x.setZero(m());
    for (InputVector& x : rate_slope_) x.setOnes(m());
    for (InputVector& x : back_gain_) x.setZero(m());
    for (State& x : increment_) x.setZero(n());
  }

  // Reads everything it needs from `settings` (sizes must already be validated, set_model()
  // called) and keeps its own copy of `constraint`: the problem points at nothing but the
  // (const, external) model, so a copied or moved controller evaluates its own barrier.
  void configure(const Settings& settings, const Constraint& constraint) noexcept {
    constraint_ = constraint;
    schedule_ = settings.gain_schedule;
    horizon_ = schedule_ == GainSchedule::kOneStepAhead ? 1 : settings.horizon;
    dt_ = settings.dt;
    q_ = settings.state_weight;
    q_terminal_ = schedule_ == GainSchedule::kOneStepAhead ? State(settings.dt * settings.state_weight)
                                                            : settings.terminal_weight;
    penalty_width_ = settings.error_penalty_width;
    penalty_any_ = (penalty_width_.array() > Scalar(0)).any();
    r_ = settings.input_weight;
    mu_ = settings.regularization_weight;
    rate_weight_ = settings.input_rate_weight;
    p_setpoint_off_ = State::Ones(n()) - settings.setpoint_weight;
    d_setpoint_off_ = State::Ones(n()) - settings.derivative_setpoint_weight;
    setpoint_weighted_ = (p_setpoint_off_.array() != Scalar(0)).any() || (d_setpoint_off_.array() != Scalar(0)).any();
    wrap_ = settings.angle_wraparound;
    wrap_any_ = wrap_.any();
    filter_ = settings.derivative_signal == DerivativeSignal::kErrorDifference && settings.derivative_filter_time > Scalar(0)
                  ? settings.derivative_filter_time / (settings.derivative_filter_time + settings.dt)
                  : Scalar(0);
    rate_active_ = (rate_weight_.array() != Scalar(0)).any();
    deadband_ = settings.error_deadband;
    deadband_any_ = (deadband_.array() > Scalar(0)).any();
    integral_lower_ = settings.integral_lower;
    integral_upper_ = settings.integral_upper;
    integral_clamped_ = integral_lower_.array().isFinite().any() || integral_upper_.array().isFinite().any();
    rate_limit_ = settings.input_rate_limit;
    rate_limited_ = rate_limit_.array().isFinite().any();
    rate_scale_ = (settings.saturation_width * rate_limit_).cwiseMax(std::numeric_limits<Scalar>::min());
    back_calculation_ = settings.anti_windup && settings.anti_windup_strategy == AntiWindupStrategy::kBackCalculation &&
                        settings.gain_structure == GainStructure::kPerCoordinate;
    tracking_rate_ = back_calculation_ ? settings.dt / settings.tracking_time_constant : Scalar(0);
    gain_weighted_ = settings.integral_form == IntegralForm::kGainWeighted &&
                     settings.gain_structure == GainStructure::kPerCoordinate;
    smoothness_ = schedule_ == GainSchedule::kPerStep ? settings.gain_smoothness_weight : Scalar(0);
    gain_centre_.fill(Scalar(0));
    theta_weight_.fill(Scalar(1));
    for (int a = 0; a < static_cast<int>(settings.gain_regularization_scale.size()); ++a) {
      const Scalar scale = settings.gain_regularization_scale(a);
      theta_weight_[static_cast<std::size_t>(a)] = Scalar(1) / (scale * scale);
    }
    quadrature_ = settings.quadrature;
    saturation_ = settings.saturation;
    use_vjp_ = kHasVjp && settings.model_derivative == ModelDerivative::kVectorJacobianProduct;
    input_lower_ = settings.input_box.lower;
    input_upper_ = settings.input_box.upper;
    saturation_scale_ = (settings.saturation_width * Scalar(0.5) * (input_upper_ - input_lower_)).cwiseMax(
        std::numeric_limits<Scalar>::min());
    gains_ = gain_count(settings);
    const bool velocity = settings.derivative_signal == DerivativeSignal::kVelocityError;
    const int n_states = n(), n_inputs = m();
    if (settings.gain_structure == GainStructure::kPerCoordinate) {
      for (int i = 0; i < n_inputs; ++i) {
        row_[static_cast<std::size_t>(i)] = i;
        col_[static_cast<std::size_t>(i)] = i;  // Kp_i on e_i
        row_[static_cast<std::size_t>(n_inputs + i)] = i;
        col_[static_cast<std::size_t>(n_inputs + i)] = n_states + i;  // Ki_i on e_int_i
        row_[static_cast<std::size_t>(2 * n_inputs + i)] = i;
        col_[static_cast<std::size_t>(2 * n_inputs + i)] = velocity ? n_inputs + i : 2 * n_states + i;  // Kd_i
      }
    } else {
      for (int a = 0; a < gains_; ++a) {
        row_[static_cast<std::size_t>(a)] = a / (3 * n_states);
        col_[static_cast<std::size_t>(a)] = a % (3 * n_states);
      }
    }
    switch (quadrature_) {
      case Quadrature::kSimpson:
        w_start_ = dt_ / Scalar(6);
        w_mid_ = Scalar(4) * dt_ / Scalar(6);
        w_end_ = dt_ / Scalar(6);
        break;
      case Quadrature::kTrapezoid:
      default:
        w_start_ = dt_ / Scalar(2);
        w_mid_ = Scalar(0);
        w_end_ = dt_ / Scalar(2);
        break;
    }
  }

  static int gain_count(const Settings& settings) noexcept {
    return settings.gain_structure == GainStructure::kPerCoordinate ? 3 * settings.input_size()
                                                                     : 3 * settings.state_size() * settings.input_size();
  }

  int horizon() const noexcept { return horizon_; }
  int gains() const noexcept { return gains_; }
  // Optimisation variables: one gain vector, or one per horizon step.
  int parameters() const noexcept { return schedule_ == GainSchedule::kPerStep ? gains_ * horizon_ : gains_; }
  int gain_vectors() const noexcept { return schedule_ == GainSchedule::kPerStep ? horizon_ : 1; }
  int row(int a) const noexcept { return row_[static_cast<std::size_t>(a)]; }
  int col(int a) const noexcept { return col_[static_cast<std::size_t>(a)]; }

  // The start of the rollout: measured state, controller state and reference columns 0..T.
  State& initial_state() noexcept { return x_[0]; }
  State& initial_integral() noexcept { return ei_[0]; }
  State& initial_derivative() noexcept { return ed_[0]; }
  ReferenceColumns& reference() noexcept { return reference_; }
  // u_{-1} of the input-rate term: the input applied in the last interval.
  InputVector& previous_input() noexcept { return u_previous_; }
  // u_ff, added to the PID output in the rollout and the applied law (zero after configure()).
  InputVector& feedforward() noexcept { return feedforward_; }
  // (1 - c) of the error-difference derivative (AdaptivePid needs it for e_deri_0).
  const State& derivative_setpoint_offset() const noexcept { return d_setpoint_off_; }
  // Whether the error-difference derivative is filtered (AdaptivePid filters e_deri_0 too).
  bool derivative_filtered() const noexcept { return filter_ != Scalar(0); }
  // b, added to every predicted interval (zero after configure()).
  State& model_bias() noexcept { return bias_; }
  const State& model_bias() const noexcept { return bias_; }
  // F_c of Theta, gains() entries (zero after configure()).
  Scalar* gain_centre() noexcept { return gain_centre_.data(); }

  // x with the revolute coordinates' entries wrapped into [-pi, pi] (an error or a difference).
  State wrapped(State x) const noexcept {
    if (!wrap_any_) return x;
    for (int i = 0; i < n(); ++i) {
      if (wrap_(i)) x(i) = std::remainder(x(i), Scalar(2 * 3.14159265358979323846));
    }
    return x;
  }

  // dz(e): the entries of e inside the error deadband (|e_i| < band_i) set to 0; with `mask`,
  // also dz' (0 inside the band, 1 outside: the adjoint's treatment of the kink). The identity
  // without a deadband (and `mask` untouched).
  State deadbanded(State e, State* mask = nullptr) const noexcept {
    if (!deadband_any_) return e;
    for (int i = 0; i < n(); ++i) {
      const bool inside = std::fabs(e(i)) < deadband_(i);
      if (inside) e(i) = Scalar(0);
      if (mask) (*mask)(i) = inside ? Scalar(0) : Scalar(1);
    }
    return e;
  }

  // PID output v = F E + u_ff for the gains `gains` (one gain vector) and the error vector E
  // (kGainWeighted: E's integral block is the integral term itself, taken with coefficient 1).
  void pid_output(const Scalar* gains, const ErrorVector& error, InputVector& v) const noexcept {
    v = feedforward_;
    for (int a = 0; a < gains_; ++a) v(row(a)) += (weights_integral(a) ? Scalar(1) : gains[a]) * error(col(a));
  }
  // Whether gain a is a Ki whose integral term is integrated with it (IntegralForm::kGainWeighted;
  // kPerCoordinate: the Ki entries are m()..2 m() - 1).
  bool weights_integral(int a) const noexcept { return gain_weighted_ && a >= m() && a < 2 * m(); }
  bool gain_weighted() const noexcept { return gain_weighted_; }
  // Whether gain a multiplies an error integral (a Ki of kPerCoordinate, an e_int column of F).
  bool integral_gain(int a) const noexcept { return col(a) >= n() && col(a) < 2 * n(); }

  ErrorVector initial_error_vector() const noexcept {
    ErrorVector error(3 * n());
    error.template head<N>(n()) = deadbanded(wrapped(reference_.col(0) - x_[0]));
    error.template segment<N>(n(), n()) = ei_[0];
    error.template segment<N>(2 * n(), n()) = ed_[0];
    if (setpoint_weighted_) error.template head<N>(n()) -= p_setpoint_off_.cwiseProduct(reference_.col(0));
    return error;
  }

  // Theta(F) for one gain vector (+inf outside the constraint), and its gradient if asked.
  Scalar regularizer(const Scalar* gains, Scalar inverse_rho, Scalar* gradient) const noexcept {
    Scalar theta = Scalar(0);
    for (int a = 0; a < gains_; ++a) {
      const Scalar d = gains[a] - gain_centre_[static_cast<std::size_t>(a)];
      const Scalar w = theta_weight_[static_cast<std::size_t>(a)];
      theta += w * d * d;
      if (gradient) gradient[a] = Scalar(2) * w * d;
    }
    if (Constraint::kActive) {
      std::array<Scalar, static_cast<std::size_t>(kMaxGains)> dg{};
      const Scalar g = gradient ? constraint_.value_and_gradient(gains, gains_, dg.data())
                                : constraint_.value(gains, gains_);
      if (!(g > Scalar(0))) return std::numeric_limits<Scalar>::infinity();
      using std::log;
      theta -= inverse_rho * log(g);
      if (gradient) {
        for (int a = 0; a < gains_; ++a) gradient[a] -= inverse_rho * dg[static_cast<std::size_t>(a)] / g;
      }
    }
    return theta;
  }

  bool feasible(const Scalar* gains) const noexcept {
    return !Constraint::kActive || constraint_.value(gains, gains_) > Scalar(0);
  }

  // The cost at `values` (parameters() entries). With a non-null `gradient`, also its
  // gradient (parameters() entries), at the price of model Jacobians along the rollout.
  Scalar evaluate(const Scalar* values, Scalar inverse_rho, Scalar* gradient) noexcept {
    const bool with_gradient = gradient != nullptr;
    const bool simpson = quadrature_ == Quadrature::kSimpson;
    const Scalar half = Scalar(0.5);
    Scalar cost = Scalar(0);
    typename Model::Input z(1 + n() + m());
    typename Model::Output y(n());
    for (int j = 0; j < horizon_; ++j) {
      const std::size_t s = static_cast<std::size_t>(j);
      const Scalar* gains = gains_of(values, j);
      e_[s] = wrapped(reference_.col(j) - x_[s]);
      if (deadband_any_) pe_[s] = deadbanded(e_[s], &mask_[s]);
      const State& pid_error_j = deadband_any_ ? pe_[s] : e_[s];  // dz(e_j)
      error_[s] << pid_error_j, ei_[s], ed_[s];
      if (setpoint_weighted_) error_[s].template head<N>(n()) -= p_setpoint_off_.cwiseProduct(reference_.col(j));
      pid_output(gains, error_[s], v_[s]);
      for (int i = 0; i < m(); ++i) {
        Scalar slope;
        u_[s](i) = saturation_ == InputSaturation::kSmooth
                       ? smooth_clip(v_[s](i), input_lower_(i), input_upper_(i), saturation_scale_(i), &slope)
                       : hard_clip(v_[s](i), input_lower_(i), input_upper_(i), &slope);
        slope_[s](i) = slope;
      }
      if (rate_limited_) {
        // u_j = u_{j-1} + sat_r(w_j - u_{j-1}), the same clip as the box's on the change.
        for (int i = 0; i < m(); ++i) {
          const Scalar limit = rate_limit_(i);
          if (!std::isfinite(static_cast<double>(limit))) {
            rate_slope_[s](i) = Scalar(1);
            continue;
          }
          const Scalar before = j == 0 ? u_previous_(i) : u_[s - 1](i);
          Scalar slope;
          const Scalar change = saturation_ == InputSaturation::kSmooth
                                    ? smooth_clip(u_[s](i) - before, -limit, limit, rate_scale_(i), &slope)
                                    : hard_clip(u_[s](i) - before, -limit, limit, &slope);
          u_[s](i) = before + change;
          rate_slope_[s](i) = slope;
        }
      }
      z(0) = dt_;
      z.template segment<N>(1, n()) = x_[s];
      z.template segment<M>(1 + n(), m()) = u_[s];
      evaluate_model(z, y, with_gradient, jacobian_end_[s], trace_end_[s]);
      x_[s + 1] = y + bias_;
      State quadrature_sum = w_start_ * x_[s] + w_end_ * x_[s + 1];
      State midpoint = State::Zero(n());
      if (simpson) {
        z(0) = half * dt_;
        evaluate_model(z, y, with_gradient, jacobian_mid_[s], trace_mid_[s]);
        midpoint = y + half * bias_;
        quadrature_sum += w_mid_ * midpoint;
      }
      if (wrap_any_ || deadband_any_) {
        // sum_q w_q dz(wrap(r_j - phi_q)): the same as dT r_j - sum_q w_q phi_q where nothing
        // wraps and no error is inside the deadband.
        ei_[s + 1] = ei_[s] + w_start_ * pid_error_j +
                     w_end_ * deadbanded(wrapped(reference_.col(j) - x_[s + 1]), &end_mask_[s]);
        if (simpson) ei_[s + 1] += w_mid_ * deadbanded(wrapped(reference_.col(j) - midpoint), &mid_mask_[s]);
      } else {
        ei_[s + 1] = ei_[s] + dt_ * reference_.col(j) - quadrature_sum;
      }
      if (gain_weighted_) {
        // I_i += Ki_i q_i: the quadrature's increment q, weighted by this step's Ki (q taken
        // back out of the sum above, which stays the error integral's bit for bit).
        increment_[s] = ei_[s + 1] - ei_[s];
        for (int i = 0; i < m(); ++i) ei_[s + 1](i) = ei_[s](i) + gains[m() + i] * increment_[s](i);
      }
      if (back_calculation_) {
        // e_int_i += dT / (T_t Ki_i) (u_i - v_i): Ki_i e_int_i tracks the saturated input
        // (kGainWeighted: I_i += dT / T_t (u_i - v_i)).
        for (int i = 0; i < m(); ++i) {
          const Scalar ki = gains[m() + i];
          back_gain_[s](i) = gain_weighted_ ? tracking_rate_ : ki != Scalar(0) ? tracking_rate_ / ki : Scalar(0);
          ei_[s + 1](i) += back_gain_[s](i) * (u_[s](i) - v_[s](i));
        }
      }
      if (integral_clamped_) {
        // The error integral's box, as in the applied law; the mask (1 inside, 0 where it
        // clamps) is d e_int_{j+1} / d(unclamped) for the adjoint.
        for (int i = 0; i < n(); ++i) {
          ei_[s + 1](i) = hard_clip(ei_[s + 1](i), integral_lower_(i), integral_upper_(i), &integral_mask_[s](i));
        }
      }
      e_[s + 1] = wrapped(reference_.col(j + 1) - x_[s + 1]);
      if (deadband_any_) {
        pe_[s + 1] = deadbanded(e_[s + 1], &mask_[s + 1]);
        ed_[s + 1] = wrapped(pe_[s + 1] - pe_[s]) / dt_;
      } else {
        ed_[s + 1] = wrapped(e_[s + 1] - e_[s]) / dt_;
      }
      if (setpoint_weighted_) ed_[s + 1] -= d_setpoint_off_.cwiseProduct(reference_.col(j + 1) - reference_.col(j)) / dt_;
      if (filter_ != Scalar(0)) ed_[s + 1] = filter_ * ed_[s] + (Scalar(1) - filter_) * ed_[s + 1];
      cost += half * dt_ * (error_cost(q_, e_[s]) + u_[s].dot(r_.cwiseProduct(u_[s])));
      if (rate_active_) {
        const InputVector du = u_[s] - (j == 0 ? u_previous_ : u_[s - 1]);
        cost += half * dt_ * du.dot(rate_weight_.cwiseProduct(du));
      }
      if (schedule_ == GainSchedule::kPerStep || j == 0) {
        const Scalar theta = regularizer(gains, inverse_rho, nullptr);
        cost += mu_ * theta * (schedule_ == GainSchedule::kPerStep ? Scalar(1) : Scalar(horizon_));
      }
    }
    const std::size_t t_end = static_cast<std::size_t>(horizon_);
    cost += half * error_cost(q_terminal_, e_[t_end]);
    for (int k = 1; smoothness_ != Scalar(0) && k < gain_vectors(); ++k) {
      for (int a = 0; a < gains_; ++a) {
        const Scalar d = values[k * gains_ + a] - values[(k - 1) * gains_ + a];
        cost += smoothness_ * d * d;
      }
    }
    if (with_gradient) adjoint(values, inverse_rho, gradient);
    return cost;
  }

  // Predicted states x_0..x_T and inputs u_0..u_{T-1} of the last evaluate().
  const State& predicted_state(int j) const noexcept { return x_[static_cast<std::size_t>(j)]; }
  const InputVector& predicted_input(int j) const noexcept { return u_[static_cast<std::size_t>(j)]; }
  const State& predicted_integral(int j) const noexcept { return ei_[static_cast<std::size_t>(j)]; }

  const Scalar* gains_of(const Scalar* values, int j) const noexcept {
    return schedule_ == GainSchedule::kPerStep ? values + j * gains_ : values;
  }

 private:
  // r_i = sqrt(1 + (e_i/d_i)^2) of the pseudo-Huber penalty, 1 without a width (quadratic).
  Scalar penalty_root(int i, Scalar e) const noexcept {
    const Scalar d = penalty_width_(i);
    return d > Scalar(0) ? std::sqrt(Scalar(1) + e * e / (d * d)) : Scalar(1);
  }
  // sum_i w_i p_i(e_i), p(e) = 2 d^2 (r - 1) written as e^2 2 / (1 + r) so that it does not
  // cancel for |e| << d (e^2 without a width).
  Scalar error_cost(const State& weight, const State& e) const noexcept {
    if (!penalty_any_) return e.dot(weight.cwiseProduct(e));
    Scalar cost = Scalar(0);
    for (int i = 0; i < n(); ++i) cost += weight(i) * Scalar(2) * e(i) * e(i) / (Scalar(1) + penalty_root(i, e(i)));
    return cost;
  }
  // Half the derivative of error_cost with respect to e: w_i e_i / r_i.
  State error_cost_half_gradient(const State& weight, const State& e) const noexcept {
    State gradient = weight.cwiseProduct(e);
    if (!penalty_any_) return gradient;
    for (int i = 0; i < n(); ++i) gradient(i) /= penalty_root(i, e(i));
    return gradient;
  }

  void adjoint(const Scalar* values, Scalar inverse_rho, Scalar* gradient) noexcept {
    const int count = parameters();
    for (int a = 0; a < count; ++a) gradient[a] = Scalar(0);
    const bool simpson = quadrature_ == Quadrature::kSimpson;
    const std::size_t t_end = static_cast<std::size_t>(horizon_);
    State gx = -error_cost_half_gradient(q_terminal_, e_[t_end]);
    State gi = State::Zero(n());
    State gd = State::Zero(n());
    const Scalar inv_dt = Scalar(1) / dt_;
    const Scalar raw_share = Scalar(1) - filter_;  // d e_deri_{j+1} / d (raw difference)
    InputVector gu_next = InputVector::Zero(m());  // (1 - rs_{j+1}) dC/du_{j+1}: u_{j+1} on u_j
    for (int j = horizon_ - 1; j >= 0; --j) {
      const std::size_t s = static_cast<std::size_t>(j);
      if (integral_clamped_) gi = integral_mask_[s].cwiseProduct(gi);  // onto the unclamped e_int_{j+1}
      Scalar* grad_gains = gradient + (schedule_ == GainSchedule::kPerStep ? j * gains_ : 0);
      const Scalar* gains = gains_of(values, j);
      // dC / d(the quadrature's increment q_j): gi, or Ki_j .* gi where I integrates Ki q.
      State gq = gi;
      if (gain_weighted_) {
        for (int i = 0; i < m(); ++i) {
          gq(i) = gains[m() + i] * gi(i);
          grad_gains[m() + i] += gi(i) * increment_[s](i);
        }
      }
      const State g_difference = raw_share * inv_dt * gd;  // dC / d(dz(e_{j+1}) - dz(e_j))
      State gy, gxj;
      if (deadband_any_) {
        gy = gx - mask_[s + 1].cwiseProduct(g_difference) - w_end_ * end_mask_[s].cwiseProduct(gq);
        gxj = mask_[s].cwiseProduct(g_difference - w_start_ * gq);
      } else {
        gy = gx - g_difference - w_end_ * gq;
        gxj = g_difference - w_start_ * gq;
      }
      InputVector gu = InputVector::Zero(m());
      pull_back(s, dt_, gy, jacobian_end_[s], trace_end_[s], gxj, gu);
      if (simpson) {
        const State gm = deadband_any_ ? State(-w_mid_ * mid_mask_[s].cwiseProduct(gq)) : State(-w_mid_ * gq);
        pull_back(s, Scalar(0.5) * dt_, gm, jacobian_mid_[s], trace_mid_[s], gxj, gu);
      }
      State gij = gi;
      State gdj = filter_ * gd;
      gxj -= dt_ * error_cost_half_gradient(q_, e_[s]);
      gu += dt_ * r_.cwiseProduct(u_[s]);
      if (rate_active_) {
        gu += dt_ * rate_weight_.cwiseProduct(u_[s] - (j == 0 ? u_previous_ : u_[s - 1]));
        if (j + 1 < horizon_) gu -= dt_ * rate_weight_.cwiseProduct(u_[s + 1] - u_[s]);
      }
      if (back_calculation_) {
        for (int i = 0; i < m(); ++i) gu(i) += back_gain_[s](i) * gi(i);
      }
      InputVector gv = gu;  // dC/dw_j, then dC/dv_j
      if (rate_limited_) {
        gu += gu_next;
        gv = rate_slope_[s].cwiseProduct(gu);
        gu_next = gu - gv;  // (1 - rs_j) dC/du_j
      }
      gv = slope_[s].cwiseProduct(gv);
      if (back_calculation_) {
        for (int i = 0; i < m(); ++i) {
          const Scalar k = back_gain_[s](i);
          if (k == Scalar(0)) continue;
          gv(i) -= k * gi(i);
          if (!gain_weighted_) grad_gains[m() + i] -= gi(i) * k * (u_[s](i) - v_[s](i)) / gains[m() + i];
        }
      }
      ErrorVector g_error = ErrorVector::Zero(3 * n());
      for (int a = 0; a < gains_; ++a) {
        if (weights_integral(a)) {
          g_error(col(a)) += gv(row(a));  // v_j = ... + I_j: no Ki in v_j
          continue;
        }
        grad_gains[a] += gv(row(a)) * error_[s](col(a));
        g_error(col(a)) += gains[a] * gv(row(a));
      }
      if (deadband_any_) {
        gxj -= mask_[s].cwiseProduct(g_error.template head<N>(n()));
      } else {
        gxj -= g_error.template head<N>(n());
      }
      gij += g_error.template segment<N>(n(), n());
      gdj += g_error.template segment<N>(2 * n(), n());
      gx = gxj;
      gi = gij;
      gd = gdj;
    }
    // Theta: once per gain vector (held gains count it horizon times).
    std::array<Scalar, static_cast<std::size_t>(kMaxGains)> dtheta{};
    const int vectors = gain_vectors();
    const Scalar repeat = schedule_ == GainSchedule::kPerStep ? Scalar(1) : Scalar(horizon_);
    for (int k = 0; k < vectors; ++k) {
      regularizer(values + k * gains_, inverse_rho, dtheta.data());
      for (int a = 0; a < gains_; ++a) gradient[k * gains_ + a] += mu_ * repeat * dtheta[static_cast<std::size_t>(a)];
    }
    for (int k = 1; smoothness_ != Scalar(0) && k < vectors; ++k) {
      for (int a = 0; a < gains_; ++a) {
        const Scalar d = Scalar(2) * smoothness_ * (values[k * gains_ + a] - values[(k - 1) * gains_ + a]);
        gradient[k * gains_ + a] += d;
        gradient[(k - 1) * gains_ + a] -= d;
      }
    }
  }

  // phi at z; with the gradient also what the adjoint needs: the Jacobian, or the trace for a
  // vector-Jacobian product.
  void evaluate_model(const typename Model::Input& z, typename Model::Output& y, bool with_gradient,
                      typename Model::Jacobian& jacobian, Trace& trace) noexcept {
    if (!with_gradient) {
      model_->forward(z, y, workspace_);
      return;
    }
    if constexpr (kHasVjp) {
      if (use_vjp_) {
        model_->forward_traced(z, y, trace, workspace_);
        return;
      }
    }
    (void)trace;
    model_->forward_and_jacobian(z, y, jacobian, workspace_);
  }

  // Adds (d phi / d x0)^T g to gx and (d phi / d u)^T g to gu for the evaluation at
  // z = [t, x_j, u_j].
  void pull_back(std::size_t j, Scalar t, const State& g, const typename Model::Jacobian& jacobian, const Trace& trace,
                 State& gx, InputVector& gu) const noexcept {
    if constexpr (kHasVjp) {
      if (use_vjp_) {
        typename Model::Input z(1 + n() + m());
        z(0) = t;
        z.template segment<N>(1, n()) = x_[j];
        z.template segment<M>(1 + n(), m()) = u_[j];
        typename Model::Input gz(1 + n() + m());
        model_->vector_jacobian_product(z, trace, g, gz);
        gx += gz.template segment<N>(1, n());
        gu += gz.template segment<M>(1 + n(), m());
        return;
      }
    }
    (void)trace;
    gx.noalias() += jacobian.template block<N, N>(0, 1, n(), n()).transpose() * g;
    gu.noalias() += jacobian.template block<N, M>(0, 1 + n(), n(), m()).transpose() * g;
  }

  const Model* model_ = nullptr;
  int n_ = N == Eigen::Dynamic ? 0 : N;
  int m_ = M == Eigen::Dynamic ? 0 : M;
  bool use_vjp_ = false;
  Constraint constraint_{};
  typename Model::Workspace workspace_;
  GainSchedule schedule_ = GainSchedule::kHeld;
  int horizon_ = 1;
  int gains_ = 0;
  Scalar dt_ = Scalar(0.2);
  State q_;
  State q_terminal_;
  State penalty_width_;  // error_penalty_width; 0: quadratic
  bool penalty_any_ = false;
  InputVector r_;
  Scalar mu_ = Scalar(1);
  InputVector rate_weight_;
  bool rate_active_ = false;
  Scalar smoothness_ = Scalar(0);
  InputVector u_previous_;
  InputVector feedforward_;
  State bias_;
  State p_setpoint_off_;  // 1 - b
  State d_setpoint_off_;  // 1 - c
  bool setpoint_weighted_ = false;
  Scalar filter_ = Scalar(0);  // a of the derivative filter
  StateFlags wrap_;  // revolute coordinates
  bool wrap_any_ = false;
  State deadband_;  // error deadband per coordinate
  bool deadband_any_ = false;
  State integral_lower_;  // the error integral's box (+-inf: none)
  State integral_upper_;
  bool integral_clamped_ = false;
  bool gain_weighted_ = false;  // IntegralForm::kGainWeighted (kPerCoordinate)
  InputVector rate_limit_;  // r of |u_j - u_{j-1}| <= r (+inf: none)
  InputVector rate_scale_;  // s of the smooth rate clip: saturation_width * r
  bool rate_limited_ = false;
  bool back_calculation_ = false;
  Scalar tracking_rate_ = Scalar(0);  // dT / T_t
  std::array<Scalar, static_cast<std::size_t>(kMaxGains)> gain_centre_{};
  std::array<Scalar, static_cast<std::size_t>(kMaxGains)> theta_weight_{};  // 1 / s_a^2 of Theta
  Quadrature quadrature_ = Quadrature::kTrapezoid;
  InputSaturation saturation_ = InputSaturation::kSmooth;
  InputVector input_lower_;
  InputVector input_upper_;
  InputVector saturation_scale_;
  Scalar w_start_ = Scalar(0), w_mid_ = Scalar(0), w_end_ = Scalar(0);
  std::array<int, static_cast<std::size_t>(kMaxGains)> row_{};
  std::array<int, static_cast<std::size_t>(kMaxGains)> col_{};

  ReferenceColumns reference_;
  std::array<State, MaxHorizon + 1> x_{};
  std::array<State, MaxHorizon + 1> e_{};
  std::array<State, MaxHorizon + 1> ei_{};
  std::array<State, MaxHorizon + 1> ed_{};
  std::array<State, MaxHorizon + 1> pe_{};    // dz(e_j) (with a deadband)
  std::array<State, MaxHorizon + 1> mask_{};  // dz'(e_j): 0 inside the band, 1 outside
  std::array<State, MaxHorizon> end_mask_{};  // dz' of the quadrature's r_j - x_{j+1}
  std::array<State, MaxHorizon> mid_mask_{};  // dz' of its midpoint (Simpson)
  std::array<State, MaxHorizon> increment_{};  // kGainWeighted: the quadrature's q_j, before Ki
  std::array<State, MaxHorizon> integral_mask_{};  // 1 where e_int_{j+1} is inside its box, 0 where clamped
  std::array<ErrorVector, MaxHorizon> error_{};
  std::array<InputVector, MaxHorizon> v_{};
  std::array<InputVector, MaxHorizon> u_{};
  std::array<InputVector, MaxHorizon> slope_{};
  std::array<InputVector, MaxHorizon> rate_slope_{};  // rs_j
  std::array<InputVector, MaxHorizon> back_gain_{};   // k_j of the back-calculation
  std::array<typename Model::Jacobian, MaxHorizon> jacobian_end_{};
  std::array<typename Model::Jacobian, MaxHorizon> jacobian_mid_{};
  std::array<Trace, MaxHorizon> trace_end_{};
  std::array<Trace, MaxHorizon> trace_mid_{};
};

}  // namespace detail
}  // namespace pinnpid
