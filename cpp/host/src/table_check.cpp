#include "lqtrack/table_check.hpp"

#include <memory>

#include "lqtrack/table_file.hpp"

namespace lqtrack {

void print_table_summary(const char* path, const Table& table, std::FILE* out) {
  const double duration = static_cast<double>(table.samples()) * table.period();
  const std::string_view prov = table.provenance(), pm = table.plant_model();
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
               "  provenance   %.*s\n"
               "  plant model  %.*s\n",
               path, law_name(table.law()), table.axes(), table.states(), table.feedback(),
               table.inputs(), table.outputs(), static_cast<long long>(table.samples()),
               table.per_sample_gains() ? "per sample" : "constant", table.period(),
               1.0 / table.period(), table.t0(), duration,
               table.stored_as_float32() ? "float32" : "float64",
               table.has_trajectory() ? "yes" : "no", table.model_size(), table.crc(),
               static_cast<int>(prov.size()), prov.data(),
               pm.empty() ? 6 : static_cast<int>(pm.size()), pm.empty() ? "(none)" : pm.data());
}

Status check_table_file(const char* path, const char* plant_path, std::FILE* out, Error& err) {
  TableFile file;
  if (file.load(path, TableExpect{}, err) != Status::kOk) return err.status;
  if (plant_path == nullptr) {
    print_table_summary(path, file.table(), out);
    return Status::kOk;
  }
  auto cfg = std::make_unique<RunConfig>();
  if (load_config_file(plant_path, *cfg, err) != Status::kOk ||
      file.check_expect(path, table_expect(*cfg), err) != Status::kOk ||
      check_table(*cfg, file.table(), path, err) != Status::kOk) {
    return err.status;
  }
  print_table_summary(path, file.table(), out);
  char rate[32];
  std::fprintf(out, "%s: runs on %s (%s, %d axes, %s Hz)\n", path, plant_path, cfg->kind.c_str(),
               cfg->axes, format_shortest(rate, cfg->controller.rate_hz));
  return Status::kOk;
}

}  // namespace lqtrack
