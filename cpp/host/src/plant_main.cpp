// lqtrack-plant: the built-in emulated hardware of a PLANT.toml (plant and I/O card) as its own
// process, served over the I/O link (docs/io-protocol.md) to `lqtrack-controller --io`.
// Exit status (docs/exit-codes.md): 0 served until its sessions ended or a signal, 2 refused.
#include <signal.h>
#include <unistd.h>

#include <cerrno>
#include <charconv>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <memory>

#include "lqtrack/config.hpp"
#include "lqtrack/exit_codes.hpp"
#include "lqtrack/plant_server.hpp"
#include "lqtrack/udp.hpp"

namespace {

const char kUsage[] =
    "usage: lqtrack-plant --plant PLANT.toml --listen udp://127.0.0.1:PORT [options]\n"
    "\n"
    "Serves the emulated plant and I/O card of PLANT.toml to one lqtrack-controller --io over\n"
    "UDP, in lockstep: each tick's frame from the controller steps the plant one period and is\n"
    "answered with that tick's sample (docs/io-protocol.md).\n"
    "\n"
    "  --plant FILE          the plant and card (docs/runtime-config.md), as the controller's\n"
    "  --listen URL          udp://HOST:PORT to listen on; PORT 0 picks a free port. The address\n"
    "                        is printed as the first line on stdout: `listening on udp://...`\n"
    "  --allow-remote        allow a HOST outside 127.0.0.0/8 (the link has no authentication)\n"
    "  --sessions N          exit after N controller runs have ended (default: until a signal)\n"
    "  --realtime            pace at real time by the plant's own monotonic clock: the sample of\n"
    "                        tick k goes out k periods after the session's tick 0, not before\n"
    "                        (default: lockstep, as fast as the controller asks)\n"
    "  --help                show this help\n"
    "\n"
    "SIGINT, SIGTERM and SIGHUP end it. At exit it prints its link counters as one JSON line on\n"
    "stderr. Exit status: 0 served, 2 refused input.\n";

volatile std::sig_atomic_t g_signal = 0;
extern "C" void on_signal(int sig) { g_signal = sig; }

int refuse(const char* msg) {
  std::fprintf(stderr, "lqtrack-plant: %s\n", msg);
  return lqtrack::kExitBadInput;
}

}  // namespace

int main(int argc, char** argv) {
  const char* plant = nullptr;
  const char* listen = nullptr;
  bool allow_remote = false;
  bool realtime = false;
  long long sessions = 0;
  bool has_sessions = false;
  char msg[256];
  for (int i = 1; i < argc; ++i) {
    const char* f = argv[i];
    if (std::strcmp(f, "--help") == 0 || std::strcmp(f, "-h") == 0) {
      std::fputs(kUsage, stdout);
      return std::fflush(stdout) == 0 ? lqtrack::kExitOk : lqtrack::kExitIo;
    }
  }
  for (int i = 1; i < argc; ++i) {
    const char* f = argv[i];
    if (std::strcmp(f, "--allow-remote") == 0) {
      allow_remote = true;
      continue;
    }
    if (std::strcmp(f, "--realtime") == 0) {
      realtime = true;
      continue;
    }
    const char** slot = std::strcmp(f, "--plant") == 0 ? &plant : std::strcmp(f, "--listen") == 0 ? &listen : nullptr;
    if (slot == nullptr && std::strcmp(f, "--sessions") != 0) {
      std::snprintf(msg, sizeof msg, "%s '%.60s' (see --help)", f[0] == '-' ? "unknown option" : "unexpected argument", f);
      return refuse(msg);
    }
    if (i + 1 >= argc || std::strncmp(argv[i + 1], "--", 2) == 0) {
      std::snprintf(msg, sizeof msg, "%s needs a value (see --help)", f);
      return refuse(msg);
    }
    const char* v = argv[++i];
    if (slot != nullptr) {
      if (*slot != nullptr) {
        std::snprintf(msg, sizeof msg, "%s given twice", f);
        return refuse(msg);
      }
      *slot = v;
    } else {
      const char* end = v + std::strlen(v);
      const auto r = std::from_chars(v, end, sessions);
      if (has_sessions || r.ec != std::errc() || r.ptr != end || sessions < 1) {
        std::snprintf(msg, sizeof msg, "--sessions '%.40s': expected a count >= 1, given once", v);
        return refuse(msg);
      }
      has_sessions = true;
    }
  }
  if (plant == nullptr) return refuse("missing --plant PLANT.toml (see --help)");
  if (listen == nullptr) return refuse("missing --listen udp://HOST:PORT (see --help)");
  lqtrack::Error err;
  lqtrack::UdpEndpoint ep;
  if (lqtrack::parse_udp_url("--listen", listen, allow_remote, true, ep, err) != lqtrack::Status::kOk) {
    return refuse(err.message);
  }
  auto cfg = std::make_unique<lqtrack::RunConfig>();
  if (lqtrack::load_config_file(plant, *cfg, err) != lqtrack::Status::kOk) return refuse(err.message);
  auto server = std::make_unique<lqtrack::PlantServer>();
  if (server->setup(*cfg, ep, err) != lqtrack::Status::kOk) return refuse(err.message);

  struct sigaction sa {};
  sa.sa_handler = on_signal;
  sigemptyset(&sa.sa_mask);
  for (int sig : {SIGINT, SIGTERM, SIGHUP}) sigaction(sig, &sa, nullptr);
  std::signal(SIGPIPE, SIG_IGN);

  char where[64];
  lqtrack::format_endpoint(server->address(), where, sizeof where);
  std::printf("listening on udp://%s\n", where);
  std::fflush(stdout);
  lqtrack::PlantServerOptions o;
  o.sessions = sessions;
  o.stop = &g_signal;
  o.realtime = realtime;
  server->serve(o);
  lqtrack::print_link_counters(stderr, "plant", server->counters());
  return lqtrack::kExitOk;
}
