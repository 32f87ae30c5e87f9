// The MPC baselines: problem (P3) of the paper (NKFB22's method), direct optimisation of the
// ZOH input sequence u_0..u_{T-1} in U on a model's self-loop, solved by Ipopt (interior point,
// limited-memory BFGS Hessian) with the exact gradient from the model Jacobians (adjoint):
//   min  sum_j dT/2 (e_j'Q e_j + u_j'R u_j) + 1/2 e_T'Q_T e_T,  x_{j+1} = phi(dT, x_j, u_j).
// With a PINN as the model this is `pinn-mpc`; with PlantFlow (the plant's own equations),
// `nominal-mpc`. Warm-started from the previous solution shifted by one step. Not real-time
// code: it allocates and may throw.
#pragma once

#include <IpIpoptApplication.hpp>
#include <IpTNLP.hpp>

#include <chrono>
#include <cmath>
#include <stdexcept>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "pinnpid/detail/model_sizes.hpp"

namespace pinnpid::scenarios {

struct InputSequenceMpcSettings {
  int horizon = 20;
  double dt = 0.2;
  Eigen::VectorXd state_weight;     // Q diagonal
  Eigen::VectorXd terminal_weight;  // Q_T diagonal
  Eigen::VectorXd input_weight;     // R diagonal
  Eigen::VectorXd input_lower, input_upper;
  int max_iterations = 200;
  double tolerance = 1e-8;
  double budget_us = 0.0;  // Ipopt's max_cpu_time; 0: none
};

struct InputSequenceMpcResult {
  Eigen::VectorXd input;
  double cost = 0.0;
  int iterations = 0;
  double compute_us = 0.0;
  std::string status;
};

template <class Model>
class InputSequenceMpc {
 public:
  using Scalar = typename Model::Scalar;

  InputSequenceMpc(const Model& model, InputSequenceMpcSettings settings)
      : model_(&model),
        n_(pinnpid::detail::ModelSizes<Model>::states(model)),
        m_(pinnpid::detail::ModelSizes<Model>::inputs(model)),
        settings_(std::move(settings)),
        app_(IpoptApplicationFactory()) {
    app_->Options()->SetStringValue("hessian_approximation", "limited-memory");
    app_->Options()->SetNumericValue("tol", settings_.tolerance);
    app_->Options()->SetIntegerValue("max_iter", settings_.max_iterations);
    app_->Options()->SetIntegerValue("print_level", 0);
    app_->Options()->SetStringValue("sb", "yes");
    app_->Options()->SetStringValue("mu_strategy", "adaptive");
    if (settings_.budget_us > 0.0) app_->Options()->SetNumericValue("max_cpu_time", 1e-6 * settings_.budget_us);
    if (app_->Initialize() != Ipopt::Solve_Succeeded) throw std::runtime_error("Ipopt failed to initialise");
    const int count = settings_.horizon * m_;
    inputs_.assign(static_cast<std::size_t>(count), 0.0);
    for (int j = 0; j < settings_.horizon; ++j) {
      for (int i = 0; i < m_; ++i) inputs_[static_cast<std::size_t>(j * m_ + i)] = 0.5 * (settings_.input_lower(i) + settings_.input_upper(i));
    }
  }

  // One control step from the measured state x with reference columns 0..horizon.
  InputSequenceMpcResult step(const Eigen::VectorXd& x, const Eigen::MatrixXd& reference) {
    // Warm start: shift by one interval, repeat the last input.
    for (int j = 0; j + 1 < settings_.horizon; ++j) {
      for (int i = 0; i < m_; ++i) inputs_[static_cast<std::size_t>(j * m_ + i)] = inputs_[static_cast<std::size_t>((j + 1) * m_ + i)];
    }
    return solve(x, reference);
  }

  // The open-loop problem from x, started from `initial` (horizon * m inputs) instead of the
  // warm start; predicted_state() then holds the solution's trajectory.
  InputSequenceMpcResult solve_from(const Eigen::VectorXd& x, const Eigen::MatrixXd& reference,
                                    const std::vector<double>& initial) {
    if (initial.size() != inputs_.size()) throw std::invalid_argument("solve_from: wrong number of initial inputs");
    inputs_ = initial;
    return solve(x, reference);
  }

