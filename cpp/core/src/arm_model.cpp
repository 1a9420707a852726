// The 2-link planar arm (1). Angles: q1 of link 1 from the x axis, q2 of link 2 relative to
// link 1; gravity along -y. A payload is a point mass at the tip, folded into link 2 as an
// equivalent rigid body (mass, centre of mass and inertia about it), so every formula below is
// the textbook two-link one.
#include <cmath>

#include "lqtrack/arm_model.hpp"

namespace lqtrack {

namespace {

struct Link2 {
  double m, lc, I;
};

// Link 2 with the payload rigidly attached at distance l2 from joint 2.
Link2 link2_with_payload(const ArmParams& a) {
  const double m = a.m2 + a.payload;
  if (a.payload == 0.0) return {a.m2, a.lc2, a.I2};
  const double lc = (a.m2 * a.lc2 + a.payload * a.l2) / m;
  const double I = a.I2 + a.m2 * (a.lc2 - lc) * (a.lc2 - lc) + a.payload * (a.l2 - lc) * (a.l2 - lc);
  return {m, lc, I};
}

}  // namespace

ArmTerms arm_terms(const ArmParams& a) {
  const Link2 b = link2_with_payload(a);
  ArmTerms t;
  t.m11_0 = a.m1 * a.lc1 * a.lc1 + a.I1;
  t.m22 = b.m * b.lc * b.lc + b.I;
  t.m = b.m;
  t.l1_sq = a.l1 * a.l1;
  t.two_l1_lc = 2.0 * a.l1 * b.lc;
  t.h0 = b.m * a.l1 * b.lc;
  t.g_arm1 = a.m1 * a.lc1 + b.m * a.l1;
  t.m_lc = b.m * b.lc;
  t.g = a.g;
  t.g_m_lc = a.g * b.m * b.lc;
  for (int i = 0; i < 2; ++i) {
    t.viscous[i] = a.viscous[i];
    t.coulomb[i] = a.coulomb[i];
  }
  t.coulomb_velocity = a.coulomb_velocity;
  return t;
}

namespace {

Mat2 inertia(const ArmTerms& t, double c2) {
  const double m12 = t.m22 + t.h0 * c2;
  const double m11 = t.m11_0 + t.m * (t.l1_sq + t.two_l1_lc * c2) + t.m22;
  Mat2 M;
  M << m11, m12, m12, t.m22;
  return M;
}

// c1 = cos q1, c12 = cos(q1 + q2), s2 = sin q2.
Vec2 bias(const ArmTerms& t, const Vec2& qd, double c1, double c12, double s2) {
  const double h = t.h0 * s2;
  // Coriolis and centrifugal torques C(q, q') q'.
  const double c1t = -h * (2.0 * qd(0) * qd(1) + qd(1) * qd(1));
  const double cc2 = h * qd(0) * qd(0);
  // Gravity torques dV/dq, V = g (m1 lc1 sin q1 + m2 (l1 sin q1 + lc2 sin(q1 + q2))).
  const double g1 = t.g * (t.g_arm1 * c1 + t.m_lc * c12);
  const double g2 = t.g_m_lc * c12;
  Vec2 n;
  for (int i = 0; i < 2; ++i) {
    const double friction =
        t.viscous[i] * qd(i) +
        (t.coulomb[i] != 0.0 ? t.coulomb[i] * std::tanh(qd(i) / t.coulomb_velocity) : 0.0);
    n(i) = -((i == 0 ? c1t : cc2) + (i == 0 ? g1 : g2) + friction);
  }
  return n;
}

Vec2 bias(const ArmTerms& t, const Vec2& q, const Vec2& qd, double s2) {
  return bias(t, qd, std::cos(q(0)), std::cos(q(0) + q(1)), s2);
}

}  // namespace

void arm_dynamics(const ArmTerms& t, const Vec2& q, const Vec2& qd, Mat2& M, Vec2& n) {
  const double s2 = std::sin(q(1)), c2 = std::cos(q(1));
  M = inertia(t, c2);
  n = bias(t, q, qd, s2);
}

Mat2 arm_inertia(const ArmParams& a, const Vec2& q) {
  return inertia(arm_terms(a), std::cos(q(1)));
}

Vec2 arm_bias(const ArmParams& a, const Vec2& q, const Vec2& qd) {
  return bias(arm_terms(a), q, qd, std::sin(q(1)));
}

ArmTrig arm_trig(const Vec2& q) {
  const double q12 = q(0) + q(1);
  ArmTrig tr;
  tr.s1 = std::sin(q(0)), tr.c1 = std::cos(q(0));
  tr.s12 = std::sin(q12), tr.c12 = std::cos(q12);
  tr.s2 = std::sin(q(1)), tr.c2 = std::cos(q(1));
  return tr;
}

Vec2 arm_tip(const ArmParams& a, const ArmTrig& tr) {
  return Vec2(a.l1 * tr.c1 + a.l2 * tr.c12, a.l1 * tr.s1 + a.l2 * tr.s12);
}

Mat2 arm_jacobian(const ArmParams& a, const ArmTrig& tr) {
  Mat2 J;
  J << -a.l1 * tr.s1 - a.l2 * tr.s12, -a.l2 * tr.s12, a.l1 * tr.c1 + a.l2 * tr.c12, a.l2 * tr.c12;
  return J;
}

Vec2 arm_jdot_qdot(const ArmParams& a, const ArmTrig& tr, const Vec2& qd) {
  const double w1 = qd(0) * qd(0), w12 = (qd(0) + qd(1)) * (qd(0) + qd(1));
  return Vec2(-a.l1 * tr.c1 * w1 - a.l2 * tr.c12 * w12, -a.l1 * tr.s1 * w1 - a.l2 * tr.s12 * w12);
}

Mat2 arm_inertia(const ArmTerms& t, const ArmTrig& tr) { return inertia(t, tr.c2); }

Vec2 arm_bias(const ArmTerms& t, const ArmTrig& tr, const Vec2& qd) {
  return bias(t, qd, tr.c1, tr.c12, tr.s2);
}

// The q-taking forms: the sines and cosines they need, then the same expressions.
Vec2 arm_tip(const ArmParams& a, const Vec2& q) {
  const double q12 = q(0) + q(1);
  ArmTrig tr{};
  tr.s1 = std::sin(q(0)), tr.c1 = std::cos(q(0)), tr.s12 = std::sin(q12), tr.c12 = std::cos(q12);
  return arm_tip(a, tr);
}

Mat2 arm_jacobian(const ArmParams& a, const Vec2& q) {
  const double q12 = q(0) + q(1);
  ArmTrig tr{};
  tr.s1 = std::sin(q(0)), tr.c1 = std::cos(q(0)), tr.s12 = std::sin(q12), tr.c12 = std::cos(q12);
  return arm_jacobian(a, tr);
}

Vec2 arm_jdot_qdot(const ArmParams& a, const Vec2& q, const Vec2& qd) {
  const double q12 = q(0) + q(1);
  ArmTrig tr{};
  tr.s1 = std::sin(q(0)), tr.c1 = std::cos(q(0)), tr.s12 = std::sin(q12), tr.c12 = std::cos(q12);
  return arm_jdot_qdot(a, tr, qd);
}

double arm_energy(const ArmParams& a, const Vec2& q, const Vec2& qd) {
  const Link2 b = link2_with_payload(a);
  const double kinetic = 0.5 * qd.dot(arm_inertia(a, q) * qd);
  const double potential = a.g * (a.m1 * a.lc1 * std::sin(q(0)) +
                                  b.m * (a.l1 * std::sin(q(0)) + b.lc * std::sin(q(0) + q(1))));
  return kinetic + potential;
}

Status arm_validate(const ArmParams& a, const char* prefix, Error& err) {
  struct Check {
    const char* name;
    double value;
    double lo;
    bool strict;  // value > lo, else value >= lo
  };
  const Check checks[] = {
      {"l1", a.l1, 0.0, true},          {"l2", a.l2, 0.0, true},
      {"m1", a.m1, 0.0, true},          {"m2", a.m2, 0.0, true},
      {"lc1", a.lc1, 0.0, false},       {"lc2", a.lc2, 0.0, false},
      {"I1", a.I1, 0.0, false},         {"I2", a.I2, 0.0, false},
      {"g", a.g, 0.0, false},           {"viscous[0]", a.viscous[0], 0.0, false},
      {"viscous[1]", a.viscous[1], 0.0, false}, {"coulomb[0]", a.coulomb[0], 0.0, false},
      {"coulomb[1]", a.coulomb[1], 0.0, false}, {"payload", a.payload, 0.0, false},
      {"coulomb_velocity", a.coulomb_velocity, 0.0, true},
  };
  for (const Check& c : checks) {
    const bool ok = std::isfinite(c.value) && (c.strict ? c.value > c.lo : c.value >= c.lo);
    if (!ok) {
      return err.set(Status::kConfigRange, "%s.%s = %.15g, expected a finite value %s %g", prefix,
                     c.name, c.value, c.strict ? ">" : ">=", c.lo);
    }
  }
  if (a.lc1 > a.l1) {
    return err.set(Status::kConfigRange, "%s.lc1 = %.15g, expected <= l1 = %.15g", prefix, a.lc1, a.l1);
  }
  if (a.lc2 > a.l2) {
    return err.set(Status::kConfigRange, "%s.lc2 = %.15g, expected <= l2 = %.15g", prefix, a.lc2, a.l2);
  }
  // M(q) is positive definite iff each link has inertia about its joint.
  if (!(a.m1 * a.lc1 * a.lc1 + a.I1 > 0.0)) {
    return err.set(Status::kConfigRange, "%s: m1 lc1^2 + I1 = 0, expected > 0 (link 1 has no inertia)", prefix);
  }
  if (!(a.m2 * a.lc2 * a.lc2 + a.I2 + a.payload * a.l2 * a.l2 > 0.0)) {
    return err.set(Status::kConfigRange, "%s: m2 lc2^2 + I2 = 0, expected > 0 (link 2 has no inertia)", prefix);
  }
  return Status::kOk;
}

}  // namespace lqtrack
