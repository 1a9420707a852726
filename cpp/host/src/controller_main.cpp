// lqtrack-controller: the deployable controller, run here against emulated hardware.
// Exit status (docs/exit-codes.md): 0 clean run, 2 refused (flags, configuration, table, files),
// 3 faulted run, 4 an output could not be written, 128 + n ended by signal n.
#include <fcntl.h>
#include <signal.h>
#include <unistd.h>

#include <cerrno>
#include <charconv>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <memory>

#include "lqtrack/config.hpp"
#include "lqtrack/exit_codes.hpp"
#include "lqtrack/hil.hpp"
#include "lqtrack/run_log.hpp"
#include "lqtrack/table.hpp"
#include "lqtrack/table_check.hpp"
#include "lqtrack/udp.hpp"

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
    "  --reference FILE|-    preview tables: stream the reference from FILE or stdin (format:\n"
    "                        docs/runtime-config.md); the run lasts until its 'end' line\n"
    "  --realtime            pace ticks at the controller rate; report jitter and missed deadlines\n"
    "  --stats-interval S    print tracking statistics every S seconds as JSON lines on stdout\n"
    "                        (then --log is optional: long runs without a per-tick log)\n"
    "  --log-buffer S        --realtime: seconds of log rows the writer thread may fall behind\n"
    "                        before the run stops as an I/O error (default 10)\n"
    "  --io udp://HOST:PORT  the plant is a process at HOST:PORT (lqtrack-plant, or the real\n"
    "                        hardware's gateway) instead of the built-in emulation\n"
    "                        (docs/io-protocol.md); HOST must be a loopback address unless\n"
    "                        --allow-remote\n"
    "  --io-timeout S        --io: seconds to wait for each tick's sample before it counts as\n"
    "                        stale (default 1; with --realtime at most the period)\n"
    "  --allow-remote        --io: allow a plant address outside 127.0.0.0/8\n"
    "  --check FILE          validate a table file (against --plant if given) and exit 0, or\n"
    "                        non-zero with the reason\n"
    "  --help                show this help\n"
    "\n"
    "SIGINT, SIGTERM and SIGHUP end the run after the current tick; the log is kept, its last\n"
    "line `# truncated: ...`.\n"
    "\n"
    "Exit status: 0 clean run, 2 refused input, 3 the run faulted (the log shows the fault),\n"
    "4 an output (log, stdout) could not be written, 128+n ended by signal n.\n";

using lqtrack::kExitBadInput;
using lqtrack::kExitFault;
using lqtrack::kExitIo;
using lqtrack::kExitOk;
using lqtrack::kExitSignal;

// The signal that asked the run to end (0: none); set by the handler, read between ticks.
volatile std::sig_atomic_t g_signal = 0;

extern "C" void on_signal(int sig) { g_signal = sig; }

const char* signal_name(int sig) {
  switch (sig) {
    case SIGINT: return "SIGINT";
    case SIGTERM: return "SIGTERM";
    case SIGHUP: return "SIGHUP";
    default: return "a signal";
  }
}

// SIGINT, SIGTERM, SIGHUP end the run between ticks. SA_RESTART keeps a write to the log from
// being cut by one; clock_nanosleep returns EINTR regardless, so a paced run stops at once.
// SIGPIPE is ignored: a closed stdout is an I/O error to report (exit 4), not a silent death
// that would leave the log's temp file behind.
void install_signal_handlers() {
  struct sigaction sa {};
  sa.sa_handler = on_signal;
  sigemptyset(&sa.sa_mask);
  sa.sa_flags = SA_RESTART;
  for (int sig : {SIGINT, SIGTERM, SIGHUP}) sigaction(sig, &sa, nullptr);
  std::signal(SIGPIPE, SIG_IGN);
}

// A closed stdin, stdout or stderr (`>&-`) is opened on /dev/null, so that the log file can
// never get descriptor 1 and receive the statistics lines. Returns whether stdout was closed.
bool guard_standard_descriptors() {
  bool stdout_closed = false;
  for (int fd = 0; fd <= 2; ++fd) {
    if (::fcntl(fd, F_GETFD) != -1 || errno != EBADF) continue;
    if (fd == 1) stdout_closed = true;
    const int null = ::open("/dev/null", fd == 0 ? O_RDONLY : O_WRONLY);
    if (null >= 0 && null != fd) {
      ::dup2(null, fd);
      ::close(null);
    }
  }
  return stdout_closed;
}

bool g_stdout_closed = false;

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
  return kExitBadInput;
}

