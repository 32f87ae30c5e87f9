// Heap-activity counter for the zero-allocation tests. Include it FIRST, in exactly one
// translation unit of a test binary: it replaces the global operator new/delete family with
// counting versions and, with glibc, also interposes malloc/calloc/realloc/free/posix_memalign/
// aligned_alloc/memalign (Eigen allocates through std::malloc, not operator new). Under
// AddressSanitizer, which owns malloc (forwarding to glibc's __libc_malloc would hand ASan
// memory glibc never allocated), the malloc family is counted through the sanitizer's
// allocation hooks instead, which see every allocation of its allocator. On top,
// Eigen's own guard (EIGEN_RUNTIME_NO_MALLOC) is armed with an eigen_assert that counts instead
// of being compiled out in release builds. Counting only happens inside an AllocationWindow, so
// GoogleTest's own allocations do not interfere. Redefining eigen_assert is safe only if this
// is the binary's one translation unit that includes Eigen.
#pragma once

#include <atomic>
#include <cstddef>
#include <cstdlib>
#include <new>

#if defined(__SANITIZE_ADDRESS__)
#define PINNPID_TEST_ADDRESS_SANITIZER 1
#elif defined(__has_feature)
#if __has_feature(address_sanitizer)
#define PINNPID_TEST_ADDRESS_SANITIZER 1
#endif
#endif
#if defined(PINNPID_TEST_ADDRESS_SANITIZER)
// From the sanitizers' public <sanitizer/allocator_interface.h>, which clang ships and GCC does
// not; the runtime (libasan) has the function either way.
extern "C" int __sanitizer_install_malloc_and_free_hooks(void (*malloc_hook)(const volatile void*, std::size_t),
                                                        void (*free_hook)(const volatile void*));
#endif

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

#include <Eigen/Core>

// ---- counting replacements of the global allocation functions --------------------------------
// The replacements pair new with malloc and delete with free. Where GCC inlines both into a
// caller (it does under the sanitizers) it sees delete's free() on new's pointer and warns.
#if defined(__GNUC__) && !defined(__clang__)
#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wmismatched-new-delete"
#endif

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
#if defined(__GNUC__) && !defined(__clang__)
#pragma GCC diagnostic pop
#endif

#if defined(PINNPID_TEST_ADDRESS_SANITIZER)
namespace allocation_counter {
inline void sanitizer_malloc_hook(const volatile void*, std::size_t) { note_malloc(); }
inline void sanitizer_free_hook(const volatile void*) {}
const int sanitizer_hooks_installed = __sanitizer_install_malloc_and_free_hooks(&sanitizer_malloc_hook, &sanitizer_free_hook);
}  // namespace allocation_counter
#elif defined(__GLIBC__)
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

namespace allocation_counter {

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

}  // namespace allocation_counter
