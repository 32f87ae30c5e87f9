// Proof that evaluating an MLP never touches the heap (see support/allocation_counter.hpp for
// how allocations are counted).
#include "support/allocation_counter.hpp"

#include <gtest/gtest.h>

#include <random>
#include <vector>

#include "mlp_test_support.hpp"
#include "pinnpid/dynamic_mlp.hpp"
#include "pinnpid/mlp.hpp"

namespace pinnpid {
namespace {

using allocation_counter::AllocationWindow;

constexpr int kCalls = 500;

template <class Net>
void expect_fixed_allocation_free(const std::vector<int>& sizes, OutputForm form, std::uint64_t seed) {
  const MlpWeights w = test::random_weights(sizes, form, seed);
  static Net net;  // large: keep it off the stack; built before the window
  net = Net::from_weights(w);
  typename Net::Workspace ws;
  typename Net::Input z = Net::Input::Constant(typename Net::Scalar(0.1));
  typename Net::Output y;
  typename Net::Jacobian J;
  typename Net::Scalar sink = 0;
  AllocationWindow window;
  for (int call = 0; call < kCalls; ++call) {
    z(0) = static_cast<typename Net::Scalar>(0.0005 * call);
    net.forward(z, y, ws);
    sink += y(0);
    net.jacobian(z, J, ws);
    sink += J(0, 0);
    net.forward_and_jacobian(z, y, J, ws);
    sink += y(0) + J(0, 1);
    net.forward_and_jacobian_reverse(z, y, J, ws);
    net.jacobian_reverse(z, J, ws);
    sink += J(0, 2);
    // The overloads with a stack Workspace.
    sink += net.forward(z)(0) + net.jacobian(z)(0, 0);
    net.forward(z, y);
    net.jacobian(z, J);
    net.forward_and_jacobian(z, y, J);
    sink += y(0) + J(0, 0);
  }
  window.stop();
  EXPECT_EQ(window.operator_new_calls(), 0) << Net::type_name();
  EXPECT_EQ(window.malloc_calls(), 0) << Net::type_name();
  EXPECT_EQ(window.eigen_violations(), 0) << Net::type_name();
  EXPECT_TRUE(std::isfinite(static_cast<double>(sink)));
}

template <typename Scalar>
void expect_dynamic_allocation_free(const std::vector<int>& sizes, OutputForm form, std::uint64_t seed) {
  const MlpWeights w = test::random_weights(sizes, form, seed);
  const DynamicMlp<Scalar> net = DynamicMlp<Scalar>::from_weights(w);
  auto ws = net.make_workspace();
  typename DynamicMlp<Scalar>::Vector z = DynamicMlp<Scalar>::Vector::Constant(net.input_size(), Scalar(0.1));
  typename DynamicMlp<Scalar>::Vector y(net.output_size());
  typename DynamicMlp<Scalar>::Matrix J(net.output_size(), net.input_size());
  Eigen::Matrix<Scalar, Eigen::Dynamic, 1, 0, 16, 1> z_fixed_capacity = z;  // a Ref to other storage
  Scalar sink = 0;
  AllocationWindow window;
  for (int call = 0; call < kCalls; ++call) {
    z(0) = static_cast<Scalar>(0.0005 * call);
    net.forward(z, y, ws);
    sink += y(0);
    net.jacobian(z, J, ws);
    sink += J(0, 0);
    net.forward_and_jacobian(z, y, J, ws);
    sink += y(0) + J(0, 1);
    net.forward_and_jacobian_reverse(z, y, J, ws);
    sink += J(0, 2);
    net.forward(z_fixed_capacity, y, ws);
    sink += y(0);
  }
  window.stop();
  EXPECT_EQ(window.operator_new_calls(), 0);
  EXPECT_EQ(window.malloc_calls(), 0);
  EXPECT_EQ(window.eigen_violations(), 0);
  EXPECT_TRUE(std::isfinite(static_cast<double>(sink)));
}

TEST(MlpAllocationTest, FixedMlpEvaluationNeverAllocates) {
  for (const OutputForm form : {OutputForm::kPlain, OutputForm::kInitialStateResidual}) {
    expect_fixed_allocation_free<Mlp<double, 7, 64, 4, 4>>(test::manipulator_sizes(), form, 11);
    expect_fixed_allocation_free<Mlp<float, 7, 64, 4, 4>>(test::manipulator_sizes(), form, 12);
    expect_fixed_allocation_free<Mlp<double, 4, 32, 3, 2>>(test::msd_sizes(), form, 13);
    expect_fixed_allocation_free<Mlp<float, 4, 32, 3, 2>>(test::msd_sizes(), form, 14);
  }
}

TEST(MlpAllocationTest, DynamicMlpEvaluationWithWorkspaceNeverAllocates) {
  for (const OutputForm form : {OutputForm::kPlain, OutputForm::kInitialStateResidual}) {
    expect_dynamic_allocation_free<double>(test::manipulator_sizes(), form, 21);
    expect_dynamic_allocation_free<float>(test::manipulator_sizes(), form, 22);
    expect_dynamic_allocation_free<double>(test::msd_sizes(), form, 23);
    expect_dynamic_allocation_free<float>({6, 13, 7, 9, 3}, form, 24);
  }
}

// The counters must see what they are meant to catch, or the tests above prove nothing.
TEST(MlpAllocationTest, CountersDetectEveryKindOfAllocation) {
  {
    AllocationWindow window;
    // volatile: keeps the compiler from eliding the new/delete (and malloc/free) pairs.
    std::vector<double>* volatile vector = new std::vector<double>(100);
    window.stop();
    delete vector;
    EXPECT_GE(window.operator_new_calls(), 2);
  }
#if defined(__GLIBC__)
  {
    AllocationWindow window;
    void* volatile block = std::malloc(64);
    window.stop();
    std::free(block);
    EXPECT_EQ(window.malloc_calls(), 1);
  }
#endif
  {
    AllocationWindow window;
    Eigen::VectorXd heap_vector(64);  // Eigen's aligned_malloc consults the guard
    window.stop();
    EXPECT_GE(window.eigen_violations(), 1);
    EXPECT_EQ(heap_vector.size(), 64);
  }
  {
    // The runtime-sized convenience overloads are documented to allocate; the counters see it.
    const DynamicMlp<double> net = DynamicMlp<double>::from_weights(
        test::random_weights(test::msd_sizes(), OutputForm::kPlain, 31));
    const Eigen::VectorXd z = Eigen::VectorXd::Constant(4, 0.1);
    AllocationWindow window;
    const Eigen::VectorXd y = net.forward(z);
    window.stop();
    EXPECT_GT(window.malloc_calls() + window.eigen_violations(), 0);
    EXPECT_EQ(y.size(), 2);
  }
}

}  // namespace
}  // namespace pinnpid
