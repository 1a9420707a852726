// Zero-order-hold discretisation of x' = A x + B u over one period T:
//   Ad = e^{A T},  Bd = (integral_0^T e^{A s} ds) B,
// both read off the exponential of the augmented matrix [[A, B], [0, 0]] T.
// Called when a plant is configured, never in the tick.
#pragma once

#include "lqtrack/status.hpp"
#include "lqtrack/types.hpp"

namespace lqtrack {

Status zoh_discretize(const StateMat& A, const InputMat& B, double T, StateMat& Ad, InputMat& Bd,
                      Error& err);

}  // namespace lqtrack
