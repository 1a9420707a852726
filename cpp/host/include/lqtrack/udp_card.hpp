// The controller's end of the I/O link (docs/io-protocol.md): an IoCard whose samples come
// from a plant process over UDP. Once per tick, before the controller reads, exchange() sends
// the D/A values written in the last tick and waits up to the timeout for this tick's sample.
// A frame that is malformed, from another sender or session, replayed, duplicated or out of
// order is counted and dropped; a tick without a valid sample is a stale sample, which the
// controller's dropout check counts (faults.dropout_limit). Non-finite values never cross.
#pragma once

#include <cstdint>
#include <cstdio>

#include "lqtrack/io.hpp"
#include "lqtrack/io_frame.hpp"
#include "lqtrack/status.hpp"
#include "lqtrack/udp.hpp"

namespace lqtrack {

struct LinkCounters {
  std::int64_t sent = 0;          // frames sent
  std::int64_t received = 0;      // datagrams received
  std::int64_t accepted = 0;      // ... that became a sample
  std::int64_t timeouts = 0;      // ticks without a valid sample in time
  std::int64_t malformed = 0;     // refused by decode_frame, or counts/kind not as configured
  std::int64_t foreign = 0;       // another sender or another session
  std::int64_t duplicate = 0;     // a sequence number not above the last accepted (replay, copy)
  std::int64_t out_of_order = 0;  // a sample of another tick (late, or from the future)
  std::int64_t send_failed = 0;
  std::int64_t socket_errors = 0;
  std::int64_t rejected_writes = 0;  // non-finite D/A values, sent as 0 instead
};

// One JSON line {"io": {...}} of the counters, for stderr at the end of a run.
void print_link_counters(std::FILE* out, const char* side, const LinkCounters& c);

class UdpCard : public IoCard {
 public:
  // inputs/outputs/truth: channel counts as configured (the plant's sensors, inputs, outputs).
  Status open(const UdpEndpoint& plant, int inputs, int outputs, int truth, double timeout_s,
              Error& err);
  int input_channels() const override { return nin_; }
  int output_channels() const override { return nout_; }
  bool read(double* y) override;
  void write(const double* u) override;

  void exchange(std::int64_t tick, double period, double t0);
  void end();  // tells the plant the session is over
  const double* truth() const { return truth_; }  // the plant's true outputs at the last sample
  const LinkCounters& counters() const { return c_; }
  std::uint32_t session() const { return session_; }

 private:
  UdpSocket sock_;
  UdpEndpoint plant_;
  int nin_ = 0, nout_ = 0, ntruth_ = 0;
  std::int64_t timeout_ns_ = 0;
  std::uint32_t session_ = 0;
  std::uint64_t seq_ = 0, last_seq_ = 0;
  bool fresh_ = false;
  double period_ = 0.0, t0_ = 0.0;
  double y_[kMaxChannels] = {};
  double u_[kMaxChannels] = {};
  double truth_[kMaxChannels] = {};
  std::uint8_t buf_[kMaxFrameBytes + 1] = {};
  Frame frame_;
  LinkCounters c_;
};

}  // namespace lqtrack
