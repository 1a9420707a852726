#include "lqtrack/urdf_law.hpp"

#include <Eigen/Cholesky>
#include <cmath>

namespace lqtrack {

namespace {
using TaskJac = MatN<3, kMaxUrdfJoints>;
using TaskVec = VecN<3>;

TaskJac task_rows(const UrdfLaw& law, const UrdfJac& J) {
  TaskJac Jt(law.axes, J.cols());
  for (int i = 0; i < law.axes; ++i) Jt.row(i) = J.row(law.rows[i]);
  return Jt;
}
}  // namespace

Status urdf_law_check(const UrdfModel& m, const UrdfLaw& law, Error& err) {
  if (law.task) {
    if (law.axes < 1 || law.axes > 3 || law.axes > m.nv) {
      return err.set(Status::kConfigRange, "urdf law: %d task axes, expected 1..%d", law.axes,
                     m.nv < 3 ? m.nv : 3);
    }
    for (int i = 0; i < law.axes; ++i) {
      bool ok = law.rows[i] >= 0 && law.rows[i] <= 2;
      for (int k = 0; k < i; ++k) ok = ok && law.rows[k] != law.rows[i];
      if (!ok) return err.set(Status::kConfigRange, "urdf law: task rows must be distinct in 0..2");
    }
  } else if (law.axes != m.nv) {
    return err.set(Status::kConfigRange, "urdf law: %d joint axes for %d joints", law.axes, m.nv);
  }
  const bool gains = std::isfinite(law.null_kp) && std::isfinite(law.null_kd) && law.null_kp >= 0.0 &&
                     law.null_kd >= 0.0 && law.coulomb_velocity > 0.0 && std::isfinite(law.coulomb_velocity);
  if (!gains) {
    return err.set(Status::kConfigRange,
                   "urdf law: null-space gains %.17g, %.17g and coulomb_velocity %.17g, expected "
                   "finite, >= 0 (> 0 for the velocity)",
                   law.null_kp, law.null_kd, law.coulomb_velocity);
  }
  for (int i = 0; i < m.nv; ++i) {
    if (!std::isfinite(law.q_rest[i])) {
      return err.set(Status::kConfigRange, "urdf law: q_rest[%d] = %.17g, expected finite", i, law.q_rest[i]);
    }
  }
  return Status::kOk;
}

void urdf_task_state(const UrdfModel& m, const UrdfLaw& law, const UrdfPose& pose, const double* qd,
                     double* x, double* v) {
  if (!law.task) {
    for (int i = 0; i < m.nv; ++i) v[i] = qd[i];
    return;  // x: the joint angles themselves (the caller has them)
  }
  UrdfJac J;
  urdf_jacobian(m, pose, J);
  for (int i = 0; i < law.axes; ++i) {
    const int r = law.rows[i];
    x[i] = pose.frame_p(r);
    double s = 0.0;
    for (int c = 0; c < m.nv; ++c) s += J(r, c) * qd[c];
    v[i] = s;
  }
}

void urdf_law_torque(const UrdfModel& m, const UrdfLaw& law, const UrdfPose& pose, const double* q,
                     const double* qd, const double* u, double* tau) {
  const int nv = m.nv;
  UrdfVec a(nv);
  if (!law.task) {
    for (int i = 0; i < nv; ++i) a(i) = u[i];
  } else {
    UrdfJac J;
    urdf_jacobian(m, pose, J);
    const TaskJac Jt = task_rows(law, J);
    const Vec3 jd = urdf_jdot_qdot(m, pose, qd);
    TaskVec rhs(law.axes);
    for (int i = 0; i < law.axes; ++i) rhs(i) = u[i] - jd(law.rows[i]);
    const Eigen::LDLT<MatN<3, 3>> JJt(Jt * Jt.transpose());
    a = Jt.transpose() * JJt.solve(rhs);  // J+ (u - J'q')
    if (nv > law.axes) {
      UrdfVec z(nv);
      for (int i = 0; i < nv; ++i) z(i) = -law.null_kd * qd[i] - law.null_kp * (q[i] - law.q_rest[i]);
      const TaskVec Jz = Jt * z;
      a += z - Jt.transpose() * JJt.solve(Jz);  // N z
    }
  }
  UrdfMat M;
  UrdfVec b, f;
  urdf_inertia(m, pose, M);
  urdf_bias(m, pose, qd, b);
  urdf_friction(m, qd, law.coulomb_velocity, f);
  const UrdfVec t = M * a + b + f;
  for (int i = 0; i < nv; ++i) tau[i] = t(i);
}

}  // namespace lqtrack
