// Proof that evaluating an MLP never touches the heap. This binary replaces the global
// operator new/delete family with counting versions, and, with glibc, also interposes
// malloc/calloc/realloc/free/posix_memalign/aligned_alloc/memalign (Eigen allocates through
// std::malloc, not operator new). On top, Eigen's own guard (EIGEN_RUNTIME_NO_MALLOC) is armed
// with an eigen_assert that counts instead of being compiled out in release builds. Counting
// only happens inside explicit windows, so GoogleTest's own allocations do not interfere.
//
// This is the only translation unit of the binary that includes Eigen, so redefining
// eigen_assert here cannot break the one-definition rule.
#include <atomic>
#include <cstddef>
#include <cstdlib>
#include <new>

namespace allocation_counter {
std::atomic<bool> counting{false};
std::atomic<long> operator_new_calls{0};
std::atomic<long> malloc_calls{0};
std::atomic<long> eigen_malloc_violations{0};
inline void note_new() {
  if (counting.load(std::memory_order_relaxed)) operator_new_calls.fetch_add(1, std::memory_order_relaxed);
}
inline void note_malloc() {
  if (counting.load(std::memory_order_relaxed)) malloc_calls.fetch_add(1, std::memory_order_relaxed);
}
}  // namespace allocation_counter

#define EIGEN_RUNTIME_NO_MALLOC
#define eigen_assert(condition)                                                              \
  do {                                                                                       \
    if (!(condition)) allocation_counter::eigen_malloc_violations.fetch_add(1);              \
  } while (false)

#include <gtest/gtest.h>

#include <random>
#include <vector>

#include "mlp_test_support.hpp"
#include "pinnpid/dynamic_mlp.hpp"
#include "pinnpid/mlp.hpp"

// ---- counting replacements of the global allocation functions --------------------------------

void* operator new(std::size_t size) {
  allocation_counter::note_new();
  if (void* p = std::malloc(size == 0 ? 1 : size)) return p;
  throw std::bad_alloc();
}
void* operator new[](std::size_t size) { return ::operator new(size); }
void* operator new(std::size_t size, const std::nothrow_t&) noexcept {
  allocation_counter::note_new();
  return std::malloc(size == 0 ? 1 : size);
}
void* operator new[](std::size_t size, const std::nothrow_t& tag) noexcept { return ::operator new(size, tag); }
void* operator new(std::size_t size, std::align_val_t alignment) {
  allocation_counter::note_new();
  const std::size_t align = static_cast<std::size_t>(alignment);
  if (void* p = std::aligned_alloc(align, (size + align - 1) / align * align)) return p;
  throw std::bad_alloc();
}
void* operator new[](std::size_t size, std::align_val_t alignment) { return ::operator new(size, alignment); }
void operator delete(void* p) noexcept { std::free(p); }
void operator delete[](void* p) noexcept { std::free(p); }
void operator delete(void* p, std::size_t) noexcept { std::free(p); }
void operator delete[](void* p, std::size_t) noexcept { std::free(p); }
void operator delete(void* p, std::align_val_t) noexcept { std::free(p); }
void operator delete[](void* p, std::align_val_t) noexcept { std::free(p); }
void operator delete(void* p, std::size_t, std::align_val_t) noexcept { std::free(p); }
void operator delete[](void* p, std::size_t, std::align_val_t) noexcept { std::free(p); }

#if defined(__GLIBC__)
extern "C" {
void* __libc_malloc(std::size_t) noexcept;
void* __libc_calloc(std::size_t, std::size_t) noexcept;
void* __libc_realloc(void*, std::size_t) noexcept;
void* __libc_memalign(std::size_t, std::size_t) noexcept;
void __libc_free(void*) noexcept;

void* malloc(std::size_t size) noexcept {
  allocation_counter::note_malloc();
  return __libc_malloc(size);
}
void* calloc(std::size_t count, std::size_t size) noexcept {
  allocation_counter::note_malloc();
  return __libc_calloc(count, size);
}
void* realloc(void* p, std::size_t size) noexcept {
  allocation_counter::note_malloc();
  return __libc_realloc(p, size);
}
void* memalign(std::size_t alignment, std::size_t size) noexcept {
  allocation_counter::note_malloc();
  return __libc_memalign(alignment, size);
}
void* aligned_alloc(std::size_t alignment, std::size_t size) noexcept {
  allocation_counter::note_malloc();
  return __libc_memalign(alignment, size);
}
int posix_memalign(void** result, std::size_t alignment, std::size_t size) noexcept {
  allocation_counter::note_malloc();
  *result = __libc_memalign(alignment, size);
  return *result ? 0 : 12;  // ENOMEM
}
void free(void* p) noexcept { __libc_free(p); }
}
#endif

namespace pinnpid {
namespace {

// Counts heap activity from construction to stop().
class AllocationWindow {
 public:
  AllocationWindow() {
    allocation_counter::operator_new_calls = 0;
    allocation_counter::malloc_calls = 0;
    allocation_counter::eigen_malloc_violations = 0;
    Eigen::internal::set_is_malloc_allowed(false);
    allocation_counter::counting = true;
  }
  void stop() {
    allocation_counter::counting = false;
    Eigen::internal::set_is_malloc_allowed(true);
  }
  ~AllocationWindow() { stop(); }
  long operator_new_calls() const { return allocation_counter::operator_new_calls; }
  long malloc_calls() const { return allocation_counter::malloc_calls; }
  long eigen_violations() const { return allocation_counter::eigen_malloc_violations; }
};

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
