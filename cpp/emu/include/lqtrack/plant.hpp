// Emulated hardware: the machine the controller drives, only ever reached through an
// emulated IoCard. Linear plants advance exactly over a tick (ZOH transition matrices);
// nonlinear ones with a fixed-step integrator at a sub-rate.
#pragma once

#include "lqtrack/status.hpp"
#include "lqtrack/types.hpp"

namespace lqtrack {

class Plant {
 public:
  virtual ~Plant() = default;
  virtual int inputs() const = 0;    // actuator commands (valve signals, torques, ...)
  virtual int sensors() const = 0;   // values the sensors see (before the card quantises them)
  virtual int outputs() const = 0;   // true outputs, logged beside the measured ones
  // Advance by one controller period T with the actuator commands u held constant.
  virtual void step(const double* u) = 0;
  virtual void sense(double* y) const = 0;
  virtual void true_outputs(double* y) const = 0;
  virtual double time() const = 0;   // t0 + k*T from the plant's own step count
};

}  // namespace lqtrack
