// Emulated I/O card at the controller rate, wrapping a Plant. Each tick the HIL loop calls
// sample(k) (sensors -> noise -> A/D clamp and quantisation -> injected faults), the controller
// read()s and write()s (D/A clamp and quantisation, held until the next write), then advance()
// steps the plant with dac(). Noise comes from a seeded Rng (normals by its ziggurat, drawn in
// one batch per sample): runs are reproducible bit for bit.
// Everything is sized in configure(); nothing allocates afterwards.
#pragma once

#include <cstdint>
#include <limits>

#include "lqtrack/io.hpp"
#include "lqtrack/plant.hpp"
#include "lqtrack/rng.hpp"
#include "lqtrack/status.hpp"

namespace lqtrack {

// One A/D (or encoder) input channel. Order per sample: value + noise, clamped to [min, max]
// (the converter's range), then rounded to the nearest multiple of quantum.
struct InputChannelParams {
  double quantum = 0.0;    // >= 0; 0 = no quantisation (encoder: 2 pi / counts per revolution)
  double noise_std = 0.0;  // >= 0; Gaussian noise added before the converter
  double min = -std::numeric_limits<double>::infinity();
  double max = std::numeric_limits<double>::infinity();
};

// One D/A output channel: clamp to [min, max], then with bits > 0 the nearest of the 2^bits
// codes min + c (max - min) / 2^bits, c = 0 .. 2^bits - 1 (bits > 0 needs a finite range).
struct OutputChannelParams {
  double min = -std::numeric_limits<double>::infinity();
  double max = std::numeric_limits<double>::infinity();
  int bits = 0;  // 0 = no quantisation, else 1..24
  // >= 0: Gaussian disturbance added to what the plant receives, drawn at every advance()
  // (process noise), from a stream of its own so the measurement noise is unchanged.
  double disturbance_std = 0.0;
};

enum class FaultKind : std::uint8_t {
  kNaN = 0,     // the channel reads NaN
  kPosInf = 1,  // +Inf
  kNegInf = 2,  // -Inf
  kValue = 3,   // a fixed value (e.g. out of range)
  kOffset = 4,  // the true sample plus value (one tick: a spike)
  kStale = 5,   // no fresh sample: read() returns false, the channel keeps its old value
};

const char* fault_kind_name(FaultKind k);  // "nan", "inf", "-inf", "value", "offset", "stale"
// Parses one of those names; false if unknown.
bool parse_fault_kind(const char* name, FaultKind& k);

constexpr int kAllChannels = -1;
constexpr int kMaxFaultEvents = 32;

struct FaultEvent {
  std::int64_t first_tick = 0;  // >= 0
  std::int64_t ticks = 1;       // >= 1: active on ticks first_tick .. first_tick + ticks - 1
  int channel = kAllChannels;   // input channel, or kAllChannels
  FaultKind kind = FaultKind::kNaN;
  double value = 0.0;           // kValue: the reading; kOffset: added; otherwise unused
};

struct IoParams {
  InputChannelParams in[kMaxChannels] = {};    // in[0..plant.sensors())
  OutputChannelParams out[kMaxChannels] = {};  // out[0..plant.inputs())
  std::uint64_t seed = 1;                      // noise generator seed
  int faults = 0;                              // events used, 0..kMaxFaultEvents
  FaultEvent fault[kMaxFaultEvents] = {};      // applied in this order when they overlap
};

class EmulatedIo : public IoCard {
 public:
  // The card keeps a pointer to plant, which must outlive it. Messages name keys as in
  // docs/runtime-config.md's [card] table: `<prefix>.adc_quantum[channel]`,
  // `<prefix>.fault[i].tick`, ...
  Status configure(Plant& plant, const IoParams& p, Error& err, const char* prefix = "card");

  int input_channels() const override { return nin_; }
  int output_channels() const override { return nout_; }
  bool read(double* y) override;          // the sample of the last sample(); false if stale
  void write(const double* u) override;   // D/A: clamp, quantise, hold (non-finite: zero output)

  void sample(std::int64_t tick);  // before the controller reads, at tick k
  void advance();                  // plant.step(dac() + disturbance): one card period
  const double* dac() const { return dac_; }  // what the plant gets
  bool fresh() const { return fresh_; }
  // Non-finite values write() refused (and replaced by the channel's zero output) since reset().
  std::int64_t rejected_writes() const { return rejected_; }
  const double* sampled() const { return y_; }  // last sample, as read() would return it
  void reset();                    // reseed the noise, D/A to its zero output, samples and count to 0
  Plant& plant() const { return *plant_; }

  // The D/A and A/D conversion of one channel (what write() and sample() apply).
  double convert_output(int channel, double u) const;
  double convert_input(int channel, double y) const;

 private:
  Plant* plant_ = nullptr;
  int nin_ = 0, nout_ = 0, nfaults_ = 0;
  IoParams p_;
  Rng rng_;
  Rng dist_rng_;         // the disturbance's stream (seed mixed with a constant)
  int ndisturbed_ = 0;   // outputs with a disturbance
  // Taken from p_ in configure(), so a tick does no per-channel set-up: the channels with
  // noise (in channel order) and their noise_std; each D/A's code count and LSB.
  int nnoisy_ = 0;
  int noisy_[kMaxChannels] = {};
  double noise_std_[kMaxChannels] = {};
  double dac_codes_[kMaxChannels] = {};
  double dac_lsb_[kMaxChannels] = {};
  double dac_zero_[kMaxChannels] = {};  // each D/A's output for 0 (what a non-finite value gets)
  // Unquantised D/As (dac_bits = 0 on every output) write clamp(u, min, max) from these
  // contiguous copies, without dac_convert's per-channel branches.
  bool unquantised_ = false;
  double dac_min_[kMaxChannels] = {}, dac_max_[kMaxChannels] = {};
  std::int64_t rejected_ = 0;
  bool fresh_ = true;
  double raw_[kMaxChannels] = {};
  double y_[kMaxChannels] = {};
  double dac_[kMaxChannels] = {};
};

}  // namespace lqtrack
