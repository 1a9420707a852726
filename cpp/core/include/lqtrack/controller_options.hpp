// The controller's options: what the law does at the end of the table, after a fault, and how it
// sees the machine. Plain data, filled by the host (PLANT.toml, bindings) before configure().
#pragma once

#include <cstdint>

#include "lqtrack/arm_model.hpp"
#include "lqtrack/io.hpp"
#include "lqtrack/types.hpp"

namespace lqtrack {

// What the controller does after a fault (docs/faults.md). The values are the log's `fault`
// column.
enum class Reaction : std::uint8_t {
  kNone = 0,  // running normally
  kZero = 1,  // every output 0: valve closed, arm torque-free
  kHold = 2,  // regulate to the output measured at the fault, feedback only
  kStop = 3,  // reference decelerates to rest (stop_decel), feedforward off, then holds
};
const char* reaction_name(Reaction r);  // "none", "zero", "hold", "stop"

// Behaviour after the last table row.
enum class AtEnd : std::uint8_t {
  kHold = 0,    // keep running on the last row (no velocity term)
  kStop = 1,    // controlled stop, reported as the kFaultEndOfTable fault
  kRepeat = 2,  // cyclic tables: row k mod N
};

// How the controller forms its per-axis feedback vector from the card's input channels.
enum class FeedbackSource : std::uint8_t {
  kChannels = 0,       // axis j's nf values are input channels j*nf .. j*nf + nf - 1
  kArmKinematics = 1,  // channels q1, q2, q1', q2'; task axis i gets [p_i, p_i'] (computed torque)
};

struct ControllerOptions {
  double rate_hz = 100.0;
  bool delay = false;        // one-sample computation delay
  AtEnd at_end = AtEnd::kHold;
  double u_max[kMaxChannels];      // |u_i| <= u_max[i] per output channel (inf: no limit)
  double stop_decel[kMaxAxes];     // reference deceleration in a controlled stop, per axis

  // Fault limits and reactions.
  Reaction sensor_reaction = Reaction::kStop;
  Reaction dropout_reaction = Reaction::kStop;
  Reaction watchdog_reaction = Reaction::kStop;
  Reaction saturation_reaction = Reaction::kStop;
  Reaction overrun_reaction = Reaction::kStop;
  double post_fault_time = 0.5;       // s in the safe state before the run ends
  double sensor_limit[kMaxChannels];  // |y_i| beyond it is a sensor fault (inf: only non-finite)
  int dropout_limit = 0;              // consecutive stale samples tolerated
  bool watchdog = false;
  double watchdog_limit[kMaxAxes];    // |y - y_opt| limit per axis, when watchdog
  bool saturation_check = false;
  double saturation_time = 0.0;       // s at the limit tolerated, when saturation_check
  int overrun_limit = 0;              // missed deadlines tolerated (--realtime)

  // The machine as the controller sees it (filled from the plant section).
  FeedbackSource source = FeedbackSource::kChannels;
  int input_channels = 0, output_channels = 0;
  // Output map y = D x of one axis' feedback vector (p rows, nf columns, the same for every
  // axis): identity when the card measures the outputs, the plant's D when it measures the
  // state, [1 0] for the arm's task axes.
  int map_rows = 0, map_cols = 0;
  double output_map[kMaxOutputs][kMaxFeedback] = {};
  ArmParams arm_model;  // computed torque: filled from the table's model at configure time

  ControllerOptions();
};

}  // namespace lqtrack
