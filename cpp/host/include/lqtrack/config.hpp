// PLANT.toml -> the emulated hardware's parameter structs and the controller's options
// (every key: docs/runtime-config.md). Read once at start-up; errors name file, line and key.
#pragma once

#include <cstddef>
#include <cstdint>
#include <string>

#include "lqtrack/controller_options.hpp"
#include "lqtrack/hardware.hpp"
#include "lqtrack/plant_schema.hpp"
#include "lqtrack/status.hpp"
#include "lqtrack/table.hpp"
#include "lqtrack/types.hpp"

namespace lqtrack {

// A bus stall: the card's sample at `tick` takes `seconds` (emulates an overrun in --realtime).
struct StallEvent {
  std::int64_t tick = 0;
  double seconds = 0.0;
};

struct RunConfig {
  std::string source;       // file name, for messages
  std::string kind;         // plant.kind as written: hydraulic, single_integrator, ...
  PlantModel model = PlantModel::kHydraulic;  // the same as the enum
  bool model_mismatch = false;  // plant.model_mismatch: run tables made for another model
  std::string plant_model;  // the canonical plant-model text (plant_model_text)
  int axes = 1;             // plant axes (the arm: 2 task axes)
  int states = 0;           // n per axis (linear kinds; the arm: 4 = q, q')
  int inputs = 1;           // m per axis
  int outputs = 1;          // p per axis
  HardwareParams hardware;  // plant and card, T and t0 set from the table at start-up
  ControllerOptions controller;
  // card.rate_hz: the card's (and the plant's) sample rate; card_steps samples per control
  // tick (1 unless the table has an estimator).
  double card_rate_hz = 0.0;
  int card_steps = 1;
  bool sense_estimate = false;  // plant.sense = "estimate": law 8, x is the estimator's state
  int stalls = 0;
  StallEvent stall[kMaxFaultEvents];
};

// Parse and validate; on failure cfg is unspecified and err names file, line and key.
Status load_config_file(const char* path, RunConfig& cfg, Error& err);
Status load_config_text(const char* text, std::size_t size, const char* name, RunConfig& cfg,
                        Error& err);

// The canonical plant-model text of the configuration's plant (docs/runtime-config.md): the
// model parameters tables depend on, e.g. kind=hydraulic;axes=1;states=3;T=0.01;delay=0;K=0.8;
// omega_h=80;zeta=0.3, numbers as "%.17g".
std::string plant_model_text(const RunConfig& cfg);
// The first field where two plant-model texts differ (name, and both values; "(none)" for a
// field one lacks); false when they agree (numbers to 1e-9 relative, as the period check).
bool plant_model_difference(const char* a, const char* b, std::string& field, std::string& va,
                            std::string& vb);
// Lines for the log header when plant.model_mismatch is set: both models, each line "# ...\n";
// "" otherwise.
std::string plant_model_log_lines(const RunConfig& cfg, const Table& table);

// What a table must match to run on this configuration.
TableExpect table_expect(const RunConfig& cfg);
// Checks beyond TableExpect: the law against the plant kind, the arm model size, the output
// map against the table's outputs, the table's plant model against the configuration's (unless
// plant.model_mismatch). The one table-vs-configuration check; `table_name` starts the message.
Status check_table(const RunConfig& cfg, const Table& table, const char* table_name, Error& err);

}  // namespace lqtrack
