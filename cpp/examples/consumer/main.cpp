// Minimal third-party use of an installed pinnpid: load a weight file into the fixed-size
// header-only MLP, evaluate it once, and advance the CVODE plant by one ZOH interval.
#include <cstdio>
#include <exception>

#include <pinnpid/mlp.hpp>
#include <pinnpid/plants/mass_spring_damper.hpp>
#include <pinnpid/sim/zoh_simulator.hpp>
#include <pinnpid/weight_file.hpp>

int main(int argc, char** argv) {
  if (argc != 2) {
    std::fprintf(stderr, "usage: %s MODEL.pinn  (a 4 -> 32x3 -> 2 mass-spring-damper model)\n", argv[0]);
    return 2;
  }
  try {
    using MsdNet = pinnpid::Mlp<double, 4, 32, 3, 2>;
    const auto net = pinnpid::load_mlp<MsdNet>(argv[1]);  // verifies checksum and test vector
    const MsdNet::Input z(0.2, 0.1, -0.2, 0.3);           // [t, z0, zdot0, u]
    MsdNet::Output y;
    net.forward(z, y);
    std::printf("mlp phi(0.2, [0.1, -0.2], 0.3) = [%.12f, %.12f]\n", y(0), y(1));

    pinnpid::ZohSimulator sim(pinnpid::MassSpringDamper<double>{});
    const Eigen::VectorXd x1 = sim.advance(Eigen::Vector2d(0.1, -0.2), Eigen::VectorXd::Constant(1, 0.3), 0.2);
    std::printf("cvode x(0.2) = [%.12f, %.12f]\n", x1(0), x1(1));
    return 0;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "consumer: %s\n", e.what());
    return 1;
  }
}
