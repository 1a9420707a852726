// The plant's end of the I/O link (docs/io-protocol.md): the emulated hardware of a PLANT.toml
// (plant + card: quantisation, noise, injected faults) served to one controller over UDP, in
// lockstep. Each valid outputs frame for tick k (k > the last tick served) writes its D/A
// values, steps the plant to tick k and answers with the card's sample of tick k. A tick the
// controller skipped (its frame was lost) is stepped with the D/A held, as a real card holds.
// A valid frame of tick 0 starts a session and binds the server to its sender: while the
// session lasts, frames from any other address or session are foreign. The session ends with
// the controller's end frame, or after kSessionIdleNs without a valid frame; the next tick-0
// frame, from any loopback sender, starts the next one with the plant restarted, so one server
// runs a controller's consecutive runs bit for bit.
// Paced (PlantServerOptions::realtime), the plant keeps its own clock: the sample of tick k is
// sent no earlier than k periods after the session's tick 0 on CLOCK_MONOTONIC, so the plant
// sets a lockstep controller's pace; the samples themselves are the lockstep ones.
#pragma once

#include <csignal>
#include <cstdint>

#include "lqtrack/config.hpp"
#include "lqtrack/hardware.hpp"
#include "lqtrack/io_frame.hpp"
#include "lqtrack/status.hpp"
#include "lqtrack/udp.hpp"
#include "lqtrack/udp_card.hpp"

namespace lqtrack {

constexpr std::int64_t kSessionIdleNs = 5000000000;  // 5 s

struct PlantServerOptions {
  std::int64_t sessions = 0;  // end after this many sessions (0: until stopped)
  const volatile std::sig_atomic_t* stop = nullptr;  // non-zero: end at the next datagram or 0.1 s
  bool realtime = false;  // pace the replies at real time by the plant's own clock
};

class PlantServer {
 public:
  PlantServer() = default;
  PlantServer(const PlantServer&) = delete;
  PlantServer& operator=(const PlantServer&) = delete;

  Status setup(const RunConfig& cfg, const UdpEndpoint& listen, Error& err);
  void serve(const PlantServerOptions& o);  // until o.sessions ended or *o.stop
  sockaddr_in address() const { return sock_.local_address(); }
  const LinkCounters& counters() const { return c_; }
  std::int64_t sessions() const { return sessions_; }

 private:
  void handle(const std::uint8_t* data, std::size_t size, const sockaddr_in& from);
  bool start_session(const Frame& f, Error& err);
  void reply(std::int64_t tick);
  void pace(std::int64_t tick) const;  // sleeps until tick's instant on the plant's clock

  RunConfig cfg_;
  EmulatedHardware hw_;
  UdpSocket sock_;
  bool active_ = false;
  std::int64_t last_valid_ns_ = 0;
  std::int64_t start_ns_ = 0;  // the monotonic instant of the session's tick 0
  bool realtime_ = false;
  const volatile std::sig_atomic_t* stop_ = nullptr;
  sockaddr_in peer_{};
  std::uint32_t session_ = 0;
  std::uint64_t last_seq_ = 0, seq_ = 0;
  std::int64_t tick_ = 0, max_gap_ = 1, sessions_ = 0;
  double period_ = 0.0, t0_ = 0.0;
  double y_[kMaxChannels] = {};
  double truth_[kMaxChannels] = {};
  std::uint8_t buf_[kMaxFrameBytes + 1] = {};
  Frame out_;
  LinkCounters c_;
};

}  // namespace lqtrack