// Exit 4 when what was printed on stdout did not arrive (a full disk, a closed stdout or pipe).
int finish_stdout(int status) {
  errno = 0;
  if (!g_stdout_closed && std::fflush(stdout) == 0 && std::ferror(stdout) == 0) return status;
  char msg[160];
  std::snprintf(msg, sizeof msg, "cannot write to stdout: %s",
                g_stdout_closed ? "it is closed" : std::strerror(errno ? errno : EIO));
  print_error(msg);
  return kExitIo;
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
  double log_buffer = 10.0;
  const char* log_buffer_text = nullptr;
  bool has_log_buffer = false;
  const char* io = nullptr;
  double io_timeout = 1.0;
  bool has_io_timeout = false;
  bool allow_remote = false;
  const char* reference = nullptr;  // --reference: the streamed reference of a preview table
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
      return finish_stdout(kExitOk);
    }
  }
  for (int i = 1; i < argc; ++i) {
    const char* f = argv[i];
    const char** slot = nullptr;
    if (std::strcmp(f, "--tables") == 0) slot = &a.tables;
    else if (std::strcmp(f, "--plant") == 0) slot = &a.plant;
    else if (std::strcmp(f, "--log") == 0) slot = &a.log;
    else if (std::strcmp(f, "--check") == 0) slot = &a.check;
    else if (std::strcmp(f, "--io") == 0) slot = &a.io;
    else if (std::strcmp(f, "--reference") == 0) slot = &a.reference;
    if (slot != nullptr || std::strcmp(f, "--duration") == 0 || std::strcmp(f, "--stats-interval") == 0 ||
        std::strcmp(f, "--log-buffer") == 0 || std::strcmp(f, "--io-timeout") == 0) {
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
      } else if (std::strcmp(f, "--log-buffer") == 0) {
        if (a.has_log_buffer) return refuse("--log-buffer given twice");
        if (!parse_seconds(f, v, a.log_buffer, msg, sizeof msg)) return refuse(msg);
        a.log_buffer_text = v;
        a.has_log_buffer = true;
      } else if (std::strcmp(f, "--io-timeout") == 0) {
        if (a.has_io_timeout) return refuse("--io-timeout given twice");
        if (!parse_seconds(f, v, a.io_timeout, msg, sizeof msg)) return refuse(msg);
        a.has_io_timeout = true;
      } else {
        if (a.has_stats) return refuse("--stats-interval given twice");
        if (!parse_seconds(f, v, a.stats_interval, msg, sizeof msg)) return refuse(msg);
        a.stats_text = v;
        a.has_stats = true;
      }
    } else if (std::strcmp(f, "--realtime") == 0) {
      if (a.realtime) return refuse("--realtime given twice");
      a.realtime = true;
    } else if (std::strcmp(f, "--allow-remote") == 0) {
      if (a.allow_remote) return refuse("--allow-remote given twice");
      a.allow_remote = true;
    } else {
      std::snprintf(msg, sizeof msg, "%s '%.60s' (see --help)",
                    f[0] == '-' ? "unknown option" : "unexpected argument", f);
      return refuse(msg);
    }
  }
  if (a.check != nullptr) {
    if (a.tables || a.log || a.reference || a.has_duration || a.realtime || a.has_stats || a.has_log_buffer ||
        a.io || a.has_io_timeout || a.allow_remote) {
      return refuse("--check takes only a table file and optionally --plant (see --help)");
    }
    return -1;
  }
  if (a.tables == nullptr) return refuse("missing --tables FILE (see --help)");
  if (a.plant == nullptr) return refuse("missing --plant PLANT.toml (see --help)");
  if (a.log == nullptr && !a.has_stats) return refuse("missing --log LOG.csv (or --stats-interval S; see --help)");
  if (a.has_log_buffer && !a.realtime) return refuse("--log-buffer needs --realtime (batch runs write inline)");
  if ((a.has_io_timeout || a.allow_remote) && a.io == nullptr) {
    return refuse(a.allow_remote ? "--allow-remote needs --io udp://HOST:PORT" : "--io-timeout needs --io udp://HOST:PORT");
  }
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
  if (lqtrack::check_table_file(a.check, a.plant, stdout, err) != lqtrack::Status::kOk) {
    return refuse(err.message);
  }
  return finish_stdout(kExitOk);
}

