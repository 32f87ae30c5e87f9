// The plant models themselves: right-hand sides against an independent transcription of
// REFERENCE.md section 3, analytic Jacobians against central finite differences (every mode of
// the hybrid description too), the stick/slip algebra, energy, float instantiation, parameters.
#include <gtest/gtest.h>

#include <Eigen/Dense>

#include <cmath>
#include <random>
#include <set>
#include <string>

#include "pinnpid/plants/mass_spring_damper.hpp"
#include "pinnpid/plants/named_parameters.hpp"
#include "pinnpid/plants/two_link_manipulator.hpp"
#include "pinnpid/sim/ode_model.hpp"

namespace {

using pinnpid::MassSpringDamper;
using pinnpid::TwoLinkManipulator;
using pinnpid::TwoLinkManipulatorParams;
using Manipulator = TwoLinkManipulator<double>;

// REFERENCE.md section 3, retyped on purpose: a typo in the header's constants or formula
// shows up as a mismatch here.
Eigen::Vector4d reference_manipulator_rhs(const Eigen::Vector4d& x, const Eigen::Vector2d& u) {
  const double g = 9.80665, J = 0.00005267, i = 161, h = 0.3107549862;
  const double a = x(0), b = x(1), da = x(2), db = x(3);
  Eigen::Matrix2d M;
  M(0, 0) = J * i * i + 0.6215099724 * std::cos(b) + 0.9560375168565;
  M(0, 1) = J * i + 0.3107549862 * std::cos(b) + 0.6608899068565;
  M(1, 0) = M(0, 1);
  M(1, 1) = J * i * i + 0.6608899068565;
  const double k1 = -h * std::sin(b) * (2 * da * db + db * db);
  const double k2 = h * std::sin(b) * da * da;
  const double sign_db = db > 0 ? 1.0 : (db < 0 ? -1.0 : 0.0);
  const double F1 = 3.924 * std::tanh(5 * da) + 10.838 * std::tanh(10 * da) +
                    2.236 * std::tanh(20 * da) + 76.556 * da;
  const double F2 = 0.368 * std::tanh(5 * db) + 0.368 * std::tanh(10 * db) +
                    8.342 * std::tanh(100 * db) + 0.492 * sign_db + 56.231 * db;
  const double q1 = g * (1.626138 * std::sin(a) + 1.72641659 * std::sin(a + b)) - F1;
  const double q2 = g * 1.72641659 * std::sin(a + b) - F2;
  const Eigen::Vector2d rhs = Eigen::Vector2d(-k1 + q1, -k2 + q2) + 161.0 * u;
  const Eigen::Vector2d ddq = M.inverse() * rhs;
  return Eigen::Vector4d(da, db, ddq(0), ddq(1));
}

template <class Function, int N>
Eigen::Matrix<double, Eigen::Dynamic, N> central_difference(const Function& function,
                                                            const Eigen::Matrix<double, N, 1>& at,
                                                            double step) {
  const auto f0 = function(at);
  Eigen::Matrix<double, Eigen::Dynamic, N> jacobian(f0.size(), N);
  for (int j = 0; j < N; ++j) {
    Eigen::Matrix<double, N, 1> plus = at, minus = at;
    plus(j) += step;
    minus(j) -= step;
    jacobian.col(j) = (function(plus) - function(minus)) / (2 * step);
  }
  return jacobian;
}

// Entrywise |analytic - fd| <= tolerance * (1 + |fd|).
::testing::AssertionResult jacobians_match(const Eigen::MatrixXd& analytic,
                                           const Eigen::MatrixXd& fd, double tolerance) {
  for (Eigen::Index r = 0; r < analytic.rows(); ++r) {
    for (Eigen::Index c = 0; c < analytic.cols(); ++c) {
      if (std::abs(analytic(r, c) - fd(r, c)) > tolerance * (1 + std::abs(fd(r, c)))) {
        return ::testing::AssertionFailure()
               << "entry (" << r << ", " << c << "): analytic " << analytic(r, c) << ", fd "
               << fd(r, c) << "\nanalytic =\n"
               << analytic << "\nfd =\n"
               << fd;
      }
    }
  }
  return ::testing::AssertionSuccess();
}

Eigen::Vector4d random_state(std::mt19937_64& rng) {
  const auto box = Manipulator::state_box();
  Eigen::Vector4d x;
  for (int j = 0; j < 4; ++j) {
    x(j) = std::uniform_real_distribution<double>(box.lower(j), box.upper(j))(rng);
  }
  return x;
}

Eigen::Vector2d random_input(std::mt19937_64& rng) {
  std::uniform_real_distribution<double> input(-0.5, 0.5);
  return Eigen::Vector2d(input(rng), input(rng));
}

constexpr double kFdStep = 1e-6;
constexpr double kFdTolerance = 1e-6;

TEST(MassSpringDamper, RightHandSideAndJacobians) {
  const pinnpid::MassSpringDamperParams params{2.0, 0.3, 5.0};
  const MassSpringDamper<double> plant(params);
  std::mt19937_64 rng(11);
  std::uniform_real_distribution<double> uniform(-2.0, 2.0);
  for (int trial = 0; trial < 50; ++trial) {
    const Eigen::Vector2d x(uniform(rng), uniform(rng));
    const Eigen::Matrix<double, 1, 1> u(uniform(rng));
    const Eigen::Vector2d xdot = plant.f(x, u);
    EXPECT_DOUBLE_EQ(xdot(0), x(1));
    EXPECT_NEAR(xdot(1), (-0.3 * x(1) - 5.0 * x(0) + u(0)) / 2.0, 1e-15);
    const auto fx = [&](const Eigen::Vector2d& s) -> Eigen::VectorXd { return plant.f(s, u); };
    const auto fu = [&](const Eigen::Matrix<double, 1, 1>& v) -> Eigen::VectorXd {
      return plant.f(x, v);
    };
    EXPECT_TRUE(jacobians_match(plant.dfdx(x, u), central_difference(fx, x, kFdStep),
                                kFdTolerance));
    EXPECT_TRUE(jacobians_match(plant.dfdu(x, u), central_difference(fu, u, kFdStep),
                                kFdTolerance));
  }
  EXPECT_STREQ(MassSpringDamper<>::name(), "msd");
  const auto state_box = MassSpringDamper<>::state_box();
  EXPECT_EQ(state_box.lower, Eigen::Vector2d(-2, -1));
  EXPECT_EQ(state_box.upper, Eigen::Vector2d(2, 1));
  EXPECT_EQ(MassSpringDamper<>::input_box().lower(0), -1.0);
  EXPECT_EQ(MassSpringDamper<>::input_box().upper(0), 1.0);
  const MassSpringDamper<> defaults;
  EXPECT_EQ(defaults.params().mass, 1.0);
  EXPECT_EQ(defaults.params().damping, 0.5);
  EXPECT_EQ(defaults.params().stiffness, 1.0);
  const auto named = named_values(defaults.params());
  ASSERT_EQ(named.size(), 3u);
  EXPECT_EQ(named[0].first, "mass");
  EXPECT_EQ(named[1].first, "damping");
  EXPECT_EQ(named[2].first, "stiffness");
}

TEST(Box, ContainsAndClamp) {
  const auto box = Manipulator::input_box();
  EXPECT_TRUE(box.contains(Eigen::Vector2d(0.5, -0.5)));
  EXPECT_FALSE(box.contains(Eigen::Vector2d(0.5000001, 0.0)));
  EXPECT_EQ(box.clamp(Eigen::Vector2d(0.7, -0.2)), Eigen::Vector2d(0.5, -0.2));
  EXPECT_EQ(box.clamp(Eigen::Vector2d(-3.0, 9.0)), Eigen::Vector2d(-0.5, 0.5));
  const auto state_box = Manipulator::state_box();
  EXPECT_DOUBLE_EQ(state_box.upper(0), M_PI);
  EXPECT_DOUBLE_EQ(state_box.lower(1), -M_PI);
  EXPECT_EQ(state_box.upper(2), 2.5);
  EXPECT_EQ(state_box.lower(3), -2.5);
}

TEST(TwoLinkManipulator, RightHandSideMatchesReference) {
  const Manipulator plant;
  std::mt19937_64 rng(1);
  double worst = 0;
  for (int trial = 0; trial < 2000; ++trial) {
    Eigen::Vector4d x = random_state(rng);
    if (trial % 10 == 0) x(3) = 0.0;  // numpy's sign(0) = 0
    if (trial % 10 == 1) x(3) = 1e-3 * (x(3) > 0 ? 1 : -1);  // the stiff tanh(100 db) region
    const Eigen::Vector2d u = random_input(rng);
    const Eigen::Vector4d expected = reference_manipulator_rhs(x, u);
    const Eigen::Vector4d actual = plant.f(x, u);
    worst = std::max(worst, ((actual - expected).array().abs() /
                             (1.0 + expected.array().abs())).maxCoeff());
  }
  EXPECT_LT(worst, 1e-13);
  EXPECT_STREQ(Manipulator::name(), "manipulator");
}

TEST(TwoLinkManipulator, JacobiansMatchFiniteDifferences) {
  const Manipulator plant;
  std::mt19937_64 rng(2);
  for (int trial = 0; trial < 500; ++trial) {
    Eigen::Vector4d x = random_state(rng);
    if (trial % 5 == 0) x(3) = (x(3) > 0 ? 1 : -1) * 4e-3;  // where tanh(100 db) is steep
    if (std::abs(x(3)) < 100 * kFdStep) continue;  // the stencil would straddle the sign jump
    const Eigen::Vector2d u = random_input(rng);
    const auto fx = [&](const Eigen::Vector4d& s) -> Eigen::VectorXd { return plant.f(s, u); };
    const auto fu = [&](const Eigen::Vector2d& v) -> Eigen::VectorXd { return plant.f(x, v); };
    ASSERT_TRUE(jacobians_match(plant.dfdx(x, u), central_difference(fx, x, kFdStep),
                                kFdTolerance))
        << "x = " << x.transpose() << ", u = " << u.transpose();
    ASSERT_TRUE(jacobians_match(plant.dfdu(x, u), central_difference(fu, u, kFdStep),
                                kFdTolerance))
        << "x = " << x.transpose() << ", u = " << u.transpose();
  }
}

TEST(TwoLinkManipulator, EveryHybridModeJacobianMatchesFiniteDifferences) {
  const Manipulator plant;
  std::mt19937_64 rng(3);
  const int modes[] = {Manipulator::kSlipNegative, Manipulator::kStick,
                       Manipulator::kSlipPositive, Manipulator::kSmooth};
  for (int mode : modes) {
    for (int trial = 0; trial < 200; ++trial) {
      Eigen::Vector4d x = random_state(rng);
      // The slip modes are smooth across dbeta = 0 (fixed sign), so probe right at it too.
      if (trial % 4 == 0) x(3) = 0.0;
      if (trial % 4 == 1) x(3) *= 1e-3;
      if (mode == Manipulator::kSmooth && std::abs(x(3)) < 100 * kFdStep) continue;
      const Eigen::Vector2d u = random_input(rng);
      const auto fx = [&](const Eigen::Vector4d& s) -> Eigen::VectorXd {
        return plant.f_in_mode(s, u, mode);
      };
      const auto fu = [&](const Eigen::Vector2d& v) -> Eigen::VectorXd {
        return plant.f_in_mode(x, v, mode);
      };
      ASSERT_TRUE(jacobians_match(plant.dfdx_in_mode(x, u, mode),
                                  central_difference(fx, x, kFdStep), kFdTolerance))
          << Manipulator::mode_name(mode) << " at x = " << x.transpose();
      ASSERT_TRUE(jacobians_match(plant.dfdu_in_mode(x, u, mode),
                                  central_difference(fu, u, kFdStep), kFdTolerance))
          << Manipulator::mode_name(mode) << " at x = " << x.transpose();
      // The OdeModel adapter hands CVODE exactly these.
      const pinnpid::PlantOdeModel<Manipulator> model(plant);
      Eigen::VectorXd rhs(4);
      Eigen::MatrixXd jacobian(4, 4);
      model.rhs(mode, x, u, rhs);
      model.state_jacobian(mode, x, u, jacobian);
      const Eigen::Vector4d f = plant.f_in_mode(x, u, mode);
      const Eigen::Matrix4d dfdx = plant.dfdx_in_mode(x, u, mode);
      EXPECT_LE((rhs - f).cwiseAbs().maxCoeff(), 1e-13 * (1 + f.norm()));
      EXPECT_LE((jacobian - dfdx).cwiseAbs().maxCoeff(), 1e-13 * (1 + dfdx.norm()));
    }
  }
}

TEST(TwoLinkManipulator, SlipModesAreTheSignedRightHandSide) {
  const Manipulator plant;
  std::mt19937_64 rng(4);
  for (int trial = 0; trial < 200; ++trial) {
    const Eigen::Vector4d x = random_state(rng);
    const Eigen::Vector2d u = random_input(rng);
    const int natural = x(3) > 0 ? Manipulator::kSlipPositive : Manipulator::kSlipNegative;
    // Equal up to rounding (FMA contraction may differ between the inlined call sites).
    const Eigen::Vector4d f = plant.f(x, u);
    const Eigen::Matrix4d jacobian = plant.dfdx(x, u);
    EXPECT_LE((plant.f_in_mode(x, u, natural) - f).cwiseAbs().maxCoeff(), 1e-13 * (1 + f.norm()));
    EXPECT_LE((plant.dfdx_in_mode(x, u, natural) - jacobian).cwiseAbs().maxCoeff(),
              1e-13 * (1 + jacobian.norm()));
    EXPECT_EQ(plant.initial_mode(x, u), natural);
  }
}

// The stick/slip algebra: lambda holds ddbeta = 0 with joint 1 free, and the Filippov sliding
// condition |lambda| < c is exactly "both one-sided fields point into dbeta = 0".
TEST(TwoLinkManipulator, StickFrictionTorqueAndFilippovCondition) {
  const Manipulator plant;
  const double c = plant.coulomb_friction();
  EXPECT_EQ(c, 0.492);
  std::mt19937_64 rng(5);
  int sticking = 0, slipping = 0;
  for (int trial = 0; trial < 4000; ++trial) {
    Eigen::Vector4d x = random_state(rng);
    x(3) = 0.0;
    // Small inputs and near-equilibrium states, where |lambda| < c happens.
    const Eigen::Vector2d u = random_input(rng) * (trial % 2 ? 0.02 : 1.0);
    if (trial % 2) x.head<3>() *= 0.01;
    const double lambda = plant.stick_friction_torque(x, u);
    const Eigen::Matrix2d m = plant.mass_matrix(x(1));
    const Eigen::Vector2d r = plant.smooth_generalized_force(x, u);
    // M [ddalpha_stick; 0] = r - [0; lambda]
    const Eigen::Vector4d stick = plant.f_in_mode(x, u, Manipulator::kStick);
    const Eigen::Vector2d residual =
        m * Eigen::Vector2d(stick(2), 0.0) - (r - Eigen::Vector2d(0.0, lambda));
    EXPECT_LT(residual.norm(), 1e-10 * (1 + r.norm()));
    EXPECT_EQ(stick(1), 0.0);
    EXPECT_EQ(stick(3), 0.0);
    const double ddb_plus = plant.f_in_mode(x, u, Manipulator::kSlipPositive)(3);
    const double ddb_minus = plant.f_in_mode(x, u, Manipulator::kSlipNegative)(3);
    const bool filippov_sliding = ddb_plus < 0 && ddb_minus > 0;
    EXPECT_EQ(filippov_sliding, std::abs(lambda) < c) << "lambda = " << lambda;
    const int mode = plant.initial_mode(x, u);
    if (std::abs(lambda) < c) {
      EXPECT_EQ(mode, Manipulator::kStick);
      ++sticking;
    } else {
      EXPECT_EQ(mode, lambda > 0 ? Manipulator::kSlipPositive : Manipulator::kSlipNegative);
      // The joint then leaves dbeta = 0 in the direction of its mode.
      EXPECT_GT(lambda > 0 ? ddb_plus : -ddb_minus, 0.0);
      ++slipping;
    }
  }
  EXPECT_GT(sticking, 100);
  EXPECT_GT(slipping, 100);
}

TEST(TwoLinkManipulator, SwitchingFunctionsAndTransitions) {
  const Manipulator plant;
  const Eigen::Vector2d u(0.0, 0.0);
  Eigen::Vector4d x(0.1, -0.2, 0.3, 1e-14);
  EXPECT_EQ(plant.switching_functions(x, u, Manipulator::kSlipPositive)(0), 1e-14);
  EXPECT_EQ(Manipulator::switching_directions(Manipulator::kSlipPositive)(0), -1);
  EXPECT_EQ(Manipulator::switching_directions(Manipulator::kSlipNegative)(0), 1);
  EXPECT_EQ(Manipulator::switching_directions(Manipulator::kStick), Eigen::Vector2i(1, -1));
  const double lambda = plant.stick_friction_torque(x, u);
  const Eigen::Vector2d stick_g = plant.switching_functions(x, u, Manipulator::kStick);
  // The stick test's limit: 0.492 with its margin above rounding.
  const double limit = plant.stick_limit();
  EXPECT_NEAR(limit, 0.492, 1e-9);
  EXPECT_GT(limit, 0.492);
  EXPECT_DOUBLE_EQ(stick_g(0), lambda - limit);
  EXPECT_DOUBLE_EQ(stick_g(1), lambda + limit);
  // Arriving at dbeta = 0 from slip+: projected, then decided by |lambda|.
  Eigen::Vector4d arriving = x;
  const int after = plant.mode_after_switch(Manipulator::kSlipPositive, Eigen::Vector2i(1, 0),
                                            arriving, u);
  EXPECT_EQ(arriving(3), 0.0);
  EXPECT_EQ(after, std::abs(lambda) <= limit
                       ? Manipulator::kStick
                       : (lambda > 0 ? Manipulator::kSlipPositive : Manipulator::kSlipNegative));
  // Breaking away from stick follows the fired function.
  Eigen::Vector4d stuck(0.1, -0.2, 0.3, 0.0);
  EXPECT_EQ(plant.mode_after_switch(Manipulator::kStick, Eigen::Vector2i(1, 0), stuck, u),
            Manipulator::kSlipPositive);
  EXPECT_EQ(plant.mode_after_switch(Manipulator::kStick, Eigen::Vector2i(0, 1), stuck, u),
            Manipulator::kSlipNegative);
  // Without Coulomb friction: one smooth mode, and its switching functions never cross.
  const Manipulator frictionless(TwoLinkManipulatorParams::without_friction());
  EXPECT_EQ(frictionless.initial_mode(Eigen::Vector4d::Zero(), u), Manipulator::kSmooth);
  EXPECT_EQ(frictionless.switching_functions(x, u, Manipulator::kSmooth),
            Eigen::Vector2d(1.0, 1.0));
}

// dE/dt = grad E . f = 0 along the frictionless, unforced dynamics: energy() is the energy of
// these equations of motion (its potential's gradient is the gravity terms).
TEST(TwoLinkManipulator, EnergyIsConservedByTheFrictionlessVectorField) {
  const Manipulator plant(TwoLinkManipulatorParams::without_friction());
  const Eigen::Vector2d u = Eigen::Vector2d::Zero();
  std::mt19937_64 rng(6);
  for (int trial = 0; trial < 200; ++trial) {
    const Eigen::Vector4d x = random_state(rng);
    const auto energy = [&](const Eigen::Vector4d& s) -> Eigen::VectorXd {
      return Eigen::VectorXd::Constant(1, plant.energy(s));
    };
    const Eigen::RowVector4d gradient = central_difference(energy, x, 1e-5);
    const double power = gradient * plant.f(x, u);
    EXPECT_NEAR(power, 0.0, 1e-7 * (1 + gradient.norm() * plant.f(x, u).norm()));
  }
}

TEST(TwoLinkManipulator, FloatInstantiationAgreesWithDouble) {
  const Manipulator plant;
  const TwoLinkManipulator<float> plant_float;
  std::mt19937_64 rng(7);
  for (int trial = 0; trial < 200; ++trial) {
    const Eigen::Vector4d x = random_state(rng);
    const Eigen::Vector2d u = random_input(rng);
    const Eigen::Vector4d f = plant.f(x, u);
    const Eigen::Vector4f f_float = plant_float.f(x.cast<float>(), u.cast<float>());
    EXPECT_LT((f_float.cast<double>() - f).cwiseAbs().maxCoeff(), 1e-4 * (1 + f.norm()));
    const Eigen::Matrix4d jacobian = plant.dfdx(x, u);
    const Eigen::Matrix4f jacobian_float = plant_float.dfdx(x.cast<float>(), u.cast<float>());
    EXPECT_LT((jacobian_float.cast<double>() - jacobian).cwiseAbs().maxCoeff(),
              1e-4 * (1 + jacobian.norm()));
  }
  const MassSpringDamper<float> msd_float;
  EXPECT_FLOAT_EQ(msd_float.f(Eigen::Vector2f(1, 2), Eigen::Matrix<float, 1, 1>(3))(1),
                  -0.5f * 2 - 1 + 3);
}

TEST(TwoLinkManipulator, ParametersHoldReferenceConstantsUnderStableNames) {
  const TwoLinkManipulatorParams p;
  EXPECT_EQ(p.gravity, 9.80665);
  EXPECT_EQ(p.motor_inertia, 0.00005267);
  EXPECT_EQ(p.gear_ratio, 161.0);
  EXPECT_EQ(p.coriolis, 0.3107549862);
  EXPECT_EQ(p.m11_cos, 0.6215099724);
  EXPECT_EQ(p.m11_constant, 0.9560375168565);
  EXPECT_EQ(p.m12_cos, 0.3107549862);
  EXPECT_EQ(p.m12_constant, 0.6608899068565);
  EXPECT_EQ(p.m22_constant, 0.6608899068565);
  EXPECT_EQ(p.gravity_link1, 1.626138);
  EXPECT_EQ(p.gravity_link2, 1.72641659);
  EXPECT_EQ(p.friction1_tanh_gain, (std::array<double, 3>{3.924, 10.838, 2.236}));
  EXPECT_EQ(p.friction1_tanh_rate, (std::array<double, 3>{5, 10, 20}));
  EXPECT_EQ(p.friction1_viscous, 76.556);
  EXPECT_EQ(p.friction2_tanh_gain, (std::array<double, 3>{0.368, 0.368, 8.342}));
  EXPECT_EQ(p.friction2_tanh_rate, (std::array<double, 3>{5, 10, 100}));
  EXPECT_EQ(p.friction2_coulomb, 0.492);
  EXPECT_EQ(p.friction2_viscous, 56.231);
  EXPECT_EQ(p.input_gain1, 161.0);
  EXPECT_EQ(p.input_gain2, 161.0);
  EXPECT_EQ(p.input_bound, 0.5);

  const auto named = named_values(p);
  std::set<std::string> names;
  for (const auto& [name, value] : named) {
    EXPECT_TRUE(names.insert(name).second) << "duplicate name " << name;
    EXPECT_EQ(name.find_first_not_of("abcdefghijklmnopqrstuvwxyz0123456789_"), std::string::npos)
        << name;
    EXPECT_TRUE(std::isfinite(value));
  }
  // 11 scalars + 4 arrays of 3 + 2 viscous + coulomb + 2 input gains + input bound
  EXPECT_EQ(named.size(), 11u + 12u + 2u + 1u + 2u + 1u);
  const auto lookup = [&named](const std::string& name) {
    for (const auto& entry : named) {
      if (entry.first == name) return entry.second;
    }
    ADD_FAILURE() << "no parameter named " << name;
    return 0.0;
  };
  EXPECT_EQ(lookup("friction2_tanh_rate_2"), 100.0);
  EXPECT_EQ(lookup("friction2_coulomb"), 0.492);
  EXPECT_EQ(lookup("gravity"), 9.80665);

  // Setting by name reaches exactly the named slot (the bindings' constructor uses this).
  TwoLinkManipulatorParams changed = p;
  for (std::size_t i = 0; i < named.size(); ++i) {
    ASSERT_TRUE(set_named_value(changed, named[i].first, 1000.0 + static_cast<double>(i))) << named[i].first;
  }
  const auto after = named_values(changed);
  for (std::size_t i = 0; i < after.size(); ++i) EXPECT_EQ(after[i].second, 1000.0 + static_cast<double>(i)) << after[i].first;
  EXPECT_EQ(changed.friction2_tanh_rate[2], after[11 + 3 + 3 + 1 + 3 + 2].second);
  EXPECT_FALSE(set_named_value(changed, "no_such_parameter", 1.0));

  const auto frictionless = TwoLinkManipulatorParams::without_friction();
  EXPECT_EQ(frictionless.friction2_coulomb, 0.0);
  EXPECT_EQ(frictionless.friction1_viscous, 0.0);
  EXPECT_EQ(frictionless.friction2_tanh_gain, (std::array<double, 3>{0, 0, 0}));
  EXPECT_EQ(frictionless.m11_cos, p.m11_cos);
}

}  // namespace
