// The URDF arm's kinematics and dynamics, in the base frame: each joint's frame, axis and body
// are placed once per configuration (urdf_pose), then M, b, J and J'q' are sums over them.
#include "lqtrack/urdf_model.hpp"

#include <Eigen/Eigenvalues>
#include <Eigen/Geometry>
#include <Eigen/LU>
#include <cmath>

namespace lqtrack {

namespace {

// Offsets of the exported values (docs/arms.md, "The exported model").
constexpr int kHdrVersion = 0, kHdrNv = 1, kHdrGravity = 2, kHdrFrameParent = 5, kHdrFrameR = 6,
              kHdrFrameP = 15;
constexpr int kJParent = 0, kJType = 1, kJAxis = 2, kJR = 5, kJP = 14, kJMass = 17, kJCom = 18,
              kJInertia = 21, kJDamping = 27, kJFriction = 28, kJLower = 29, kJUpper = 30,
              kJVelocity = 31, kJEffort = 32;
constexpr double kRevolute = 1.0, kPrismatic = 2.0;

Mat3 read_mat(const double* v) {
  Mat3 R;
  R << v[0], v[1], v[2], v[3], v[4], v[5], v[6], v[7], v[8];
  return R;
}

void write_mat(const Mat3& R, double* v) {
  for (int r = 0; r < 3; ++r) {
    for (int c = 0; c < 3; ++c) v[3 * r + c] = R(r, c);
  }
}

// Rodrigues: the rotation by q about the unit axis a.
Mat3 axis_rotation(const Vec3& a, double q) {
  Mat3 K;
  K << 0.0, -a(2), a(1), a(2), 0.0, -a(0), -a(1), a(0), 0.0;
  return Mat3::Identity() + std::sin(q) * K + (1.0 - std::cos(q)) * (K * K);
}

bool is_index(double v, double lo, double hi) {
  return v >= lo && v <= hi && v == std::floor(v);
}

bool rotation_ok(const Mat3& R) {
  return (R.transpose() * R - Mat3::Identity()).cwiseAbs().maxCoeff() <= 1e-9 &&
         std::fabs(R.determinant() - 1.0) <= 1e-9;
}

// Symmetric positive semi-definite, to round-off: the eigenvalues of a symmetric 3x3.
bool inertia_ok(const Mat3& I) {
  const Eigen::SelfAdjointEigenSolver<Mat3> es(I, Eigen::EigenvaluesOnly);
  const double scale = std::fmax(I.cwiseAbs().maxCoeff(), 1e-300);
  return es.eigenvalues().minCoeff() >= -1e-12 * scale;
}

}  // namespace

Status urdf_model_read(const double* v, std::int64_t count, UrdfModel& m, Error& err,
                       const char* prefix) {
  m = UrdfModel();
  if (count < kUrdfHeaderValues) {
    return err.set(Status::kTableDimensions, "%s: %lld values, expected at least %d", prefix,
                   static_cast<long long>(count), kUrdfHeaderValues);
  }
  if (v[kHdrVersion] != kUrdfModelVersion) {
    return err.set(Status::kTableDimensions, "%s: version %.17g, this reader knows %d", prefix,
                   v[kHdrVersion], kUrdfModelVersion);
  }
  if (!is_index(v[kHdrNv], 1, kMaxUrdfJoints)) {
    return err.set(Status::kTableDimensions, "%s: nv = %.17g, expected a whole number 1..%d", prefix,
                   v[kHdrNv], kMaxUrdfJoints);
  }
  const int nv = static_cast<int>(v[kHdrNv]);
  if (count != urdf_model_values(nv)) {
    return err.set(Status::kTableDimensions, "%s: %lld values, expected %lld for nv = %d", prefix,
                   static_cast<long long>(count), static_cast<long long>(urdf_model_values(nv)), nv);
  }
  for (std::int64_t i = 0; i < count; ++i) {
    if (!std::isfinite(v[i])) {
      return err.set(Status::kConfigRange, "%s: value %lld = %.17g, expected finite", prefix,
                     static_cast<long long>(i), v[i]);
    }
  }
  m.nv = nv;
  m.gravity = Vec3(v[kHdrGravity], v[kHdrGravity + 1], v[kHdrGravity + 2]);
  if (!is_index(v[kHdrFrameParent], 0, nv - 1)) {
    return err.set(Status::kConfigRange, "%s: frame parent = %.17g, expected a joint 0..%d", prefix,
                   v[kHdrFrameParent], nv - 1);
  }
  m.frame_parent = static_cast<int>(v[kHdrFrameParent]);
  m.frame_R = read_mat(v + kHdrFrameR);
  m.frame_p = Vec3(v[kHdrFrameP], v[kHdrFrameP + 1], v[kHdrFrameP + 2]);
  if (!rotation_ok(m.frame_R)) {
    return err.set(Status::kConfigRange, "%s: the frame's rotation is not orthonormal", prefix);
  }
  for (int i = 0; i < nv; ++i) {
    const double* w = v + kUrdfHeaderValues + static_cast<std::int64_t>(kUrdfJointValues) * i;
    UrdfJoint& j = m.joints[i];
    if (!is_index(w[kJParent], -1, i - 1)) {
      return err.set(Status::kConfigRange, "%s[%d]: parent = %.17g, expected -1..%d (parents first)",
                     prefix, i, w[kJParent], i - 1);
    }
    j.parent = static_cast<int>(w[kJParent]);
    if (w[kJType] != kRevolute && w[kJType] != kPrismatic) {
      return err.set(Status::kConfigRange, "%s[%d]: type = %.17g, expected 1 (revolute) or 2 (prismatic)",
                     prefix, i, w[kJType]);
    }
    j.prismatic = w[kJType] == kPrismatic;
    j.axis = Vec3(w[kJAxis], w[kJAxis + 1], w[kJAxis + 2]);
    if (std::fabs(j.axis.norm() - 1.0) > 1e-9) {
      return err.set(Status::kConfigRange, "%s[%d]: |axis| = %.17g, expected 1", prefix, i, j.axis.norm());
    }
    j.R = read_mat(w + kJR);
    if (!rotation_ok(j.R)) {
      return err.set(Status::kConfigRange, "%s[%d]: the placement's rotation is not orthonormal", prefix, i);
    }
    j.p = Vec3(w[kJP], w[kJP + 1], w[kJP + 2]);
    j.mass = w[kJMass];
    j.com = Vec3(w[kJCom], w[kJCom + 1], w[kJCom + 2]);
    const double* I = w + kJInertia;  // Ixx Ixy Ixz Iyy Iyz Izz
    j.inertia << I[0], I[1], I[2], I[1], I[3], I[4], I[2], I[4], I[5];
    if (!(j.mass >= 0.0) || !inertia_ok(j.inertia)) {
      return err.set(Status::kConfigRange,
                     "%s[%d]: mass = %.17g with its inertia, expected mass >= 0 and a positive "
                     "semi-definite inertia",
                     prefix, i, j.mass);
    }
    j.damping = w[kJDamping];
    j.friction = w[kJFriction];
    j.lower = w[kJLower];
    j.upper = w[kJUpper];
    j.velocity = w[kJVelocity];
    j.effort = w[kJEffort];
    if (!(j.damping >= 0.0) || !(j.friction >= 0.0) || !(j.lower <= j.upper) || !(j.velocity >= 0.0) ||
        !(j.effort >= 0.0)) {
      return err.set(Status::kConfigRange,
                     "%s[%d]: damping %.17g, friction %.17g, limits [%.17g, %.17g], velocity %.17g, "
                     "effort %.17g: expected values >= 0 and lower <= upper",
                     prefix, i, j.damping, j.friction, j.lower, j.upper, j.velocity, j.effort);
    }
  }
  return Status::kOk;
}

void urdf_model_write(const UrdfModel& m, double* v) {
  for (int i = 0; i < kUrdfHeaderValues; ++i) v[i] = 0.0;
  v[kHdrVersion] = kUrdfModelVersion;
  v[kHdrNv] = m.nv;
  for (int k = 0; k < 3; ++k) v[kHdrGravity + k] = m.gravity(k), v[kHdrFrameP + k] = m.frame_p(k);
  v[kHdrFrameParent] = m.frame_parent;
  write_mat(m.frame_R, v + kHdrFrameR);
  for (int i = 0; i < m.nv; ++i) {
    double* w = v + kUrdfHeaderValues + static_cast<std::int64_t>(kUrdfJointValues) * i;
    const UrdfJoint& j = m.joints[i];
    w[kJParent] = j.parent;
    w[kJType] = j.prismatic ? kPrismatic : kRevolute;
    for (int k = 0; k < 3; ++k) {
      w[kJAxis + k] = j.axis(k), w[kJP + k] = j.p(k), w[kJCom + k] = j.com(k);
    }
    write_mat(j.R, w + kJR);
    w[kJMass] = j.mass;
    const Mat3& I = j.inertia;
    const double six[6] = {I(0, 0), I(0, 1), I(0, 2), I(1, 1), I(1, 2), I(2, 2)};
    for (int k = 0; k < 6; ++k) w[kJInertia + k] = six[k];
    w[kJDamping] = j.damping, w[kJFriction] = j.friction, w[kJLower] = j.lower;
    w[kJUpper] = j.upper, w[kJVelocity] = j.velocity, w[kJEffort] = j.effort;
  }
}

void urdf_pose(const UrdfModel& m, const double* q, UrdfPose& s) {
  for (int i = 0; i < m.nv; ++i) {
    const UrdfJoint& j = m.joints[i];
    const Mat3 Rp = j.parent < 0 ? Mat3::Identity() : s.R[j.parent];
    const Vec3 op = j.parent < 0 ? Vec3::Zero() : s.o[j.parent];
    const Mat3 RJ = Rp * j.R;
    if (j.prismatic) {
      s.R[i] = RJ;
      s.o[i] = op + Rp * j.p + RJ * (j.axis * q[i]);
    } else {
      s.R[i] = RJ * axis_rotation(j.axis, q[i]);
      s.o[i] = op + Rp * j.p;
    }
    s.z[i] = RJ * j.axis;
    s.c[i] = s.o[i] + s.R[i] * j.com;
    s.Ic[i] = s.R[i] * j.inertia * s.R[i].transpose();
  }
  const int f = m.frame_parent;
  s.frame_R = s.R[f] * m.frame_R;
  s.frame_p = s.o[f] + s.R[f] * m.frame_p;
}

void urdf_inertia(const UrdfModel& m, const UrdfPose& s, UrdfMat& M) {
  const int nv = m.nv;
  // Composite spatial inertia of each subtree about the base origin: mass, first moment h = m c,
  // rotational inertia I_O. Its momentum for a motion (w, v_O): L = I_O w + h x v_O,
  // p = m v_O - h x w.
  double mc[kMaxUrdfJoints];
  Vec3 hc[kMaxUrdfJoints];
  Mat3 Ioc[kMaxUrdfJoints];
  for (int i = 0; i < nv; ++i) {
    const double mi = m.joints[i].mass;
    const Vec3& c = s.c[i];
    mc[i] = mi;
    hc[i] = mi * c;
    Ioc[i] = s.Ic[i] + mi * (c.squaredNorm() * Mat3::Identity() - c * c.transpose());
  }
  for (int i = nv - 1; i >= 0; --i) {
    const int p = m.joints[i].parent;
    if (p >= 0) mc[p] += mc[i], hc[p] += hc[i], Ioc[p] += Ioc[i];
  }
  M.setZero(nv, nv);
  for (int i = 0; i < nv; ++i) {
    // Joint i's motion subspace at the base origin: revolute (z, o x z), prismatic (0, z).
    const bool pi = m.joints[i].prismatic;
    const Vec3 w = pi ? Vec3::Zero() : s.z[i];
    const Vec3 vO = pi ? s.z[i] : Vec3(s.o[i].cross(s.z[i]));
    const Vec3 L = Ioc[i] * w + hc[i].cross(vO);
    const Vec3 P = mc[i] * vO - hc[i].cross(w);
    for (int j = i; j >= 0; j = m.joints[j].parent) {
      const bool pj = m.joints[j].prismatic;
      const double v = pj ? s.z[j].dot(P) : s.z[j].dot(L) + s.o[j].cross(s.z[j]).dot(P);
      M(j, i) = v;
      M(i, j) = v;
    }
  }
}

namespace {

// The forward Newton-Euler pass: each joint origin's angular velocity and acceleration and
// linear acceleration (base axes); the base accelerates at -g when gravity is on.
struct Motion {
  Vec3 w[kMaxUrdfJoints], wd[kMaxUrdfJoints], a[kMaxUrdfJoints];
};

void forward_pass(const UrdfModel& m, const UrdfPose& s, const double* qd, const double* qdd,
                  bool with_gravity, int last, Motion& mo) {
  const Vec3 a0 = with_gravity ? Vec3(-m.gravity) : Vec3::Zero();
  for (int i = 0; i <= last; ++i) {
    const UrdfJoint& j = m.joints[i];
    const int p = j.parent;
    const Vec3 wp = p < 0 ? Vec3::Zero() : mo.w[p];
    const Vec3 wdp = p < 0 ? Vec3::Zero() : mo.wd[p];
    const Vec3 ap = p < 0 ? a0 : mo.a[p];
    const Vec3 r = s.o[i] - (p < 0 ? Vec3::Zero() : s.o[p]);
    const Vec3& z = s.z[i];
    const double dq = qd[i], ddq = qdd != nullptr ? qdd[i] : 0.0;
    Vec3 a = ap + wdp.cross(r) + wp.cross(wp.cross(r));
    if (j.prismatic) {
      mo.w[i] = wp;
      mo.wd[i] = wdp;
      a += z * ddq + 2.0 * dq * wp.cross(z);
    } else {
      mo.w[i] = wp + z * dq;
      mo.wd[i] = wdp + z * ddq + dq * wp.cross(z);
    }
    mo.a[i] = a;
  }
}

}  // namespace

void urdf_rnea(const UrdfModel& m, const UrdfPose& s, const double* qd, const double* qdd,
               bool with_gravity, UrdfVec& tau) {
  const int nv = m.nv;
  Motion mo;
  forward_pass(m, s, qd, qdd, with_gravity, nv - 1, mo);
  // Backward: each subtree's force F and moment N about its joint origin.
  Vec3 F[kMaxUrdfJoints], N[kMaxUrdfJoints];
  for (int i = 0; i < nv; ++i) {
    const UrdfJoint& j = m.joints[i];
    const Vec3 d = s.c[i] - s.o[i];
    const Vec3 ac = mo.a[i] + mo.wd[i].cross(d) + mo.w[i].cross(mo.w[i].cross(d));
    const Vec3 f = j.mass * ac;
    F[i] = f;
    N[i] = s.Ic[i] * mo.wd[i] + mo.w[i].cross(s.Ic[i] * mo.w[i]) + d.cross(f);
  }
  tau.setZero(nv);
  for (int i = nv - 1; i >= 0; --i) {
    tau(i) = m.joints[i].prismatic ? s.z[i].dot(F[i]) : s.z[i].dot(N[i]);
    const int p = m.joints[i].parent;
    if (p >= 0) {
      F[p] += F[i];
      N[p] += N[i] + (s.o[i] - s.o[p]).cross(F[i]);
    }
  }
}

void urdf_bias(const UrdfModel& m, const UrdfPose& s, const double* qd, UrdfVec& b) {
  urdf_rnea(m, s, qd, nullptr, true, b);
}

void urdf_jacobian(const UrdfModel& m, const UrdfPose& s, UrdfJac& J) {
  J.setZero(6, m.nv);
  for (int j = m.frame_parent; j >= 0; j = m.joints[j].parent) {
    const Vec3& z = s.z[j];
    if (m.joints[j].prismatic) {
      J.block<3, 1>(0, j) = z;
    } else {
      J.block<3, 1>(0, j) = z.cross(s.frame_p - s.o[j]);
      J.block<3, 1>(3, j) = z;
    }
  }
}

Vec3 urdf_jdot_qdot(const UrdfModel& m, const UrdfPose& s, const double* qd) {
  Motion mo;
  const int f = m.frame_parent;
  forward_pass(m, s, qd, nullptr, false, f, mo);
  const Vec3 r = s.frame_p - s.o[f];
  return mo.a[f] + mo.wd[f].cross(r) + mo.w[f].cross(mo.w[f].cross(r));
}

void urdf_friction(const UrdfModel& m, const double* qd, double coulomb_velocity, UrdfVec& f) {
  f.setZero(m.nv);
  for (int i = 0; i < m.nv; ++i) {
    const UrdfJoint& j = m.joints[i];
    f(i) = j.damping * qd[i] + (j.friction != 0.0 ? j.friction * std::tanh(qd[i] / coulomb_velocity) : 0.0);
  }
}

}  // namespace lqtrack
