#include "lqtrack/plant_server.hpp"

#include <time.h>

#include <cerrno>
#include <cmath>
#include <cstring>

namespace lqtrack {

Status PlantServer::setup(const RunConfig& cfg, const UdpEndpoint& listen, Error& err) {
  cfg_ = cfg;
  // Frames come per card sample (card_steps per control tick). A correct controller skips at
  // most faults.dropout_limit + 1 ticks before it faults: a larger jump is not from it, and
  // stepping it would stall the server.
  max_gap_ = (static_cast<std::int64_t>(cfg_.controller.dropout_limit) + 2) * cfg_.card_steps;
  return sock_.bind(listen, err);
}

bool PlantServer::start_session(const Frame& f, Error& err) {
  // The plant runs on the controller's grid: T and t0 as the table gives them to it.
  if (!hw_.configured() || f.period != period_ || f.t0 != t0_) {
    HardwareParams& hw = cfg_.hardware;
    hw.linear.T = hw.hydraulic.T = hw.arm.T = hw.urdf.T = f.period;
    hw.linear.t0 = hw.hydraulic.t0 = hw.arm.t0 = hw.urdf.t0 = f.t0;
    if (hw_.configure(hw, err) != Status::kOk) return false;
    period_ = f.period;
    t0_ = f.t0;
  } else {
    hw_.reset();
  }
  if (f.values != hw_.io().output_channels()) {
    err.set(Status::kUsage, "a controller with %d outputs, the plant has %d", f.values, hw_.io().output_channels());
    return false;
  }
  session_ = f.session;
  last_seq_ = f.seq;
  seq_ = 0;
  tick_ = 0;
  active_ = true;
  std::memset(y_, 0, sizeof y_);
  return true;
}

void PlantServer::pace(std::int64_t tick) const {
  // An absolute deadline from the tick count: a late tick does not shift the later ones.
  const std::int64_t due = start_ns_ + std::llround(static_cast<double>(tick) * period_ * 1e9);
  timespec ts{};
  ts.tv_sec = static_cast<time_t>(due / 1000000000);
  ts.tv_nsec = static_cast<long>(due % 1000000000);
  while (clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &ts, nullptr) == EINTR) {
    if (stop_ != nullptr && *stop_ != 0) return;
  }
}

void PlantServer::reply(std::int64_t tick) {
  EmulatedIo& io = hw_.io();
  io.sample(tick);
  const double* s = io.sampled();
  const int nin = io.input_channels();
  // Non-finite values never cross: a reading the card could not make (an injected NaN or Inf)
  // goes out as a stale sample holding the last finite values.
  bool finite = io.fresh();
  for (int i = 0; i < nin && finite; ++i) finite = std::isfinite(s[i]);
  if (finite) std::memcpy(y_, s, sizeof(double) * static_cast<std::size_t>(nin));
  Frame& f = out_;
  f.kind = FrameKind::kInputs;
  f.flags = finite ? kFrameFresh : 0;
  f.session = session_;
  f.seq = ++seq_;
  f.tick = tick;
  f.period = period_;
  f.t0 = t0_;
  f.values = nin;
  f.truth = hw_.truth(truth_);  // the true outputs, then each axis's true state
  std::memcpy(f.value, y_, sizeof(double) * static_cast<std::size_t>(nin));
  for (int i = 0; i < f.truth; ++i) f.true_value[i] = std::isfinite(truth_[i]) ? truth_[i] : 0.0;
  const std::size_t n = encode_frame(f, buf_);
  ++c_.sent;
  if (!sock_.send_to(buf_, n, peer_)) ++c_.send_failed;
}

void PlantServer::handle(const std::uint8_t* data, std::size_t size, const sockaddr_in& from) {
  ++c_.received;
  if (active_ && !same_endpoint(from, peer_)) {
    ++c_.foreign;
    return;
  }
  Frame f;
  if (decode_frame(data, size, f) != FrameError::kOk || f.kind == FrameKind::kInputs ||
      !(f.period > 0.0)) {
    ++c_.malformed;
    return;
  }
  if (f.kind == FrameKind::kOutputs && f.tick == 0 && (!active_ || f.session != session_)) {
    Error err;
    if (!start_session(f, err)) {
      ++c_.malformed;
      return;
    }
    peer_ = from;
    last_valid_ns_ = monotonic_ns();
    start_ns_ = last_valid_ns_;
    ++c_.accepted;
    reply(0);
    return;
  }
  if (!active_ || f.session != session_) {
    ++c_.foreign;
    return;
  }
  if (f.seq <= last_seq_) {
    ++c_.duplicate;
    return;
  }
  if (f.kind == FrameKind::kEnd) {
    last_seq_ = f.seq;
    active_ = false;
    ++sessions_;
    ++c_.accepted;
    return;
  }
  EmulatedIo& io = hw_.io();
  if (f.values != io.output_channels() || f.period != period_ || f.t0 != t0_) {
    ++c_.malformed;
    return;
  }
  if (f.tick <= tick_ || f.tick - tick_ > max_gap_) {
    ++c_.out_of_order;
    return;
  }
  last_seq_ = f.seq;
  last_valid_ns_ = monotonic_ns();
  ++c_.accepted;
  for (; tick_ < f.tick - 1; ++tick_) io.advance();  // lost frames: the D/A held its value
  io.write(f.value);
  io.advance();
  tick_ = f.tick;
  if (realtime_) pace(tick_);
  reply(tick_);
}

void PlantServer::serve(const PlantServerOptions& o) {
  realtime_ = o.realtime;
  stop_ = o.stop;
  const auto stopped = [&o] { return o.stop != nullptr && *o.stop != 0; };
  while (!stopped() && (o.sessions == 0 || sessions_ < o.sessions)) {
    // A controller that vanished without its end frame frees the plant after kSessionIdleNs.
    if (active_ && monotonic_ns() - last_valid_ns_ > kSessionIdleNs) active_ = false;
    sockaddr_in from{};
    const long n = sock_.receive(buf_, kMaxFrameBytes, 100000000, &from);
    if (n == UdpSocket::kTimedOut) continue;
    if (n < 0) {
      ++c_.socket_errors;
      continue;
    }
    handle(buf_, static_cast<std::size_t>(n), from);
  }
}

}  // namespace lqtrack
