#include "lqtrack/controller_options.hpp"

#include <limits>

namespace lqtrack {

const char* reaction_name(Reaction r) {
  switch (r) {
    case Reaction::kNone: return "none";
    case Reaction::kZero: return "zero";
    case Reaction::kHold: return "hold";
    case Reaction::kStop: return "stop";
  }
  return "unknown";
}

ControllerOptions::ControllerOptions() {
  constexpr double kInf = std::numeric_limits<double>::infinity();
  for (int i = 0; i < kMaxChannels; ++i) u_max[i] = sensor_limit[i] = kInf;
  for (int j = 0; j < kMaxAxes; ++j) stop_decel[j] = 1.0, watchdog_limit[j] = kInf;
}

}  // namespace lqtrack
