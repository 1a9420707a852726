#include "lqtrack/table_check.hpp"

namespace lqtrack {

void print_table_summary(const char* path, const Table& table, std::FILE* out) {
  const double duration = static_cast<double>(table.samples()) * table.period();
  std::fprintf(out,
               "%s: OK\n"
               "  law          %s\n"
               "  axes J       %d\n"
               "  states n     %d\n"
               "  feedback nf  %d\n"
               "  inputs m     %d\n"
               "  outputs p    %d\n"
               "  samples N    %lld\n"
               "  gains        %s\n"
               "  period T     %.17g s (%.9g Hz)\n"
               "  t0           %.17g s\n"
               "  duration     %.9g s\n"
               "  element type %s\n"
               "  trajectory   %s\n"
               "  model        %d values\n"
               "  CRC-32       0x%08x OK\n"
               "  provenance   %s\n",
               path, law_name(table.law()), table.axes(), table.states(), table.feedback(),
               table.inputs(), table.outputs(), static_cast<long long>(table.samples()),
               table.per_sample_gains() ? "per sample" : "constant", table.period(),
               1.0 / table.period(), table.t0(), duration,
               table.stored_as_float32() ? "float32" : "float64",
               table.has_trajectory() ? "yes" : "no", table.model_size(), table.crc(),
               table.provenance());
}

Status check_table_file(const char* path, std::FILE* out, Error& err) {
  Table table;
  if (table.load_file(path, TableExpect{}, err) != Status::kOk) return err.status;
  print_table_summary(path, table, out);
  return Status::kOk;
}

}  // namespace lqtrack
