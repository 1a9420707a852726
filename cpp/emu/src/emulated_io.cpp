#include "lqtrack/emulated_io.hpp"

#include <cmath>
#include <cstring>
#include <limits>

namespace lqtrack {

namespace {

struct KindName {
  FaultKind kind;
  const char* name;
};
constexpr KindName kKindNames[] = {
    {FaultKind::kNaN, "nan"},       {FaultKind::kPosInf, "inf"},     {FaultKind::kNegInf, "-inf"},
    {FaultKind::kValue, "value"},   {FaultKind::kOffset, "offset"}, {FaultKind::kStale, "stale"},
};

double clamp(double v, double lo, double hi) { return v < lo ? lo : (v > hi ? hi : v); }

// A/D: clamp to the range, then round to the nearest multiple of the quantum (0: none).
inline double adc_convert(const InputChannelParams& c, double y) {
  const double v = clamp(y, c.min, c.max);
  return c.quantum > 0.0 ? c.quantum * std::round(v / c.quantum) : v;
}

// D/A: a NaN becomes the zero output; clamp; with codes > 0 the nearest code min + c lsb.
inline double dac_convert(const OutputChannelParams& c, double codes, double lsb, double u) {
  const double v = clamp(std::isnan(u) ? 0.0 : u, c.min, c.max);
  if (c.bits == 0) return v;
  const double code = clamp(std::round((v - c.min) / lsb), 0.0, codes - 1.0);
  return c.min + code * lsb;
}

}  // namespace

const char* fault_kind_name(FaultKind k) {
  for (const KindName& kn : kKindNames) {
    if (kn.kind == k) return kn.name;
  }
  return "unknown";
}

bool parse_fault_kind(const char* name, FaultKind& k) {
  for (const KindName& kn : kKindNames) {
    if (std::strcmp(kn.name, name) == 0) {
      k = kn.kind;
      return true;
    }
  }
  return false;
}

Status EmulatedIo::configure(Plant& plant, const IoParams& p, Error& err, const char* prefix) {
  plant_ = nullptr;
  nin_ = nout_ = 0;
  const int nin = plant.sensors(), nout = plant.inputs();
  if (nin < 1 || nin > kMaxChannels || nout < 1 || nout > kMaxChannels) {
    return err.set(Status::kConfigRange,
                   "%s: the plant has %d sensors and %d inputs, expected 1..%d each (is it configured?)",
                   prefix, nin, nout, kMaxChannels);
  }
  for (int i = 0; i < nin; ++i) {
    const InputChannelParams& c = p.in[i];
    if (!(c.quantum >= 0.0) || !std::isfinite(c.quantum) || (c.quantum > 0.0 && !std::isnormal(c.quantum))) {
      return err.set(Status::kConfigRange, "%s.adc_quantum[%d] = %.15g, expected 0 (none) or a finite normal value > 0",
                     prefix, i, c.quantum);
    }
    if (!(c.noise_std >= 0.0) || !std::isfinite(c.noise_std)) {
      return err.set(Status::kConfigRange, "%s.noise_std[%d] = %.15g, expected a finite value >= 0", prefix, i,
                     c.noise_std);
    }
    if (std::isnan(c.min) || std::isnan(c.max) || !(c.min < c.max)) {
      return err.set(Status::kConfigRange, "%s.adc_min[%d], adc_max[%d] = %.15g, %.15g, expected adc_min < adc_max",
                     prefix, i, i, c.min, c.max);
    }
  }
  for (int i = 0; i < nout; ++i) {
    const OutputChannelParams& c = p.out[i];
    if (std::isnan(c.min) || std::isnan(c.max) || !(c.min < c.max) || !(c.min <= 0.0 && c.max >= 0.0)) {
      return err.set(Status::kConfigRange,
                     "%s.dac_min[%d], dac_max[%d] = %.15g, %.15g, expected dac_min <= 0 <= dac_max, dac_min < dac_max",
                     prefix, i, i, c.min, c.max);
    }
    if (!(c.disturbance_std >= 0.0) || !std::isfinite(c.disturbance_std)) {
      return err.set(Status::kConfigRange, "%s.disturbance_std[%d] = %.15g, expected a finite value >= 0",
                     prefix, i, c.disturbance_std);
    }
    if (c.bits < 0 || c.bits > 24) {
      return err.set(Status::kConfigRange, "%s.dac_bits[%d] = %d, expected 0..24 (0 for none)", prefix, i,
                     c.bits);
    }
    if (c.bits > 0 && !(std::isfinite(c.min) && std::isfinite(c.max))) {
      return err.set(Status::kConfigRange,
                     "%s.dac_bits[%d] = %d needs a finite range, found [%.15g, %.15g]", prefix, i, c.bits,
                     c.min, c.max);
    }
  }
  if (p.faults < 0 || p.faults > kMaxFaultEvents) {
    return err.set(Status::kConfigRange, "%s.fault: %d events, expected 0..%d", prefix, p.faults,
                   kMaxFaultEvents);
  }
  for (int e = 0; e < p.faults; ++e) {
    const FaultEvent& f = p.fault[e];
    if (f.first_tick < 0) {
      return err.set(Status::kConfigRange, "%s.fault[%d].tick = %lld, expected >= 0", prefix, e,
                     static_cast<long long>(f.first_tick));
    }
    if (f.ticks < 1) {
      return err.set(Status::kConfigRange, "%s.fault[%d].ticks = %lld, expected >= 1", prefix, e,
                     static_cast<long long>(f.ticks));
    }
    if (f.channel != kAllChannels && (f.channel < 0 || f.channel >= nin)) {
      return err.set(Status::kConfigRange, "%s.fault[%d].channel = %d, expected 0..%d or all", prefix, e,
                     f.channel, nin - 1);
    }
    if (std::strcmp(fault_kind_name(f.kind), "unknown") == 0) {
      return err.set(Status::kConfigRange, "%s.fault[%d].kind = %d, expected nan, inf, -inf, value, offset or stale",
                     prefix, e, static_cast<int>(f.kind));
    }
    if ((f.kind == FaultKind::kValue || f.kind == FaultKind::kOffset) && !std::isfinite(f.value)) {
      return err.set(Status::kConfigRange, "%s.fault[%d].value = %.15g, expected a finite value", prefix, e,
                     f.value);
    }
  }
  p_ = p;
  plant_ = &plant;
  nin_ = nin;
  nout_ = nout;
  nfaults_ = p.faults;
  nnoisy_ = 0;
  ndisturbed_ = 0;
  for (int i = 0; i < nout; ++i) ndisturbed_ += p.out[i].disturbance_std > 0.0 ? 1 : 0;
  for (int i = 0; i < nin; ++i) {
    if (p.in[i].noise_std > 0.0) {
      noisy_[nnoisy_] = i;
      noise_std_[nnoisy_++] = p.in[i].noise_std;
    }
  }
  for (int i = 0; i < kMaxChannels; ++i) {
    const OutputChannelParams& c = p.out[i];
    dac_codes_[i] = i < nout && c.bits > 0 ? std::ldexp(1.0, c.bits) : 0.0;
    dac_lsb_[i] = i < nout && c.bits > 0 ? (c.max - c.min) / dac_codes_[i] : 0.0;
  }
  for (int i = 0; i < nout; ++i) {
    // The range can overflow (dac_min/max = -+1e308): its code step and zero code must be numbers.
    if (p.out[i].bits > 0 && !std::isnormal(dac_lsb_[i])) {
      plant_ = nullptr;
      return err.set(Status::kConfigRange,
                     "%s.dac_min[%d], dac_max[%d] = %.15g, %.15g with dac_bits[%d] = %d: the code step "
                     "(dac_max - dac_min) / 2^%d = %.15g, expected a finite normal number",
                     prefix, i, i, p.out[i].min, p.out[i].max, i, p.out[i].bits, p.out[i].bits, dac_lsb_[i]);
    }
    dac_zero_[i] = dac_convert(p.out[i], dac_codes_[i], dac_lsb_[i], 0.0);
    if (!std::isfinite(dac_zero_[i])) {
      plant_ = nullptr;
      return err.set(Status::kConfigRange, "%s.dac_min[%d], dac_max[%d] = %.15g, %.15g give no finite zero output",
                     prefix, i, i, p.out[i].min, p.out[i].max);
    }
  }
  unquantised_ = true;
  for (int i = 0; i < nout_; ++i) {
    unquantised_ = unquantised_ && p.out[i].bits == 0;
    dac_min_[i] = p.out[i].min;
    dac_max_[i] = p.out[i].max;
  }
  ziggurat_layers();  // the generator's tables are built now, never inside a tick
  reset();
  return Status::kOk;
}

void EmulatedIo::reset() {
  rng_.reseed(p_.seed);
  dist_rng_.reseed(p_.seed ^ 0x9e3779b97f4a7c15ULL);
  fresh_ = true;
  rejected_ = 0;
  for (int i = 0; i < kMaxChannels; ++i) {
    raw_[i] = 0.0;
    y_[i] = 0.0;
    dac_[i] = i < nout_ ? convert_output(i, 0.0) : 0.0;
  }
}

// A D/A takes a number: a NaN from the controller becomes the zero output.
double EmulatedIo::convert_output(int channel, double u) const {
  return dac_convert(p_.out[channel], dac_codes_[channel], dac_lsb_[channel], u);
}

double EmulatedIo::convert_input(int channel, double y) const {
  return adc_convert(p_.in[channel], y);
}

// The last line before the plant (like PX4_ISFINITE on an actuator output): a NaN or +-Inf
// never reaches the D/A. The channel gets its zero output instead (valve closed, no torque),
// not its last value, which may be a fully open valve; each such value is counted.
void EmulatedIo::write(const double* u) {
  if (unquantised_) {  // dac_convert of a finite u with dac_bits = 0 is clamp(u, min, max)
    int rejected = 0;
    for (int i = 0; i < nout_; ++i) {
      const double v = u[i];
      const bool ok = std::isfinite(v);
      dac_[i] = ok ? clamp(v, dac_min_[i], dac_max_[i]) : dac_zero_[i];
      rejected += ok ? 0 : 1;
    }
    rejected_ += rejected;
    return;
  }
  for (int i = 0; i < nout_; ++i) {
    const double v = std::isfinite(u[i]) ? dac_convert(p_.out[i], dac_codes_[i], dac_lsb_[i], u[i])
                                         : std::numeric_limits<double>::quiet_NaN();
    if (std::isfinite(v)) {
      dac_[i] = v;
    } else {
      dac_[i] = dac_zero_[i];
      ++rejected_;
    }
  }
}

bool EmulatedIo::read(double* y) {
  for (int i = 0; i < nin_; ++i) y[i] = y_[i];
  return fresh_;
}

void EmulatedIo::sample(std::int64_t tick) {
  plant_->sense(raw_);
  // Noise is drawn every tick for every noisy channel in channel order, faulted or not, so the
  // stream depends only on the tick count.
  double z[kMaxChannels];
  rng_.normals(z, nnoisy_);
  for (int n = 0; n < nnoisy_; ++n) raw_[noisy_[n]] += noise_std_[n] * z[n];
  fresh_ = true;
  if (nfaults_ == 0) {  // nothing to inject: every channel fresh
    for (int i = 0; i < nin_; ++i) y_[i] = adc_convert(p_.in[i], raw_[i]);
    return;
  }
  double now[kMaxChannels];
  bool stale[kMaxChannels];
  for (int i = 0; i < nin_; ++i) {
    now[i] = adc_convert(p_.in[i], raw_[i]);
    stale[i] = false;
  }
  for (int e = 0; e < nfaults_; ++e) {
    const FaultEvent& f = p_.fault[e];
    if (tick < f.first_tick || tick - f.first_tick >= f.ticks) continue;
    const int lo = f.channel == kAllChannels ? 0 : f.channel;
    const int hi = f.channel == kAllChannels ? nin_ : f.channel + 1;
    for (int i = lo; i < hi; ++i) {
      switch (f.kind) {
        case FaultKind::kNaN: now[i] = std::numeric_limits<double>::quiet_NaN(); break;
        case FaultKind::kPosInf: now[i] = std::numeric_limits<double>::infinity(); break;
        case FaultKind::kNegInf: now[i] = -std::numeric_limits<double>::infinity(); break;
        case FaultKind::kValue: now[i] = f.value; break;
        case FaultKind::kOffset: now[i] += f.value; break;
        case FaultKind::kStale:
          stale[i] = true;
          fresh_ = false;
          break;
      }
    }
  }
  for (int i = 0; i < nin_; ++i) {
    if (!stale[i]) y_[i] = now[i];
  }
}

void EmulatedIo::advance() {
  if (ndisturbed_ == 0) {
    plant_->step(dac_);
    return;
  }
  double z[kMaxChannels], v[kMaxChannels];
  dist_rng_.normals(z, nout_);
  for (int i = 0; i < nout_; ++i) v[i] = dac_[i] + p_.out[i].disturbance_std * z[i];
  plant_->step(v);
}

}  // namespace lqtrack
