// Firmware-style translation unit for a Cortex-M7 (bare metal, arm-none-eabi): the MSD PINN
// embedded as a generated header (pinnpid-weights-to-header, float), one float32 AdaptivePid
// step in deterministic mode. No heap (the link wraps malloc and friends to undefined symbols,
// so any use fails to link), no exceptions, no RTTI, no file I/O, no std::chrono.
#include <cstdint>
#include <new>

#include "msd_model.hpp"
#include "pinnpid/adaptive_pid.hpp"

static_assert(!PINNPID_HAS_SETUP_API, "firmware builds the exception-free core");

namespace {

using Controller = pinnpid::AdaptivePid<msd_model::Net>;

msd_model::Net net;  // static storage, loaded once at start-up
alignas(Controller) unsigned char controller_storage[sizeof(Controller)];
volatile float sink[4];

}  // namespace

// One control step from a state and reference given by the caller (here: main()).
extern "C" __attribute__((noinline)) int pinnpid_firmware_step(Controller* controller, const float* x, const float* r) {
  const Controller::State state(x[0], x[1]);
  const Controller::State reference(r[0], r[1]);
  const auto& result = controller->step(state, reference);
  sink[0] = result.input(0);
  sink[1] = result.cost;
  return static_cast<int>(result.status);
}

int main() {
  if (!msd_model::load(net)) return 1;
  Controller::Settings settings;
  settings.dt = static_cast<float>(msd_model::kDt);
  settings.state_weight << 1000.0f, 1.0f;
  settings.terminal_weight = settings.state_weight;
  settings.input_box.lower << -1.0f;
  settings.input_box.upper << 1.0f;
  settings.state_domain.lower << static_cast<float>(msd_model::kStateLower[0]), static_cast<float>(msd_model::kStateLower[1]);
  settings.state_domain.upper << static_cast<float>(msd_model::kStateUpper[0]), static_cast<float>(msd_model::kStateUpper[1]);
  settings.gain_lower.setZero(3);
  settings.gain_upper.setConstant(3, 5.0f);
  settings.deterministic = true;  // no clock on this target; a firmware would pass its cycle counter
  settings.max_iterations = 20;
  Controller* controller = new (controller_storage) Controller(net, settings);
  if (controller->settings_error()) return 2;
  const float x[2] = {-0.7f, 0.0f};
  const float r[2] = {0.3f, 0.0f};
  return pinnpid_firmware_step(controller, x, r) == static_cast<int>(pinnpid::StepStatus::kIterationLimit) ? 0 : 3;
}

// Minimal bare-metal start-up: static initialisers, main, then stop. (_init is the crti hook
// that __libc_init_array calls; without start files there is none to run.)
extern "C" void __libc_init_array();
extern "C" void _init() {}
extern "C" [[noreturn]] void Reset_Handler() {
  __libc_init_array();
  sink[2] = static_cast<float>(main());
  for (;;) {
  }
}