int run(const Args& a) {
  lqtrack::Error err;
  char msg[512], rate[32];
  if (a.has_stats && g_stdout_closed) {
    print_error("--stats-interval: cannot write the statistics to stdout: it is closed");
    return kExitIo;
  }
  auto cfg = std::make_unique<lqtrack::RunConfig>();
  if (lqtrack::load_config_file(a.plant, *cfg, err) != lqtrack::Status::kOk) return refuse(err.message);
  lqtrack::RemoteIo remote;
  if (a.io != nullptr) {
    if (lqtrack::parse_udp_url("--io", a.io, a.allow_remote, false, remote.plant, err) != lqtrack::Status::kOk) {
      return refuse(err.message);
    }
    remote.timeout = a.io_timeout;
    if (a.realtime && a.io_timeout > 1.0 / cfg->controller.rate_hz) {
      if (a.has_io_timeout) {
        std::snprintf(msg, sizeof msg, "--io-timeout %g s with --realtime: expected at most the period, %g s",
                      a.io_timeout, 1.0 / cfg->controller.rate_hz);
        return refuse(msg);
      }
      remote.timeout = 0.5 / cfg->controller.rate_hz;  // half a period: the rest is the tick's
    }
  }
  auto hil = std::make_unique<lqtrack::HilRun>();
  hil->set_reference(a.reference);
  if (hil->setup(*cfg, a.tables, err, a.io ? &remote : nullptr) != lqtrack::Status::kOk) return refuse(err.message);
  lqtrack::HilOptions o;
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
  // The ring is taken before the first tick; 2^24 rows bounds it (1.3 GB at 8 axes).
  if (a.has_log_buffer && (hil->ticks_for(a.log_buffer, o.ring_rows, err) != lqtrack::Status::kOk ||
                           o.ring_rows > (std::int64_t{1} << 24))) {
    std::snprintf(msg, sizeof msg, "--log-buffer '%.40s': expected seconds giving 1 to 2^24 rows at %s Hz",
                  a.log_buffer_text, rate);
    return refuse(msg);
  }
  if (!a.has_log_buffer) o.ring_rows = std::max<std::int64_t>(1, std::llround(a.log_buffer * cfg->controller.rate_hz));
  o.realtime = a.realtime;
  o.stats_interval = a.has_stats ? a.stats_interval : 0.0;
  o.stats_out = stdout;
  o.stop = &g_signal;
  lqtrack::CsvLog log;
  const std::string models = lqtrack::plant_model_log_lines(hil->config(), hil->table());
  if (a.log != nullptr && log.open(a.log, hil->layout(), err, models.c_str()) != lqtrack::Status::kOk) {
    return refuse(err.message);
  }
  lqtrack::HilResult res;
  if (hil->run(o, a.log ? &log : nullptr, res, err) != lqtrack::Status::kOk) return refuse(err.message);
  const bool faulted = res.status.fault != lqtrack::Status::kOk;
  if (a.realtime) {
    std::fprintf(stderr,
                 "{\"realtime\": {\"ticks\": %lld, \"missed_deadlines\": %lld, \"jitter_median_s\": %.9g, "
                 "\"jitter_max_s\": %.9g, \"writer_backlog_max\": %lld}}\n",
                 static_cast<long long>(res.ticks), static_cast<long long>(res.realtime.missed),
                 res.realtime.jitter_median, res.realtime.jitter_max,
                 static_cast<long long>(res.realtime.backlog_max));
  }
  if (a.io != nullptr) lqtrack::print_link_counters(stderr, "controller", hil->link_counters());
  // Output errors first, the fault line last: a fault is never lost behind an I/O error, and
  // the last line is what a caller shows.
  int status = faulted ? kExitFault : kExitOk;
  if (res.output_failed) {
    log.abandon();  // its rows stop short of what ran: nothing under the log's name
    print_error(res.output_error);
    status = faulted ? kExitFault : kExitIo;
  } else {
    if (res.stopped && a.log != nullptr) {
      std::snprintf(msg, sizeof msg, "%s (signal %d) after %lld ticks", signal_name(g_signal),
                    static_cast<int>(g_signal), static_cast<long long>(res.ticks));
      log.mark_truncated(msg);
    }
    if (a.log != nullptr && log.commit(err) != lqtrack::Status::kOk) {
      print_error(err.message);
      status = faulted ? kExitFault : kExitIo;
    } else if (res.stopped) {
      std::snprintf(msg, sizeof msg, "stopped by %s after %lld ticks%s%s%s", signal_name(g_signal),
                    static_cast<long long>(res.ticks), a.log ? "; the log " : "", a.log ? a.log : "",
                    a.log ? " ends with '# truncated'" : "");
      print_error(msg);
    }
  }
  if (hil->reference_error()[0] != '\0') print_error(hil->reference_error());
  if (faulted) print_error(res.fault);
  if (res.stopped) return kExitSignal + static_cast<int>(g_signal);
  return status;
}

}  // namespace

int main(int argc, char** argv) {
  install_signal_handlers();
  g_stdout_closed = guard_standard_descriptors();
  Args a;
  const int rc = parse_args(argc, argv, a);
  if (rc >= 0) return rc;
  const int status = a.check != nullptr ? check(a) : run(a);
  // A run's statistics lines were checked as they went; this catches a final flush failure.
  if (a.check == nullptr && a.has_stats && status == kExitOk) return finish_stdout(status);
  return status;
}