  // State j = 0..horizon of the trajectory of the last solution.
  Eigen::VectorXd predicted_state(int j) const { return states_.at(static_cast<std::size_t>(j)).template cast<double>(); }
  const std::vector<double>& inputs() const noexcept { return inputs_; }

 private:
  InputSequenceMpcResult solve(const Eigen::VectorXd& x, const Eigen::MatrixXd& reference) {
    const auto start = std::chrono::steady_clock::now();
    x0_ = x;
    reference_ = reference;
    Ipopt::SmartPtr<Problem> problem = new Problem(*this);
    const Ipopt::ApplicationReturnStatus status = app_->OptimizeTNLP(problem);
    InputSequenceMpcResult result;
    result.iterations = problem->iterations;
    switch (status) {
      case Ipopt::Solve_Succeeded: result.status = "converged"; break;
      case Ipopt::Solved_To_Acceptable_Level: result.status = "acceptable"; break;
      case Ipopt::Maximum_Iterations_Exceeded: result.status = "iteration_limit"; break;
      case Ipopt::Maximum_CpuTime_Exceeded: result.status = "budget_exhausted"; break;
      default: result.status = "solver_failure"; break;
    }
    bool finite = problem->has_solution;
    for (double v : problem->solution) finite = finite && std::isfinite(v);
    if (finite) inputs_ = problem->solution;  // else keep the shifted warm start
    result.input.resize(m_);
    for (int i = 0; i < m_; ++i) {
      const double v = inputs_[static_cast<std::size_t>(i)];
      result.input(i) = std::fmin(std::fmax(std::isfinite(v) ? v : 0.0, settings_.input_lower(i)), settings_.input_upper(i));
    }
    result.cost = cost(inputs_.data(), nullptr);
    result.compute_us = std::chrono::duration<double, std::micro>(std::chrono::steady_clock::now() - start).count();
    return result;
  }

 public:
  // The (P3) cost of an input sequence (horizon * m values, input j at [j m, (j+1) m)), and its
  // gradient by the adjoint sweep when `gradient` is not null.
  double cost(const double* u, double* gradient) {
    typename Model::Input z(1 + n_ + m_);
    typename Model::Output y(n_);
    const int T = settings_.horizon;
    states_.resize(static_cast<std::size_t>(T + 1));
    jacobians_.resize(static_cast<std::size_t>(T));
    states_[0] = x0_.template cast<Scalar>();
    double c = 0.0;
    for (int j = 0; j < T; ++j) {
      z(0) = Scalar(settings_.dt);
      z.segment(1, n_) = states_[static_cast<std::size_t>(j)];
      for (int i = 0; i < m_; ++i) z(1 + n_ + i) = Scalar(u[j * m_ + i]);
      if (gradient) {
        model_->forward_and_jacobian(z, y, jacobians_[static_cast<std::size_t>(j)], workspace_);
      } else {
        model_->forward(z, y, workspace_);
      }
      states_[static_cast<std::size_t>(j) + 1] = y;
      const Eigen::VectorXd e = reference_.col(j) - states_[static_cast<std::size_t>(j)].template cast<double>();
      c += 0.5 * settings_.dt * e.dot(settings_.state_weight.cwiseProduct(e));
      for (int i = 0; i < m_; ++i) c += 0.5 * settings_.dt * settings_.input_weight(i) * u[j * m_ + i] * u[j * m_ + i];
    }
    const Eigen::VectorXd e_end = reference_.col(T) - states_[static_cast<std::size_t>(T)].template cast<double>();
    c += 0.5 * e_end.dot(settings_.terminal_weight.cwiseProduct(e_end));
    if (gradient) {
      Eigen::VectorXd gx = -settings_.terminal_weight.cwiseProduct(e_end);
      for (int j = T - 1; j >= 0; --j) {
        const auto& J = jacobians_[static_cast<std::size_t>(j)];
        const Eigen::MatrixXd A = J.block(0, 1, n_, n_).template cast<double>();
        const Eigen::MatrixXd B = J.block(0, 1 + n_, n_, m_).template cast<double>();
        const Eigen::VectorXd gu = B.transpose() * gx;
        for (int i = 0; i < m_; ++i) gradient[j * m_ + i] = gu(i) + settings_.dt * settings_.input_weight(i) * u[j * m_ + i];
        const Eigen::VectorXd e = reference_.col(j) - states_[static_cast<std::size_t>(j)].template cast<double>();
        gx = A.transpose() * gx - settings_.dt * settings_.state_weight.cwiseProduct(e);
      }
    }
    return c;
  }

