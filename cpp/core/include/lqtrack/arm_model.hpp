// Rigid-body model of a 2-link planar arm, M(q) q'' = n(q, q') + tau (1), with
// n = -C(q, q') q' - g(q) - friction. Shared by the emulated arm (true parameters) and the
// computed-torque controller (its model of the arm, from the table): the same
// equations, possibly with different parameters (payload mismatch).
#pragma once

#include <Eigen/Core>

#include "lqtrack/status.hpp"

namespace lqtrack {

struct ArmParams {
  double l1 = 1.0, l2 = 1.0;    // link lengths, m
  double m1 = 1.0, m2 = 1.0;    // link masses, kg
  double lc1 = 0.5, lc2 = 0.5;  // joint to link centre of mass, m
  double I1 = 0.0833, I2 = 0.0833;  // link inertia about its centre of mass, kg m^2
  double g = 9.81;              // gravity along -y, m/s^2 (0 for none)
  double viscous[2] = {0.0, 0.0};   // joint viscous friction, N m s/rad
  double coulomb[2] = {0.0, 0.0};   // joint Coulomb friction, N m
  double payload = 0.0;         // point mass at the tip of link 2, kg
  // Coulomb friction is regularised as coulomb * tanh(q' / coulomb_velocity), rad/s, so the
  // right-hand side stays smooth for the fixed-step integrator (docs/hardware.md).
  double coulomb_velocity = 0.01;
};

using Vec2 = Eigen::Vector2d;
using Mat2 = Eigen::Matrix2d;

// The constant products in M(q) and n(q, q') of one arm, payload folded into link 2 (m, lc, I
// below are link 2's with it): formed once, so a plant evaluating (1) forty times a tick does
// not form them each time. arm_inertia and arm_bias compute from them too: one set of formulas,
// the same results bit for bit.
struct ArmTerms {
  double m11_0;      // m1 lc1^2 + I1
  double m22;        // m lc^2 + I
  double m;          // m2 + payload
  double l1_sq;      // l1^2
  double two_l1_lc;  // 2 l1 lc
  double h0;         // m l1 lc: M12 = m22 + h0 cos q2, h = h0 sin q2
  double g_arm1;     // m1 lc1 + m l1 (gravity lever of joint 1, times cos q1)
  double m_lc;       // m lc (times cos(q1 + q2))
  double g;
  double g_m_lc;     // g m lc
  double viscous[2], coulomb[2], coulomb_velocity;
};
ArmTerms arm_terms(const ArmParams& a);

// M(q) and n(q, q') together (one sine and cosine of q2 for both).
void arm_dynamics(const ArmTerms& t, const Vec2& q, const Vec2& qd, Mat2& M, Vec2& n);

// The sines and cosines of q1, q1 + q2 and q2 of one configuration: three sin/cos pairs (three
// FSINCOS on a 68881), formed once per tick and shared by the tip, the Jacobian, J'q', M and n.
// Each overload below taking an ArmTrig evaluates the same expressions as its q-taking twin,
// so the results are the same bit for bit.
struct ArmTrig {
  double s1, c1;    // sin q1, cos q1
  double s12, c12;  // sin(q1 + q2), cos(q1 + q2)
  double s2, c2;    // sin q2, cos q2
};
ArmTrig arm_trig(const Vec2& q);
Vec2 arm_tip(const ArmParams& a, const ArmTrig& tr);
Mat2 arm_jacobian(const ArmParams& a, const ArmTrig& tr);
Vec2 arm_jdot_qdot(const ArmParams& a, const ArmTrig& tr, const Vec2& qd);
Mat2 arm_inertia(const ArmTerms& t, const ArmTrig& tr);
Vec2 arm_bias(const ArmTerms& t, const ArmTrig& tr, const Vec2& qd);

Mat2 arm_inertia(const ArmParams& a, const Vec2& q);                   // M(q)
Vec2 arm_bias(const ArmParams& a, const Vec2& q, const Vec2& qd);      // n(q, q')
Vec2 arm_tip(const ArmParams& a, const Vec2& q);                       // p(q)
Mat2 arm_jacobian(const ArmParams& a, const Vec2& q);                  // J(q) = dp/dq
Vec2 arm_jdot_qdot(const ArmParams& a, const Vec2& q, const Vec2& qd); // J'(q, q') q'
double arm_energy(const ArmParams& a, const Vec2& q, const Vec2& qd);  // kinetic + potential

// Checks every parameter (lengths > 0, masses > 0, 0 <= lc <= l, inertias >= 0, g >= 0,
// friction >= 0, payload >= 0, coulomb_velocity > 0, all finite). Messages name the key as
// `<prefix>.<name>`, e.g. "plant.arm.l1 = 0, expected > 0". Returns kConfigRange on failure.
Status arm_validate(const ArmParams& a, const char* prefix, Error& err);

}  // namespace lqtrack
