// Computed torque on a URDF arm: the law turns each axis's LQ command u (an acceleration) into
// joint torques with the arm model, tau = M(q) a + b(q, q') + f(q'), after which every axis is
// the double integrator the tables were computed for.
//   joint space (one axis per joint): a = u;
//   task space (axes = components `rows` of the frame origin): a = J+ (u - J'q') + N z, the
//   paper's (34) generalised, J+ = J^T (J J^T)^-1, N = I - J+ J, and for a redundant arm the
//   null-space term z = -kd q' - kp (q - q_rest), which holds the joints the task leaves free
//   near the rest pose (the start pose) instead of letting them drift.
#pragma once

#include "lqtrack/urdf_model.hpp"

namespace lqtrack {

struct UrdfLaw {
  bool task = false;    // task space, else joint space
  int axes = 0;         // task axes 1..3 (task), nv (joint)
  int rows[3] = {0, 1, 2};  // which frame-origin components the task axes are
  double null_kp = 0.0, null_kd = 0.0;  // 1/s^2, 1/s: the null-space term's gains (>= 0)
  double q_rest[kMaxUrdfJoints] = {};
  double coulomb_velocity = 0.01;  // rad/s, the model friction's tanh scale
};

// Checks the law against the model: axes, rows distinct in 0..2, gains >= 0 and finite.
Status urdf_law_check(const UrdfModel& m, const UrdfLaw& law, Error& err);

// The task axes' positions and velocities: x = p(q)[rows], v = J[rows] q'.
void urdf_task_state(const UrdfModel& m, const UrdfLaw& law, const UrdfPose& pose, const double* qd,
                     double* x, double* v);

// tau (nv values) for the commands u (law.axes values) at (q, q'), pose = urdf_pose(q).
void urdf_law_torque(const UrdfModel& m, const UrdfLaw& law, const UrdfPose& pose, const double* q,
                     const double* qd, const double* u, double* tau);

}  // namespace lqtrack
