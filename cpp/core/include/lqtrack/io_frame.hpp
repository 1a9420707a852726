// The I/O link's datagram (docs/io-protocol.md): one frame per message between a controller
// and the hardware (or its emulation) on the far side of the boundary. Encoding and checking
// only, no sockets: a board's fieldbus driver would use the same two functions. Nothing here
// allocates; a frame never exceeds kMaxFrameBytes.
#pragma once

#include <cstddef>
#include <cstdint>

#include "lqtrack/io.hpp"

namespace lqtrack {

constexpr std::uint32_t kFrameMagic = 0x4F49514C;  // "LQIO" little-endian
constexpr std::uint16_t kFrameVersion = 1;
constexpr std::size_t kFrameHeaderBytes = 48;
constexpr std::size_t kMaxFrameBytes = kFrameHeaderBytes + 8 * 2 * kMaxChannels + 4;

enum class FrameKind : std::uint8_t {
  kOutputs = 1,  // controller -> plant: the D/A values written at tick - 1; asks for tick's sample
  kInputs = 2,   // plant -> controller: the A/D values of tick (and, emulated, the true outputs)
  kEnd = 3,      // controller -> plant: the session is over
};

constexpr std::uint8_t kFrameFresh = 1;  // kInputs: the card had a fresh sample

struct Frame {
  FrameKind kind = FrameKind::kOutputs;
  std::uint8_t flags = 0;
  std::uint32_t session = 0;  // chosen by the controller per run, never 0
  std::uint64_t seq = 0;      // per sender, strictly increasing within a session
  std::int64_t tick = 0;
  double period = 0.0;        // the controller's T (s) and t0, so the plant steps on its grid
  double t0 = 0.0;
  int values = 0;             // 0..kMaxChannels
  int truth = 0;              // 0..kMaxChannels, kInputs only
  double value[kMaxChannels] = {};
  double true_value[kMaxChannels] = {};
};

// Why a datagram was refused; kOk for a well-formed frame.
enum class FrameError : std::uint8_t {
  kOk = 0,
  kLength,     // shorter than a header, or not the length its counts give
  kMagic,
  kVersion,    // another protocol version
  kCrc,
  kKind,       // unknown kind, unknown flag bit, truth in a non-inputs frame, reserved not 0
  kCounts,     // counts over kMaxChannels
  kNonFinite,  // a value, period or t0 not finite (never accepted as an output or a sample)
  kSession,    // session 0
};

const char* frame_error_name(FrameError e);

// Writes f to buf (kMaxFrameBytes); returns the byte count.
std::size_t encode_frame(const Frame& f, std::uint8_t* buf);
// Checks and decodes a received datagram into f; f is untouched unless the result is kOk.
FrameError decode_frame(const std::uint8_t* buf, std::size_t size, Frame& f);

}  // namespace lqtrack
