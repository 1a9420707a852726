// libFuzzer entry point for the PLANT.toml reader: whatever the bytes, the TOML parser and the
// configuration reader must return a status (no crash, no read outside the buffer, no undefined
// behaviour), a refusal must carry a one-line message, and an accepted configuration must have
// the canonical plant-model text the table check compares.
#include <cstddef>
#include <cstdint>
#include <cstdlib>
#include <cstring>
#include <memory>

#include "lqtrack/config.hpp"
#include "lqtrack/toml.hpp"

namespace lqtrack::fuzz {
// The status of the last input, for the standalone driver's statistics.
int g_last_status = 0;
}  // namespace lqtrack::fuzz

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const char* text = reinterpret_cast<const char*>(data);
  lqtrack::Error err;
  lqtrack::toml::Value root;
  const lqtrack::Status parsed = lqtrack::toml::parse(text, size, "fuzz.toml", root, err);
  if (parsed != lqtrack::Status::kOk && (err.message[0] == '\0' || std::strchr(err.message, '\n'))) {
    std::abort();  // a refusal is one line
  }
  auto cfg = std::make_unique<lqtrack::RunConfig>();
  const lqtrack::Status s = lqtrack::load_config_text(text, size, "fuzz.toml", *cfg, err);
  if ((parsed == lqtrack::Status::kOk) != (s != lqtrack::Status::kConfigSyntax)) {
    std::abort();  // the reader refuses syntax exactly when the parser does
  }
  if (s == lqtrack::Status::kOk) {
    if (cfg->plant_model.compare(0, 5, "kind=") != 0 || cfg->plant_model.size() > 1024) std::abort();
  } else if (err.message[0] == '\0' || std::strchr(err.message, '\n') != nullptr) {
    std::abort();
  }
  lqtrack::fuzz::g_last_status = static_cast<int>(s);
  return 0;
}
