// pinnpid-demo: the main job of tools/demo.sh. Until the adaptive controller lands it shows the
// ground truth the controller will be judged against: both plants driven through 20 ZOH
// intervals of 0.2 s by the NKFB22 test input, integrated by CVODE at rtol 1e-10.
#include <chrono>
#include <cmath>
#include <cstdio>
#include <exception>

#include "pinnpid/plants/mass_spring_damper.hpp"
#include "pinnpid/plants/two_link_manipulator.hpp"
#include "pinnpid/sim/zoh_simulator.hpp"

namespace {

constexpr double kPi = 3.14159265358979323846;
constexpr double kDt = 0.2;
constexpr int kIntervals = 20;

template <class Plant>
void run(const char* title, const Plant& plant, const Eigen::VectorXd& x0, double amplitude) {
  pinnpid::ZohSimulator sim(plant);
  std::printf("\n%s (CVODE BDF, rtol 1e-10, atol 1e-12, dT = %.1f s)\n", title, kDt);
  std::printf("%6s", "t [s]");
  for (int i = 0; i < x0.size(); ++i) std::printf("  %12s%d", "x", i);
  for (int i = 0; i < Plant::kInputSize; ++i) std::printf("  %8s%d", "u", i);
  std::printf("\n");
  Eigen::VectorXd x = x0;
  Eigen::VectorXd u(Plant::kInputSize);
  double seconds = 0.0;
  for (int k = 0; k <= kIntervals; ++k) {
    // NKFB22's test input: u1 = a sin(2 pi k / 19), u2 = -u1.
    const double s = amplitude * std::sin(2.0 * kPi * k / 19.0);
    for (int i = 0; i < u.size(); ++i) u(i) = (i % 2 == 0) ? s : -s;
    if (k % 2 == 0 || k == kIntervals) {
      std::printf("%6.2f", k * kDt);
      for (int i = 0; i < x.size(); ++i) std::printf("  %13.9f", x(i));
      for (int i = 0; i < u.size(); ++i) std::printf("  %9.5f", u(i));
      std::printf("\n");
    }
    if (k == kIntervals) break;
    const auto start = std::chrono::steady_clock::now();
    x = sim.advance(x, u, kDt);
    seconds += std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  }
  std::printf("CVODE time per interval: %.1f us\n", 1e6 * seconds / kIntervals);
}

}  // namespace

int main() {
  try {
    std::printf("pinnpid demo: ground-truth plants (the closed-loop demo replaces this once the "
                "adaptive controller exists)\n");
    run("Mass-spring-damper, x = [z, dz], x0 = [-0.7, 0]", pinnpid::MassSpringDamper<double>{},
        Eigen::Vector2d(-0.7, 0.0), 1.0);
    run("Two-link manipulator, x = [alpha, beta, dalpha, dbeta], x0 = 0 (upright)",
        pinnpid::TwoLinkManipulator<double>{}, Eigen::Vector4d::Zero(), 0.5);
    return 0;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "pinnpid-demo: %s\n", e.what());
    return 1;
  }
}
