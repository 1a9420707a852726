#include "lqtrack/udp_card.hpp"

#include <algorithm>
#include <cmath>
#include <cstring>
#include <random>

namespace lqtrack {

void print_link_counters(std::FILE* out, const char* side, const LinkCounters& c) {
  std::fprintf(out,
               "{\"io\": {\"side\": \"%s\", \"sent\": %lld, \"received\": %lld, \"accepted\": %lld, "
               "\"timeouts\": %lld, \"malformed\": %lld, \"foreign\": %lld, \"duplicate\": %lld, "
               "\"out_of_order\": %lld, \"send_failed\": %lld, \"socket_errors\": %lld, "
               "\"rejected_writes\": %lld}}\n",
               side, static_cast<long long>(c.sent), static_cast<long long>(c.received),
               static_cast<long long>(c.accepted), static_cast<long long>(c.timeouts),
               static_cast<long long>(c.malformed), static_cast<long long>(c.foreign),
               static_cast<long long>(c.duplicate), static_cast<long long>(c.out_of_order),
               static_cast<long long>(c.send_failed), static_cast<long long>(c.socket_errors),
               static_cast<long long>(c.rejected_writes));
}

Status UdpCard::open(const UdpEndpoint& plant, int inputs, int outputs, int truth, double timeout_s,
                     Error& err) {
  if (inputs < 0 || inputs > kMaxChannels || outputs < 0 || outputs > kMaxChannels || truth < 0 ||
      truth > kMaxChannels) {
    return err.set(Status::kUsage, "I/O link: %d inputs, %d outputs, %d true outputs; expected 0..%d each",
                   inputs, outputs, truth, kMaxChannels);
  }
  if (!std::isfinite(timeout_s) || !(timeout_s > 0.0) || timeout_s > 60.0) {
    return err.set(Status::kUsage, "--io-timeout %g: expected seconds in (0, 60]", timeout_s);
  }
  if (sock_.connect(plant, err) != Status::kOk) return err.status;
  plant_ = plant;
  nin_ = inputs;
  nout_ = outputs;
  ntruth_ = truth;
  timeout_ns_ = std::llround(timeout_s * 1e9);
  std::random_device rd;  // a fresh session per run: frames of an earlier run are foreign
  do session_ = static_cast<std::uint32_t>(rd()); while (session_ == 0);
  seq_ = last_seq_ = 0;
  fresh_ = false;
  c_ = LinkCounters();
  std::memset(y_, 0, sizeof y_);
  std::memset(u_, 0, sizeof u_);
  std::memset(truth_, 0, sizeof truth_);
  return Status::kOk;
}

bool UdpCard::read(double* y) {
  std::memcpy(y, y_, sizeof(double) * static_cast<std::size_t>(nin_));
  return fresh_;
}

void UdpCard::write(const double* u) {
  for (int i = 0; i < nout_; ++i) {
    if (std::isfinite(u[i])) {
      u_[i] = u[i];
    } else {
      u_[i] = 0.0;
      ++c_.rejected_writes;
    }
  }
}

void UdpCard::exchange(std::int64_t tick, double period, double t0) {
  period_ = period;
  t0_ = t0;
  Frame& f = frame_;
  f.kind = FrameKind::kOutputs;
  f.flags = 0;
  f.session = session_;
  f.seq = ++seq_;
  f.tick = tick;
  f.period = period;
  f.t0 = t0;
  f.values = nout_;
  f.truth = 0;
  std::memcpy(f.value, u_, sizeof(double) * static_cast<std::size_t>(nout_));
  const std::size_t n = encode_frame(f, buf_);
  ++c_.sent;
  if (!sock_.send(buf_, n)) ++c_.send_failed;

  fresh_ = false;
  const std::int64_t deadline = monotonic_ns() + timeout_ns_;
  int after_deadline = 0;  // bounded, so a flood of queued datagrams cannot hold the tick
  for (;;) {
    // Past the deadline, what is already queued still counts: it arrived in time, this
    // process was late to read it (scheduled out on a loaded host).
    const std::int64_t left = std::max<std::int64_t>(0, deadline - monotonic_ns());
    if (left == 0 && ++after_deadline > 2 * kMaxChannels) break;
    sockaddr_in from{};
    const long got = sock_.receive(buf_, kMaxFrameBytes, left, &from);
    if (got == UdpSocket::kTimedOut) break;
    if (got < 0) {
      ++c_.socket_errors;
      continue;
    }
    ++c_.received;
    if (!same_endpoint(from, plant_.addr)) {
      ++c_.foreign;
      continue;
    }
    Frame in;
    if (decode_frame(buf_, static_cast<std::size_t>(got), in) != FrameError::kOk ||
        in.kind != FrameKind::kInputs || in.values != nin_ || in.truth != ntruth_) {
      ++c_.malformed;
      continue;
    }
    if (in.session != session_) {
      ++c_.foreign;
      continue;
    }
    if (in.seq <= last_seq_) {
      ++c_.duplicate;
      continue;
    }
    if (in.tick != tick) {
      ++c_.out_of_order;
      continue;
    }
    last_seq_ = in.seq;
    std::memcpy(y_, in.value, sizeof(double) * static_cast<std::size_t>(nin_));
    std::memcpy(truth_, in.true_value, sizeof(double) * static_cast<std::size_t>(ntruth_));
    fresh_ = (in.flags & kFrameFresh) != 0;
    ++c_.accepted;
    return;
  }
  ++c_.timeouts;
}

void UdpCard::end() {
  Frame& f = frame_;
  f.kind = FrameKind::kEnd;
  f.flags = 0;
  f.session = session_;
  f.seq = ++seq_;
  f.values = 0;
  f.truth = 0;
  f.period = period_;
  f.t0 = t0_;
  const std::size_t n = encode_frame(f, buf_);
  ++c_.sent;
  if (!sock_.send(buf_, n)) ++c_.send_failed;
}

}  // namespace lqtrack
