// Compile-time size limits and the fixed-capacity Eigen types built on them.
// Matrices have a run-time size up to a compile-time maximum, so their storage is
// inline: nothing in the control tick touches the heap.
#pragma once

#include <Eigen/Core>

namespace lqtrack {

constexpr int kMaxAxes = 8;      // joints or task-space axes in one table
constexpr int kMaxStates = 8;    // model states per axis (h, predicted trajectory)
constexpr int kMaxFeedback = 8;  // controller feedback vector per axis
constexpr int kMaxInputs = 4;    // control inputs per axis
constexpr int kMaxOutputs = 4;   // outputs (reference channels) per axis

template <int MaxRows>
using VecN = Eigen::Matrix<double, Eigen::Dynamic, 1, Eigen::ColMajor, MaxRows, 1>;
template <int MaxRows, int MaxCols>
using MatN = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::ColMajor, MaxRows, MaxCols>;

using StateVec = VecN<kMaxStates>;
using StateMat = MatN<kMaxStates, kMaxStates>;
using InputMat = MatN<kMaxStates, kMaxInputs>;

}  // namespace lqtrack
