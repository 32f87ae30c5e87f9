# Runtime options of the sanitized suites, in one place: sourced by tools/test.sh --sanitize and
# read by cpp/tests/integration/nested_suite_test.cmake. halt_on_error: any report fails the
# test; leak checking stays on.
export ASAN_OPTIONS="halt_on_error=1:abort_on_error=1:detect_stack_use_after_return=1"
export UBSAN_OPTIONS="halt_on_error=1:print_stacktrace=1"
