// The I/O interface: all the controller ever sees of the machine, as on a board.
// Sizes are fixed when the card is configured; read and write never allocate.
#pragma once

#include <cstdint>

namespace lqtrack {

// A/D (or encoder) inputs and D/A outputs of one card: enough for every state of every axis
// (kMaxAxes * kMaxStates = 64), so a full-state card for a 6-joint hydraulic robot (18) fits.
constexpr int kMaxChannels = 64;

class IoCard {
 public:
  virtual ~IoCard() = default;
  virtual int input_channels() const = 0;   // values delivered by read()
  virtual int output_channels() const = 0;  // values accepted by write()
  // Latest sample of every input channel. Returns false when the card has no fresh sample
  // this tick (a dropout): y then holds the previous, stale values.
  virtual bool read(double* y) = 0;
  // Sets the D/A outputs, held (ZOH) until the next write.
  virtual void write(const double* u) = 0;
};

}  // namespace lqtrack
