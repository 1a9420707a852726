// `lqtrack-controller --check FILE`: validate a table file with the C++ reader.
#pragma once

#include <cstdio>

#include "lqtrack/status.hpp"
#include "lqtrack/table.hpp"

namespace lqtrack {

// The summary of a loaded table (law, dimensions, period, duration, element type, CRC,
// provenance), starting "PATH: OK".
void print_table_summary(const char* path, const Table& table, std::FILE* out);

// Loads path with no controller expectations. On success writes a summary (law, dimensions,
// period, duration, element type, CRC, provenance) to out; otherwise nothing is written and err
// holds one line "PATH: reason" for the caller to print.
Status check_table_file(const char* path, std::FILE* out, Error& err);

}  // namespace lqtrack
