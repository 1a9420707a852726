// Rigid-body model of a serial (or tree) arm described by a URDF, in the exported form of
// docs/arms.md ("The exported model"): per joint its parent, type, axis, placement
// at q = 0 and the inertia of the body it moves. The off-line side exports it from pinocchio's
// model of the URDF (lqtrack.model.urdf), so the runtime needs no URDF file and no pinocchio.
//
// Dynamics in pinocchio's convention: tau = M(q) q'' + b(q, q'), b = C(q, q') q' + g(q)
// ("non-linear effects"; the 2-link arm's n of (1) is -b minus friction). M from the composite
// rigid bodies (CRBA), b from Newton-Euler (RNEA), the frame's Jacobian from the joint axes.
// Everything is fixed-size: no call below allocates.
#pragma once

#include <cstdint>

#include <Eigen/Core>
#include <Eigen/Geometry>

#include "lqtrack/status.hpp"
#include "lqtrack/types.hpp"

namespace lqtrack {

constexpr int kMaxUrdfJoints = kMaxAxes;  // one table axis per joint in joint space
constexpr int kUrdfHeaderValues = 20;     // version, nv, gravity, frame parent + placement, 2 spare
constexpr int kUrdfJointValues = 33;      // per joint, the layout in docs/arms.md
constexpr int kUrdfModelVersion = 1;

using Vec3 = Eigen::Vector3d;
using Mat3 = Eigen::Matrix3d;
using UrdfVec = VecN<kMaxUrdfJoints>;
using UrdfMat = MatN<kMaxUrdfJoints, kMaxUrdfJoints>;
using UrdfJac = MatN<6, kMaxUrdfJoints>;

struct UrdfJoint {
  int parent = -1;         // index of the parent joint, -1 for the base; parent < own index
  bool prismatic = false;  // else revolute
  Vec3 axis = Vec3::UnitZ();  // unit axis in the joint's frame
  Mat3 R = Mat3::Identity();  // the joint frame in the parent's frame at q = 0
  Vec3 p = Vec3::Zero();
  double mass = 0.0;          // the body the joint moves (fixed links merged), kg
  Vec3 com = Vec3::Zero();    // its centre of mass in the joint frame, m
  Mat3 inertia = Mat3::Zero();  // its inertia about the centre of mass, joint frame, kg m^2
  double damping = 0.0, friction = 0.0;  // URDF <dynamics>: N m s/rad (N s/m), N m (N)
  double lower = 0.0, upper = 0.0, velocity = 0.0, effort = 0.0;  // URDF <limit>
};

struct UrdfModel {
  int nv = 0;                   // joints, 1..kMaxUrdfJoints
  Vec3 gravity = Vec3(0.0, 0.0, -9.81);  // in the base frame, m/s^2
  int frame_parent = 0;         // the end-effector frame's joint
  Mat3 frame_R = Mat3::Identity();  // the frame in that joint's frame
  Vec3 frame_p = Vec3::Zero();
  UrdfJoint joints[kMaxUrdfJoints];
};

// Exported values for a model of nv joints.
constexpr std::int64_t urdf_model_values(int nv) {
  return kUrdfHeaderValues + static_cast<std::int64_t>(kUrdfJointValues) * nv;
}

// Reads and checks the exported values (count of them): version, 1 <= nv <= 8, the count,
// parents before children, types, unit axes, rotations orthonormal, mass > 0, inertia
// symmetric positive semi-definite, limits ordered. Messages name `<prefix>[index]` and the
// field. Returns kTableDimensions (layout) or kConfigRange (a value).
Status urdf_model_read(const double* values, std::int64_t count, UrdfModel& model, Error& err,
                       const char* prefix = "urdf_model");
// The inverse: model -> values (urdf_model_values(nv) of them), for tests and tools.
void urdf_model_write(const UrdfModel& model, double* values);

// The placements of one configuration, formed once and shared by M, b, J and J'q'.
struct UrdfPose {
  Mat3 R[kMaxUrdfJoints];   // joint frame orientation in the base frame
  Vec3 o[kMaxUrdfJoints];   // joint frame origin
  Vec3 z[kMaxUrdfJoints];   // joint axis in the base frame
  Vec3 c[kMaxUrdfJoints];   // body centre of mass
  Mat3 Ic[kMaxUrdfJoints];  // body inertia about its centre of mass, base axes
  Mat3 frame_R;             // the end-effector frame
  Vec3 frame_p;
};

void urdf_pose(const UrdfModel& m, const double* q, UrdfPose& pose);

// M(q) (nv x nv), composite rigid bodies.
void urdf_inertia(const UrdfModel& m, const UrdfPose& pose, UrdfMat& M);
// Newton-Euler: tau = M qdd + C qd + (g if with_gravity); qdd may be null (zero).
void urdf_rnea(const UrdfModel& m, const UrdfPose& pose, const double* qd, const double* qdd,
               bool with_gravity, UrdfVec& tau);
// b(q, q') = C q' + g: urdf_rnea with qdd = 0 and gravity.
void urdf_bias(const UrdfModel& m, const UrdfPose& pose, const double* qd, UrdfVec& b);
// The frame's Jacobian (6 x nv): rows 0-2 its origin's velocity, rows 3-5 its angular
// velocity, both in base axes (pinocchio's LOCAL_WORLD_ALIGNED).
void urdf_jacobian(const UrdfModel& m, const UrdfPose& pose, UrdfJac& J);
// J'(q, q') q': the frame origin's acceleration at q'' = 0, without gravity (base axes).
Vec3 urdf_jdot_qdot(const UrdfModel& m, const UrdfPose& pose, const double* qd);
// Joint friction of the URDF's <dynamics>: damping q' + friction tanh(q' / v_c).
void urdf_friction(const UrdfModel& m, const double* qd, double coulomb_velocity, UrdfVec& f);

}  // namespace lqtrack
