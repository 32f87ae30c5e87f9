// The SUNDIALS 6.x / 7.x differences the simulator touches, in one place (private header).
//   - SUNContext_Create takes a void* communicator in 6.x and a SUNComm (SUN_COMM_NULL) in 7.x.
//   - realtype was removed in 7.x in favour of sunrealtype.
//   - 6.x reports errors through a per-integrator handler (CVodeSetErrHandlerFn); 7.x removed it
//     and reports through a stack of handlers on the SUNContext.
#pragma once

#include <cvode/cvode.h>
#include <nvector/nvector_serial.h>
#include <sundials/sundials_config.h>
#include <sundials/sundials_context.h>
#include <sundials/sundials_types.h>
#include <sunlinsol/sunlinsol_dense.h>
#include <sunmatrix/sunmatrix_dense.h>

#include <string>
#include <type_traits>

#if !defined(SUNDIALS_VERSION_MAJOR) || SUNDIALS_VERSION_MAJOR < 6
#error "pinnpid's simulator needs SUNDIALS 6.x or 7.x"
#endif

namespace pinnpid::sundials_compat {

#if SUNDIALS_VERSION_MAJOR >= 7
using Real = sunrealtype;
#else
using Real = realtype;
#endif
static_assert(std::is_same_v<Real, double>,
              "pinnpid's simulator needs SUNDIALS built in double precision");

inline int create_context(SUNContext* context) {
#if SUNDIALS_VERSION_MAJOR >= 7
  return SUNContext_Create(SUN_COMM_NULL, context);
#else
  return SUNContext_Create(nullptr, context);
#endif
}

// The last error and warning text SUNDIALS reported, so that exceptions can repeat it instead
// of SUNDIALS printing it to stderr.
struct ErrorCapture {
  std::string last_error;
  std::string last_warning;
  void clear() {
    last_error.clear();
    last_warning.clear();
  }
  void record(bool is_warning, const char* function, const char* message) noexcept {
    try {
      std::string text = function != nullptr ? std::string(function) + ": " : std::string();
      text += message != nullptr ? message : "(no message)";
      (is_warning ? last_warning : last_error) = std::move(text);
    } catch (...) {
      // Out of memory while recording a message: keep the previous text; the CVODE flag that
      // accompanies the error still reaches the caller.
    }
  }
};

namespace detail {
#if SUNDIALS_VERSION_MAJOR >= 7
inline void error_handler(int /*line*/, const char* function, const char* /*file*/,
                          const char* message, SUNErrCode /*code*/, void* capture,
                          SUNContext /*context*/) {
  static_cast<ErrorCapture*>(capture)->record(false, function, message);
}
#else
inline void error_handler(int code, const char* /*module*/, const char* function, char* message,
                          void* capture) {
  static_cast<ErrorCapture*>(capture)->record(code == CV_WARNING, function, message);
}
#endif
}  // namespace detail

// Routes SUNDIALS' error messages for this context / integrator into `capture`.
// Returns 0 on success.
inline int capture_errors(SUNContext context, void* cvode_memory, ErrorCapture* capture) {
#if SUNDIALS_VERSION_MAJOR >= 7
  static_cast<void>(cvode_memory);
  const SUNErrCode cleared = SUNContext_ClearErrHandlers(context);
  if (cleared != SUN_SUCCESS) return cleared;
  return SUNContext_PushErrHandler(context, &detail::error_handler, capture);
#else
  static_cast<void>(context);
  return CVodeSetErrHandlerFn(cvode_memory, &detail::error_handler, capture);
#endif
}

}  // namespace pinnpid::sundials_compat
