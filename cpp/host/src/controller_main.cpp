// lqtrack-controller: the deployable controller, run here against emulated hardware.
// Exit status: 0 clean run, 2 refused (flags, configuration, table, files), 3 faulted run.
#include <charconv>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <memory>

#include "lqtrack/config.hpp"
#include "lqtrack/hil.hpp"
#include "lqtrack/run_log.hpp"
#include "lqtrack/table.hpp"
#include "lqtrack/table_check.hpp"

namespace {

const char kUsage[] =
    "usage: lqtrack-controller --tables FILE --plant PLANT.toml --log LOG.csv [options]\n"
    "       lqtrack-controller --check FILE [--plant PLANT.toml]\n"
    "\n"
    "Runs the LQ tracking tables FILE at the controller rate against the emulated hardware\n"
    "described in PLANT.toml (hardware-in-the-loop), writing one log row per tick.\n"
    "\n"
    "  --tables FILE         table file written by `lqtrack generate`\n"
    "  --plant FILE          emulated plant, I/O card and controller configuration\n"
    "                        (docs/runtime-config.md)\n"
    "  --log FILE            per-tick CSV log, written atomically (kept when the run faults)\n"
    "  --duration S          run for S seconds of controller time (default: the table's length)\n"
    "  --realtime            pace ticks at the controller rate; report jitter and missed deadlines\n"
    "  --stats-interval S    print tracking statistics every S seconds as JSON lines on stdout\n"
    "                        (then --log is optional: long runs without a per-tick log)\n"
    "  --check FILE          validate a table file (against --plant if given) and exit 0, or\n"
    "                        non-zero with the reason\n"
    "  --help                show this help\n"
    "\n"
    "Exit status: 0 clean run, 2 refused input, 3 the run faulted (the log shows the fault).\n";

constexpr int kExitRefused = 2;
constexpr int kExitFault = 3;

// Every error of the executable is one stderr line "lqtrack-controller: ...": control characters
// (a newline in a file name or in a table's provenance) are escaped, not printed.
void print_error(const char* msg) {
  std::fputs("lqtrack-controller: ", stderr);
  for (const char* p = msg; *p != '\0'; ++p) {
    const unsigned char c = static_cast<unsigned char>(*p);
    if (c == '\n') {
      std::fputs("\\n", stderr);
    } else if (c < 0x20 || c == 0x7F) {
      std::fprintf(stderr, "\\x%02x", c);
    } else {
      std::fputc(c, stderr);
    }
  }
  std::fputc('\n', stderr);
}

int refuse(const char* msg) {
  print_error(msg);
  return kExitRefused;
}

struct Args {
  const char* tables = nullptr;
  const char* plant = nullptr;
  const char* log = nullptr;
  const char* check = nullptr;
  double duration = 0.0;
  const char* duration_text = nullptr;  // as given, for messages
  bool has_duration = false;
  bool realtime = false;
  double stats_interval = 0.0;
  const char* stats_text = nullptr;
  bool has_stats = false;
};

// A decimal number of seconds: from_chars, unlike strtod, takes no hex, no leading blanks and
// no locale; a leading '+' is allowed.
bool parse_seconds(const char* flag, const char* text, double& out, char* msg, std::size_t size) {
  const char* first = text + (*text == '+' ? 1 : 0);
  const char* last = text + std::strlen(text);
  double v = 0.0;
  const std::from_chars_result r = std::from_chars(first, last, v);
  if (r.ec != std::errc() || r.ptr != last || first == last || !std::isfinite(v) || !(v > 0.0)) {
    std::snprintf(msg, size, "%s '%.40s': expected a %snumber of seconds > 0", flag, text,
                  r.ec == std::errc() && std::isinf(v) ? "finite " : "");
    return false;
  }
  out = v;
  return true;
}

// Returns -1 to continue, else the exit status.
int parse_args(int argc, char** argv, Args& a) {
  char msg[256];
  for (int i = 1; i < argc; ++i) {
    const char* f = argv[i];
    if (std::strcmp(f, "--help") == 0 || std::strcmp(f, "-h") == 0) {
      std::fputs(kUsage, stdout);
      return 0;
    }
  }
  for (int i = 1; i < argc; ++i) {
    const char* f = argv[i];
    const char** slot = nullptr;
    if (std::strcmp(f, "--tables") == 0) slot = &a.tables;
    else if (std::strcmp(f, "--plant") == 0) slot = &a.plant;
    else if (std::strcmp(f, "--log") == 0) slot = &a.log;
    else if (std::strcmp(f, "--check") == 0) slot = &a.check;
    if (slot != nullptr || std::strcmp(f, "--duration") == 0 || std::strcmp(f, "--stats-interval") == 0) {
      if (i + 1 >= argc) {
        std::snprintf(msg, sizeof msg, "%s needs a value (see --help)", f);
        return refuse(msg);
      }
      const char* v = argv[++i];
      if (std::strncmp(v, "--", 2) == 0) {  // `--tables --plant p.toml`: not a file named --plant
        std::snprintf(msg, sizeof msg, "%s needs a value, got the option '%.60s' (see --help)", f, v);
        return refuse(msg);
      }
      if (slot != nullptr) {
        if (*slot != nullptr) {
          std::snprintf(msg, sizeof msg, "%s given twice", f);
          return refuse(msg);
        }
        if (*v == '\0') {
          std::snprintf(msg, sizeof msg, "%s: empty file name", f);
          return refuse(msg);
        }
        *slot = v;
      } else if (std::strcmp(f, "--duration") == 0) {
        if (a.has_duration) return refuse("--duration given twice");
        if (!parse_seconds(f, v, a.duration, msg, sizeof msg)) return refuse(msg);
        a.duration_text = v;
        a.has_duration = true;
      } else {
        if (a.has_stats) return refuse("--stats-interval given twice");
        if (!parse_seconds(f, v, a.stats_interval, msg, sizeof msg)) return refuse(msg);
        a.stats_text = v;
        a.has_stats = true;
      }
    } else if (std::strcmp(f, "--realtime") == 0) {
      if (a.realtime) return refuse("--realtime given twice");
      a.realtime = true;
    } else {
      std::snprintf(msg, sizeof msg, "%s '%.60s' (see --help)",
                    f[0] == '-' ? "unknown option" : "unexpected argument", f);
      return refuse(msg);
    }
  }
  if (a.check != nullptr) {
    if (a.tables || a.log || a.has_duration || a.realtime || a.has_stats) {
      return refuse("--check takes only a table file and optionally --plant (see --help)");
    }
    return -1;
  }
  if (a.tables == nullptr) return refuse("missing --tables FILE (see --help)");
  if (a.plant == nullptr) return refuse("missing --plant PLANT.toml (see --help)");
  if (a.log == nullptr && !a.has_stats) return refuse("missing --log LOG.csv (or --stats-interval S; see --help)");
  if (a.log != nullptr) {
    const char* inputs[][2] = {{"--tables", a.tables}, {"--plant", a.plant}};
    for (const auto& in : inputs) {
      std::error_code ec;  // false when either does not exist yet
      if (std::filesystem::equivalent(a.log, in[1], ec)) {
        std::snprintf(msg, sizeof msg, "--log %.160s is the %s file: the log would overwrite it",
                      a.log, in[0]);
        return refuse(msg);
      }
    }
  }
  return -1;
}

// The summary is printed only once every check has passed: never "OK" and then a refusal.
int check(const Args& a) {
  lqtrack::Error err;
  lqtrack::Table table;
  if (table.load_file(a.check, lqtrack::TableExpect{}, err) != lqtrack::Status::kOk) {
    return refuse(err.message);
  }
  if (a.plant == nullptr) {
    lqtrack::print_table_summary(a.check, table, stdout);
    return 0;
  }
  auto cfg = std::make_unique<lqtrack::RunConfig>();
  if (lqtrack::load_config_file(a.plant, *cfg, err) != lqtrack::Status::kOk) return refuse(err.message);
  if (table.load_file(a.check, lqtrack::table_expect(*cfg), err) != lqtrack::Status::kOk ||
      lqtrack::check_table(*cfg, table, a.check, err) != lqtrack::Status::kOk) {
    return refuse(err.message);
  }
  lqtrack::print_table_summary(a.check, table, stdout);
  char rate[32];
  std::fprintf(stdout, "%s: runs on %s (%s, %d axes, %s Hz)\n", a.check, a.plant, cfg->kind.c_str(),
               cfg->axes, lqtrack::format_shortest(rate, cfg->controller.rate_hz));
  return 0;
}

int run(const Args& a) {
  lqtrack::Error err;
  auto cfg = std::make_unique<lqtrack::RunConfig>();
  if (lqtrack::load_config_file(a.plant, *cfg, err) != lqtrack::Status::kOk) return refuse(err.message);
  auto hil = std::make_unique<lqtrack::HilRun>();
  if (hil->setup(*cfg, a.tables, err) != lqtrack::Status::kOk) return refuse(err.message);
  lqtrack::HilOptions o;
  char msg[512], rate[32];
  lqtrack::format_shortest(rate, cfg->controller.rate_hz);
  // The flags' messages quote the text as given (the HIL run's own would print the parsed value).
  const auto ticks_refused = [&](const char* flag, const char* text) {
    std::snprintf(msg, sizeof msg,
                  "%s '%.40s': expected seconds giving 1 to 2^40 ticks at %s Hz (controller.rate_hz in %.100s)",
                  flag, text, rate, a.plant);
    return refuse(msg);
  };
  if (a.has_duration && hil->ticks_for(a.duration, o.ticks, err) != lqtrack::Status::kOk) {
    return ticks_refused("--duration", a.duration_text);
  }
  std::int64_t stats_ticks = 0;
  if (a.has_stats && hil->ticks_for(a.stats_interval, stats_ticks, err) != lqtrack::Status::kOk) {
    return ticks_refused("--stats-interval", a.stats_text);
  }
  o.realtime = a.realtime;
  o.stats_interval = a.has_stats ? a.stats_interval : 0.0;
  o.stats_out = stdout;
  lqtrack::CsvLog log;
  const std::string models = lqtrack::plant_model_log_lines(hil->config(), hil->table());
  if (a.log != nullptr && log.open(a.log, hil->layout(), err, models.c_str()) != lqtrack::Status::kOk) {
    return refuse(err.message);
  }
  lqtrack::HilResult res;
  if (hil->run(o, a.log ? &log : nullptr, res, err) != lqtrack::Status::kOk) return refuse(err.message);
  if (a.log != nullptr && log.commit(err) != lqtrack::Status::kOk) return refuse(err.message);
  if (a.realtime) {
    std::fprintf(stderr,
                 "{\"realtime\": {\"ticks\": %lld, \"missed_deadlines\": %lld, \"jitter_median_s\": %.9g, "
                 "\"jitter_max_s\": %.9g}}\n",
                 static_cast<long long>(res.ticks), static_cast<long long>(res.realtime.missed),
                 res.realtime.jitter_median, res.realtime.jitter_max);
  }
  if (res.status.fault != lqtrack::Status::kOk) {
    print_error(res.fault);
    return kExitFault;
  }
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  Args a;
  const int rc = parse_args(argc, argv, a);
  if (rc >= 0) return rc;
  return a.check != nullptr ? check(a) : run(a);
}
