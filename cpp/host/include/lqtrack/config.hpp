// PLANT.toml -> the emulated hardware's parameter structs and the controller's options
// (every key: docs/runtime-config.md). Read once at start-up; errors name file, line and key.
#pragma once

#include <cstddef>
#include <cstdint>
#include <string>

#include "lqtrack/controller_options.hpp"
#include "lqtrack/hardware.hpp"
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
  int axes = 1;             // plant axes (the arm: 2 task axes)
  int states = 0;           // n per axis (linear kinds; the arm: 4 = q, q')
  int inputs = 1;           // m per axis
  int outputs = 1;          // p per axis
  HardwareParams hardware;  // plant and card, T and t0 set from the table at start-up
  ControllerOptions controller;
  int stalls = 0;
  StallEvent stall[kMaxFaultEvents];
};

// Parse and validate; on failure cfg is unspecified and err names file, line and key.
Status load_config_file(const char* path, RunConfig& cfg, Error& err);
Status load_config_text(const char* text, std::size_t size, const char* name, RunConfig& cfg,
                        Error& err);

// What a table must match to run on this configuration.
TableExpect table_expect(const RunConfig& cfg);
// Checks beyond TableExpect: the law against the plant kind, the arm model size, the output
// map against the table's outputs. `table_name` starts the message.
Status check_table(const RunConfig& cfg, const Table& table, const char* table_name, Error& err);

}  // namespace lqtrack
