// `lqtrack-controller --check FILE [--plant PLANT.toml]`: validate a table file with the one
// C++ reader (lqtrack::TableFile over lqtrack::Table) and print its summary.
#pragma once

#include <cstdio>

#include "lqtrack/config.hpp"
#include "lqtrack/status.hpp"
#include "lqtrack/table.hpp"

namespace lqtrack {

// The summary of a loaded table (law, dimensions, period, duration, element type, CRC,
// provenance, plant model), starting "PATH: OK".
void print_table_summary(const char* path, const Table& table, std::FILE* out);

// Maps and validates path (CRC and finiteness streamed over the read-only mapping, no copy);
// with plant_path, then loads that PLANT.toml and checks the table against it (TableExpect,
// then check_table) -- so a damaged table is reported before a bad PLANT.toml. Only when every
// check has passed is the summary (and, with a plant, a "runs on" line) written to out: never
// "OK" and then a refusal. Otherwise nothing is written and err holds one line for the caller.
Status check_table_file(const char* path, const char* plant_path, std::FILE* out, Error& err);

}  // namespace lqtrack