 private:
  class Problem : public Ipopt::TNLP {
   public:
    explicit Problem(InputSequenceMpc& mpc) : mpc_(mpc) {}
    std::vector<double> solution;
    bool has_solution = false;
    int iterations = 0;

    bool get_nlp_info(Ipopt::Index& n, Ipopt::Index& m, Ipopt::Index& nnz_jac_g, Ipopt::Index& nnz_h_lag,
                      IndexStyleEnum& index_style) override {
      n = mpc_.settings_.horizon * mpc_.m_;
      m = 0;
      nnz_jac_g = 0;
      nnz_h_lag = 0;
      index_style = C_STYLE;
      return true;
    }
    bool get_bounds_info(Ipopt::Index n, Ipopt::Number* x_l, Ipopt::Number* x_u, Ipopt::Index, Ipopt::Number*,
                         Ipopt::Number*) override {
      for (Ipopt::Index k = 0; k < n; ++k) {
        x_l[k] = mpc_.settings_.input_lower(k % mpc_.m_);
        x_u[k] = mpc_.settings_.input_upper(k % mpc_.m_);
      }
      return true;
    }
    bool get_starting_point(Ipopt::Index n, bool, Ipopt::Number* x, bool, Ipopt::Number*, Ipopt::Number*, Ipopt::Index,
                            bool, Ipopt::Number*) override {
      for (Ipopt::Index k = 0; k < n; ++k) x[k] = mpc_.inputs_[static_cast<std::size_t>(k)];
      return true;
    }
    bool eval_f(Ipopt::Index, const Ipopt::Number* x, bool, Ipopt::Number& value) override {
      value = mpc_.cost(x, nullptr);
      return std::isfinite(value);
    }
    bool eval_grad_f(Ipopt::Index, const Ipopt::Number* x, bool, Ipopt::Number* gradient) override {
      mpc_.cost(x, gradient);
      return true;
    }
    bool eval_g(Ipopt::Index, const Ipopt::Number*, bool, Ipopt::Index, Ipopt::Number*) override { return true; }
    bool eval_jac_g(Ipopt::Index, const Ipopt::Number*, bool, Ipopt::Index, Ipopt::Index, Ipopt::Index*,
                    Ipopt::Index*, Ipopt::Number*) override {
      return true;
    }
    bool intermediate_callback(Ipopt::AlgorithmMode, Ipopt::Index iter, Ipopt::Number, Ipopt::Number, Ipopt::Number,
                               Ipopt::Number, Ipopt::Number, Ipopt::Number, Ipopt::Number, Ipopt::Number,
                               Ipopt::Index, const Ipopt::IpoptData*, Ipopt::IpoptCalculatedQuantities*) override {
      iterations = iter;
      return true;
    }
    void finalize_solution(Ipopt::SolverReturn, Ipopt::Index n, const Ipopt::Number* x, const Ipopt::Number*,
                           const Ipopt::Number*, Ipopt::Index, const Ipopt::Number*, const Ipopt::Number*,
                           Ipopt::Number, const Ipopt::IpoptData*, Ipopt::IpoptCalculatedQuantities*) override {
      solution.assign(x, x + n);
      has_solution = true;
    }

   private:
    InputSequenceMpc& mpc_;
  };

  const Model* model_;
  int n_, m_;  // state and input sizes
  InputSequenceMpcSettings settings_;
  Ipopt::SmartPtr<Ipopt::IpoptApplication> app_;
  std::vector<double> inputs_;
  Eigen::VectorXd x0_;
  Eigen::MatrixXd reference_;
  std::vector<typename Model::Output> states_;
  std::vector<typename Model::Jacobian> jacobians_;
  typename Model::Workspace workspace_;
};

}  // namespace pinnpid::scenarios
