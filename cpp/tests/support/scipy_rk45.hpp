// A transcription of scipy.integrate.solve_ivp(fun, [0, t_end], y0, method="RK45",
// t_eval=...) for tests: Dormand-Prince 5(4) with scipy's initial step selection
// (select_initial_step), step-size control (SAFETY 0.9, factors 0.2 .. 10, RMS error norm) and
// quartic dense output at t_eval. NKFB22 generated their labels with exactly this at its
// defaults (rtol 1e-3, atol 1e-6), so running it on our right-hand side reproduces the labels to
// rounding: a far sharper test of "our model is their model" than the ~1e-3 at which an
// accurate solution can match those labels.
#pragma once

#include <Eigen/Core>

#include <algorithm>
#include <cmath>
#include <limits>
#include <stdexcept>
#include <vector>

namespace pinnpid::test_support {

struct Rk45Result {
  Eigen::MatrixXd states;  // rows = t_eval
  long rhs_evals = 0;
  long steps = 0;
};

// rhs(t, y) -> Eigen::VectorXd. t_eval nondecreasing in [0, t_end].
template <class Rhs>
Rk45Result scipy_rk45(const Rhs& rhs, const Eigen::VectorXd& y0, double t_end,
                      const std::vector<double>& t_eval, double rtol = 1e-3,
                      double atol = 1e-6) {
  constexpr int kStages = 6;
  static const double C[kStages] = {0.0, 1.0 / 5, 3.0 / 10, 4.0 / 5, 8.0 / 9, 1.0};
  static const double A[kStages][kStages - 1] = {
      {0, 0, 0, 0, 0},
      {1.0 / 5, 0, 0, 0, 0},
      {3.0 / 40, 9.0 / 40, 0, 0, 0},
      {44.0 / 45, -56.0 / 15, 32.0 / 9, 0, 0},
      {19372.0 / 6561, -25360.0 / 2187, 64448.0 / 6561, -212.0 / 729, 0},
      {9017.0 / 3168, -355.0 / 33, 46732.0 / 5247, 49.0 / 176, -5103.0 / 18656}};
  static const double B[kStages] = {35.0 / 384,   0.0, 500.0 / 1113, 125.0 / 192,
                                    -2187.0 / 6784, 11.0 / 84};
  static const double E[kStages + 1] = {-71.0 / 57600,   0.0,           71.0 / 16695,
                                        -71.0 / 1920,    17253.0 / 339200, -22.0 / 525,
                                        1.0 / 40};
  static const double P[kStages + 1][4] = {
      {1, -8048581381.0 / 2820520608, 8663915743.0 / 2820520608, -12715105075.0 / 11282082432},
      {0, 0, 0, 0},
      {0, 131558114200.0 / 32700410799, -68118460800.0 / 10900136933,
       87487479700.0 / 32700410799},
      {0, -1754552775.0 / 470086768, 14199869525.0 / 1410260304, -10690763975.0 / 1880347072},
      {0, 127303824393.0 / 49829197408, -318862633887.0 / 49829197408,
       701980252875.0 / 199316789632},
      {0, -282668133.0 / 205662961, 2019193451.0 / 616988883, -1453857185.0 / 822651844},
      {0, 40617522.0 / 29380423, -110615467.0 / 29380423, 69997945.0 / 29380423}};
  constexpr double kSafety = 0.9, kMinFactor = 0.2, kMaxFactor = 10.0;
  constexpr double kErrorExponent = -1.0 / 5.0;  // error estimator order 4
  const double eps = std::numeric_limits<double>::epsilon();
  rtol = std::max(rtol, 100 * eps);

  const Eigen::Index n = y0.size();
  const auto rms = [n](const Eigen::VectorXd& v) { return v.norm() / std::sqrt(double(n)); };
  Rk45Result result;
  result.states.resize(static_cast<Eigen::Index>(t_eval.size()), n);
  const auto call = [&](double t, const Eigen::VectorXd& y) -> Eigen::VectorXd {
    ++result.rhs_evals;
    return rhs(t, y);
  };

  double t = 0.0;
  Eigen::VectorXd y = y0;
  Eigen::VectorXd f = call(t, y);
  // select_initial_step
  double h_abs;
  {
    const double interval = std::abs(t_end);
    const Eigen::VectorXd scale = (atol + y.array().abs() * rtol).matrix();
    const double d0 = rms(y.cwiseQuotient(scale));
    const double d1 = rms(f.cwiseQuotient(scale));
    double h0 = (d0 < 1e-5 || d1 < 1e-5) ? 1e-6 : 0.01 * d0 / d1;
    h0 = std::min(h0, interval);
    const Eigen::VectorXd y1 = y + h0 * f;
    const Eigen::VectorXd f1 = call(t + h0, y1);
    const double d2 = rms((f1 - f).cwiseQuotient(scale)) / h0;
    const double h1 = (d1 <= 1e-15 && d2 <= 1e-15) ? std::max(1e-6, h0 * 1e-3)
                                                   : std::pow(0.01 / std::max(d1, d2), 1.0 / 5);
    h_abs = std::min({100 * h0, h1, interval});
  }

  Eigen::MatrixXd K(n, kStages + 1);  // stages in columns
  std::size_t next_output = 0;
  while (t < t_end) {
    const double min_step = 10 * std::abs(std::nextafter(t, INFINITY) - t);
    if (h_abs < min_step) h_abs = min_step;
    bool accepted = false, rejected = false;
    double h = 0.0, t_new = t;
    Eigen::VectorXd y_new, f_new;
    while (!accepted) {
      if (h_abs < min_step) throw std::runtime_error("scipy_rk45: step size too small");
      t_new = t + h_abs;
      if (t_new - t_end > 0) t_new = t_end;
      h = t_new - t;
      h_abs = std::abs(h);
      K.col(0) = f;
      for (int s = 1; s < kStages; ++s) {
        Eigen::VectorXd dy = Eigen::VectorXd::Zero(n);
        for (int j = 0; j < s; ++j) dy += K.col(j) * A[s][j];
        K.col(s) = call(t + C[s] * h, y + dy * h);
      }
      Eigen::VectorXd increment = Eigen::VectorXd::Zero(n);
      for (int j = 0; j < kStages; ++j) increment += K.col(j) * B[j];
      y_new = y + h * increment;
      f_new = call(t + h, y_new);
      K.col(kStages) = f_new;
      const Eigen::VectorXd scale =
          (atol + y.array().abs().max(y_new.array().abs()) * rtol).matrix();
      Eigen::VectorXd error = Eigen::VectorXd::Zero(n);
      for (int j = 0; j <= kStages; ++j) error += K.col(j) * E[j];
      const double error_norm = rms((error * h).cwiseQuotient(scale));
      if (error_norm < 1) {
        double factor = error_norm == 0
                            ? kMaxFactor
                            : std::min(kMaxFactor, kSafety * std::pow(error_norm, kErrorExponent));
        if (rejected) factor = std::min(1.0, factor);
        h_abs *= factor;
        accepted = true;
      } else {
        h_abs *= std::max(kMinFactor, kSafety * std::pow(error_norm, kErrorExponent));
        rejected = true;
      }
    }
    ++result.steps;
    // Dense output on (t, t_new] (and t_eval == t at the very start), as solve_ivp does.
    Eigen::MatrixXd Q = Eigen::MatrixXd::Zero(n, 4);
    for (int j = 0; j <= kStages; ++j) {
      for (int p = 0; p < 4; ++p) Q.col(p) += K.col(j) * P[j][p];
    }
    while (next_output < t_eval.size() && t_eval[next_output] <= t_new) {
      const double x = (t_eval[next_output] - t) / h;
      const Eigen::Vector4d powers(x, x * x, x * x * x, x * x * x * x);
      result.states.row(static_cast<Eigen::Index>(next_output)) =
          (y + h * (Q * powers)).transpose();
      ++next_output;
    }
    t = t_new;
    y = y_new;
    f = f_new;
  }
  return result;
}

}  // namespace pinnpid::test_support
