#include "lqtrack/io_frame.hpp"

#include <cmath>
#include <cstring>

#include "lqtrack/crc32.hpp"

namespace lqtrack {

namespace {

// Little-endian on the wire whatever the host's order (the 68020 was big-endian).
void put(std::uint8_t* p, std::uint64_t v, int bytes) {
  for (int i = 0; i < bytes; ++i) p[i] = static_cast<std::uint8_t>(v >> (8 * i));
}
std::uint64_t get(const std::uint8_t* p, int bytes) {
  std::uint64_t v = 0;
  for (int i = 0; i < bytes; ++i) v |= static_cast<std::uint64_t>(p[i]) << (8 * i);
  return v;
}
void put_f64(std::uint8_t* p, double x) {
  std::uint64_t v;
  std::memcpy(&v, &x, 8);
  put(p, v, 8);
}
double get_f64(const std::uint8_t* p) {
  const std::uint64_t v = get(p, 8);
  double x;
  std::memcpy(&x, &v, 8);
  return x;
}

std::size_t frame_bytes(int values, int truth) {
  return kFrameHeaderBytes + 8 * static_cast<std::size_t>(values + truth) + 4;
}

}  // namespace

const char* frame_error_name(FrameError e) {
  switch (e) {
    case FrameError::kOk: return "ok";
    case FrameError::kLength: return "length";
    case FrameError::kMagic: return "magic";
    case FrameError::kVersion: return "version";
    case FrameError::kCrc: return "crc";
    case FrameError::kKind: return "kind";
    case FrameError::kCounts: return "counts";
    case FrameError::kNonFinite: return "non-finite";
    case FrameError::kSession: return "session";
  }
  return "unknown";
}

std::size_t encode_frame(const Frame& f, std::uint8_t* buf) {
  const int truth = f.kind == FrameKind::kInputs ? f.truth : 0;
  std::memset(buf, 0, kFrameHeaderBytes);
  put(buf + 0, kFrameMagic, 4);
  put(buf + 4, kFrameVersion, 2);
  buf[6] = static_cast<std::uint8_t>(f.kind);
  buf[7] = f.flags;
  put(buf + 8, f.session, 4);
  put(buf + 12, static_cast<std::uint64_t>(f.values), 2);
  put(buf + 14, static_cast<std::uint64_t>(truth), 2);
  put(buf + 16, f.seq, 8);
  put(buf + 24, static_cast<std::uint64_t>(f.tick), 8);
  put_f64(buf + 32, f.period);
  put_f64(buf + 40, f.t0);
  std::uint8_t* p = buf + kFrameHeaderBytes;
  for (int i = 0; i < f.values; ++i, p += 8) put_f64(p, f.value[i]);
  for (int i = 0; i < truth; ++i, p += 8) put_f64(p, f.true_value[i]);
  const std::size_t n = frame_bytes(f.values, truth);
  put(buf + n - 4, crc32_update(0, buf, n - 4), 4);
  return n;
}

FrameError decode_frame(const std::uint8_t* buf, std::size_t size, Frame& f) {
  // Order: the cheap structural checks first, so a stray datagram costs a few compares.
  if (size < kFrameHeaderBytes + 4 || size > kMaxFrameBytes) return FrameError::kLength;
  if (get(buf, 4) != kFrameMagic) return FrameError::kMagic;
  if (get(buf + 4, 2) != kFrameVersion) return FrameError::kVersion;
  const int values = static_cast<int>(get(buf + 12, 2)), truth = static_cast<int>(get(buf + 14, 2));
  if (values > kMaxChannels || truth > kMaxChannels) return FrameError::kCounts;
  if (size != frame_bytes(values, truth)) return FrameError::kLength;
  if (get(buf + size - 4, 4) != crc32_update(0, buf, size - 4)) return FrameError::kCrc;
  const std::uint8_t kind = buf[6], flags = buf[7];
  if (kind < 1 || kind > 3) return FrameError::kKind;
  if (kind == static_cast<std::uint8_t>(FrameKind::kInputs) ? (flags & ~kFrameFresh) != 0 : flags != 0) {
    return FrameError::kKind;
  }
  if (truth != 0 && kind != static_cast<std::uint8_t>(FrameKind::kInputs)) return FrameError::kKind;
  const std::uint32_t session = static_cast<std::uint32_t>(get(buf + 8, 4));
  if (session == 0) return FrameError::kSession;
  const double period = get_f64(buf + 32), t0 = get_f64(buf + 40);
  if (!std::isfinite(period) || !std::isfinite(t0)) return FrameError::kNonFinite;
  const std::uint8_t* p = buf + kFrameHeaderBytes;
  for (int i = 0; i < values + truth; ++i) {
    if (!std::isfinite(get_f64(p + 8 * i))) return FrameError::kNonFinite;
  }
  f.kind = static_cast<FrameKind>(kind);
  f.flags = flags;
  f.session = session;
  f.seq = get(buf + 16, 8);
  f.tick = static_cast<std::int64_t>(get(buf + 24, 8));
  f.period = period;
  f.t0 = t0;
  f.values = values;
  f.truth = truth;
  for (int i = 0; i < values; ++i, p += 8) f.value[i] = get_f64(p);
  for (int i = 0; i < truth; ++i, p += 8) f.true_value[i] = get_f64(p);
  return FrameError::kOk;
}

}  // namespace lqtrack
