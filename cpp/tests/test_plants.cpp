// The emulated hardware against closed forms and physical laws: hydraulic ramp response and valve,
// integrators, arm inertia / kinematics / energy, I/O card quantisation, noise and faults, and no
// heap allocation while a run ticks. Plain main(): prints each failure, returns non-zero.
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <limits>
#include <new>

#include "lqtrack/hardware.hpp"
#include "check.hpp"

namespace {

using lqtrack::test::check;
using lqtrack::test::check_close;
using lqtrack::test::check_value;

// Counting global allocator: the tick loop must not touch the heap.
std::uint64_t g_allocations = 0;

using namespace lqtrack;

constexpr double kPi = 3.14159265358979323846;

// z1 of the hydraulic joint (7)-(9) from rest under a constant valve signal v: K v times the
// unit-ramp response of omega^2 / (s^2 + 2 zeta omega s + omega^2), 0 < zeta < 1.
double hydraulic_ramp(double omega, double zeta, double K, double v, double t) {
  const double wd = omega * std::sqrt(1.0 - zeta * zeta);
  const double decay = std::exp(-zeta * omega * t);
  return K * v *
         (t - 2.0 * zeta / omega +
          decay * ((2.0 * zeta / omega) * std::cos(wd * t) + ((2.0 * zeta * zeta - 1.0) / wd) * std::sin(wd * t)));
}

void test_hydraulic_ramp() {
  const double omega = 62.8, zeta = 0.3, K = 1.7, v = 0.4, T = 0.01;
  HydraulicParams hp;
  hp.joints = 2;
  hp.joint[0] = {omega, zeta, K};
  hp.joint[1] = {omega, zeta, K};
  hp.T = T;
  HydraulicPlant plant;
  Error err;
  check(plant.configure(hp, err) == Status::kOk, err.message);
  const double u[2] = {v, -v};
  double y[2];
  double worst = 0.0;
  for (int k = 1; k <= 300; ++k) {
    plant.step(u);
    plant.true_outputs(y);
    const double want = hydraulic_ramp(omega, zeta, K, v, k * T);
    worst = std::fmax(worst, std::fmax(std::fabs(y[0] - want), std::fabs(y[1] + want)));
  }
  // Exact ZOH: only rounding separates the two (|z1| reaches 2 rad over 300 steps).
  check_value(worst <= 1e-12, "hydraulic ramp matches the closed form to 1e-12", worst, 1e-12);
  check_close(plant.time(), 300 * T, 0.0, "time() = t0 + k T");
}

void test_valve() {
  const double omega = 50.0, zeta = 0.5, K = 2.0, a = 0.1, vmax = 0.5;
  HydraulicParams hp;
  hp.joints = 3;
  for (int j = 0; j < 3; ++j) hp.joint[j] = {omega, zeta, K, vmax, a, {0.0, 0.0, 0.0}};
  hp.sense = SenseMode::kState;
  HydraulicPlant plant;
  Error err;
  check(plant.configure(hp, err) == Status::kOk, err.message);
  check(plant.sensors() == 9, "full-state sensors: 3 per joint");
  const double u[3] = {10.0, -0.2, 0.3};  // saturated; negative; positive, inside the limit
  for (int k = 0; k < 500; ++k) plant.step(u);  // 5 s: transients decay like e^{-125}
  double z[9];
  plant.sense(z);
  check_close(z[1], K * (1.0 + a) * vmax, 1e-12, "saturated valve: z2 = K (1+a) v_max");
  check_close(z[4], K * (1.0 - a) * -0.2, 1e-12, "v < 0: z2 = K (1-a) v");
  check_close(z[7], K * (1.0 + a) * 0.3, 1e-12, "v > 0: z2 = K (1+a) v");
  check_close(z[2], 0.0, 1e-12, "steady state: z3 = 0");

  // Errors name the key and value.
  hp.joint[1].zeta = -0.1;
  check(plant.configure(hp, err) == Status::kConfigRange, "zeta < 0 refused");
  check(std::strstr(err.message, "plant.hydraulic.zeta = -0.1 (joint 1), expected") != nullptr, err.message);
  hp.joint[1].zeta = zeta;
  hp.joint[2].asymmetry = 1.0;
  check(plant.configure(hp, err) == Status::kConfigRange, "asymmetry = 1 refused");
  check(std::strstr(err.message, "asymmetry = 1") != nullptr, err.message);
}

// The machine unlike the model (7)-(9): a dead time shifts the valve signal by whole ticks, the
// friction takes its signal off the steady velocity, a second resonance adds its own ramp lag.
void test_hydraulic_mismatch() {
  const double omega = 80.0, zeta = 0.3, K = 0.4, T = 0.01;
  Error err;
  HydraulicParams base;
  base.joints = 1;
  base.joint[0] = {omega, zeta, K};
  base.T = T;
  // dead time 2: the plant fed u_k moves exactly as the plant without it fed u_{k-2} (0 before)
  HydraulicParams hd = base;
  hd.joint[0].dead_time = 2;
  HydraulicPlant delayed, plain;
  check(delayed.configure(hd, err) == Status::kOk, err.message);
  check(plain.configure(base, err) == Status::kOk, err.message);
  double u[400];
  for (int k = 0; k < 400; ++k) u[k] = std::sin(0.05 * k) + 0.3 * std::cos(0.31 * k);
  double worst = 0.0, ya = 0.0, yb = 0.0;
  for (int run = 0; run < 2; ++run) {  // twice: reset() empties the delay line
    delayed.reset();
    plain.reset();
    for (int k = 0; k < 400; ++k) {
      const double shifted = k >= 2 ? u[k - 2] : 0.0;
      delayed.step(&u[k]);
      plain.step(&shifted);
      delayed.true_outputs(&ya);
      plain.true_outputs(&yb);
      worst = std::fmax(worst, std::fabs(ya - yb));
    }
  }
  check_value(worst == 0.0, "dead_time = 2 is the input delayed by two ticks, bit for bit", worst, 0.0);
  hd.joint[0].dead_time = 3;
  check(delayed.configure(hd, err) == Status::kConfigRange && std::strstr(err.message, "dead_time = 3"),
        err.message);

  // friction f: the steady velocity solves z2 = K (v - f tanh(z2 / vc)) (fixed point here)
  HydraulicParams hf = base;
  hf.joint[0].friction = 0.2;
  hf.joint[0].friction_velocity = 0.02;
  HydraulicPlant fr;
  check(fr.configure(hf, err) == Status::kOk, err.message);
  const double v = 1.5;
  for (int k = 0; k < 500; ++k) fr.step(&v);
  double z2 = K * v;
  for (int i = 0; i < 200; ++i) z2 = K * (v - 0.2 * std::tanh(z2 / 0.02));
  check_close(fr.linear().state(0)[1], z2, 1e-9, "friction: steady z2 = K (v - f tanh(z2/vc))");
  // with friction a tick is ceil(T / kFrictionSubstep) sub-steps; the clock still counts ticks
  check(fr.substeps() == 100 && fr.steps() == 500, "friction: 100 sub-steps per 10 ms tick");
  check(fr.time() == base.t0 + 500 * base.T, "friction: time is t0 + k T");

  // second resonance: under constant v the link lags the ramp K v t by 2 zeta/omega_h + 2 zeta_2/omega_2
  HydraulicParams hr = base;
  hr.joint[0].omega_2 = 150.0;
  hr.joint[0].zeta_2 = 0.1;
  HydraulicPlant res;
  check(res.configure(hr, err) == Status::kOk, err.message);
  check(res.linear().states() == 5, "a second resonance makes a 5th-order joint");
  for (int k = 0; k < 500; ++k) res.step(&v);
  double y = 0.0;
  res.true_outputs(&y);
  const double want = K * v * (500 * T - 2.0 * zeta / omega - 2.0 * 0.1 / 150.0);
  check_close(y, want, 1e-9, "second resonance: ramp lag 2 zeta/omega_h + 2 zeta_2/omega_2");
  hr.sense = SenseMode::kState;
  check(res.configure(hr, err) == Status::kConfigRange && std::strstr(err.message, "omega_2"),
        err.message);
}

void test_integrators() {
  Error err;
  LinearPlant si, di;
  check(si.configure(uniform_linear_params(single_integrator_axis(2.5), 1, 0.01), err) == Status::kOk,
        err.message);
  check(di.configure(uniform_linear_params(double_integrator_axis(), 2, 0.01), err) == Status::kOk,
        err.message);
  const double u1 = 0.3, u2[2] = {1.5, -2.0};
  double y[2];
  for (int k = 0; k < 100; ++k) {
    si.step(&u1);
    di.step(u2);
  }
  si.true_outputs(y);
  check_close(y[0], 2.5 * 0.3 * 1.0, 1e-13, "single integrator (39): z1 = K v t");
  di.true_outputs(y);
  check_close(y[0], 0.5 * 1.5 * 1.0, 1e-13, "double integrator (3)-(4): x1 = u t^2 / 2");
  check_close(y[1], 0.5 * -2.0 * 1.0, 1e-13, "double integrator axis 2");

  LinearPlantParams bad = uniform_linear_params(double_integrator_axis(), 2, 0.0);
  check(di.configure(bad, err) == Status::kConfigRange && std::strstr(err.message, "plant.linear.T = 0"),
        err.message);
}

ArmParams test_arm() {
  ArmParams a;
  a.l1 = 0.8;
  a.l2 = 0.6;
  a.m1 = 3.0;
  a.m2 = 2.0;
  a.lc1 = 0.35;
  a.lc2 = 0.25;
  a.I1 = 0.16;
  a.I2 = 0.06;
  return a;
}

// Kinetic energy summed link by link from centre-of-mass velocities (central differences of the
// centre positions along q + s qd) and link angular rates: independent of arm_inertia's formula.
double link_kinetic_energy(const ArmParams& a, const Vec2& q, const Vec2& qd) {
  auto centres = [&](const Vec2& qq, double c[6]) {
    const double x1 = a.l1 * std::cos(qq(0)), y1 = a.l1 * std::sin(qq(0));
    c[0] = a.lc1 * std::cos(qq(0));
    c[1] = a.lc1 * std::sin(qq(0));
    c[2] = x1 + a.lc2 * std::cos(qq(0) + qq(1));
    c[3] = y1 + a.lc2 * std::sin(qq(0) + qq(1));
    c[4] = x1 + a.l2 * std::cos(qq(0) + qq(1));  // payload at the tip
    c[5] = y1 + a.l2 * std::sin(qq(0) + qq(1));
  };
  const double h = 1e-6;
  double cp[6], cm[6];
  centres(q + h * qd, cp);
  centres(q - h * qd, cm);
  double v2[3];
  for (int i = 0; i < 3; ++i) {
    const double vx = (cp[2 * i] - cm[2 * i]) / (2 * h), vy = (cp[2 * i + 1] - cm[2 * i + 1]) / (2 * h);
    v2[i] = vx * vx + vy * vy;
  }
  const double w1 = qd(0), w2 = qd(0) + qd(1);
  return 0.5 * (a.m1 * v2[0] + a.I1 * w1 * w1 + a.m2 * v2[1] + a.I2 * w2 * w2 + a.payload * v2[2]);
}

void test_arm_inertia() {
  for (double payload : {0.0, 1.5}) {
    ArmParams a = test_arm();
    a.payload = payload;
    double worst = 0.0;
    bool spd = true, symmetric = true;
    for (int i = 0; i < 25; ++i) {
      for (int j = 0; j < 25; ++j) {
        const Vec2 q(-kPi + i * 2 * kPi / 24, -kPi + j * 2 * kPi / 24);
        const Mat2 M = arm_inertia(a, q);
        symmetric = symmetric && M(0, 1) == M(1, 0);
        spd = spd && M(0, 0) > 0 && M(0, 0) * M(1, 1) - M(0, 1) * M(1, 0) > 0;
        const Vec2 qd(0.7 - 0.05 * i, -1.1 + 0.09 * j);
        const double ke = 0.5 * qd.dot(M * qd);
        worst = std::fmax(worst, std::fabs(ke - link_kinetic_energy(a, q, qd)));
      }
    }
    check(symmetric, "M(q) symmetric on a 25x25 grid");
    check(spd, "M(q) positive definite on a 25x25 grid");
    check_value(worst < 1e-8, "q'^T M q' / 2 = link-by-link kinetic energy", worst, 1e-8);
  }
}

void test_arm_kinematics() {
  ArmParams a = test_arm();
  const double h = 1e-6;
  double worst_J = 0.0, worst_Jd = 0.0, worst_g = 0.0;
  for (int i = 0; i < 7; ++i) {
    const Vec2 q(-2.0 + 0.6 * i, 1.3 - 0.45 * i), qd(0.8 - 0.3 * i, -0.5 + 0.2 * i);
    const Mat2 J = arm_jacobian(a, q);
    for (int c = 0; c < 2; ++c) {
      Vec2 e = Vec2::Zero();
      e(c) = h;
      const Vec2 fd = (arm_tip(a, q + e) - arm_tip(a, q - e)) / (2 * h);
      worst_J = std::fmax(worst_J, (fd - J.col(c)).cwiseAbs().maxCoeff());
      // gravity torque dV/dq: with q' = 0 the bias is -g(q)
      const double dV = (arm_energy(a, q + e, Vec2::Zero()) - arm_energy(a, q - e, Vec2::Zero())) / (2 * h);
      worst_g = std::fmax(worst_g, std::fabs(dV + arm_bias(a, q, Vec2::Zero())(c)));
    }
    // d/dt (J(q) q') along q(t) = q + t q' with q' constant
    const Vec2 fd = (arm_jacobian(a, q + h * qd) - arm_jacobian(a, q - h * qd)) / (2 * h) * qd;
    worst_Jd = std::fmax(worst_Jd, (fd - arm_jdot_qdot(a, q, qd)).cwiseAbs().maxCoeff());
  }
  check_value(worst_J < 1e-8, "Jacobian = finite differences of the tip", worst_J, 1e-8);
  check_value(worst_Jd < 1e-8, "Jdot qdot = finite differences of J qdot", worst_Jd, 1e-8);
  check_value(worst_g < 1e-7, "gravity torque = dV/dq (finite differences)", worst_g, 1e-7);
}

double arm_energy_drift(double g) {
  ArmPlantParams p;
  p.arm = test_arm();
  p.arm.g = g;
  p.q0[0] = 0.3;
  p.q0[1] = -0.8;
  p.qd0[0] = 2.0;
  p.qd0[1] = -3.0;
  ArmPlant plant;
  Error err;
  check(plant.configure(p, err) == Status::kOk, err.message);
  check(plant.substeps() == 10, "default sub-rate: 10 RK4 steps per 10 ms period");
  const double zero[2] = {0.0, 0.0};
  const double e0 = plant.energy();
  double worst = 0.0;
  for (int k = 0; k < 1000; ++k) {  // 10 s
    plant.step(zero);
    worst = std::fmax(worst, std::fabs(plant.energy() - e0));
  }
  // relative to the kinetic energy scale (the potential's zero is arbitrary)
  return worst / (0.5 * p.arm.m1 * 4.0 + 0.5 * p.arm.m2 * 9.0);
}

void test_arm_energy_and_limits() {
  const double d0 = arm_energy_drift(0.0);
  check_value(d0 < 1e-6, "energy conserved to 1e-6 over 10 s, tau = 0, no gravity, no friction", d0, 1e-6);
  const double dg = arm_energy_drift(9.81);
  check_value(dg < 1e-6, "energy conserved to 1e-6 over 10 s with gravity (conservative)", dg, 1e-6);

  // Friction only removes energy; torque limits clamp.
  ArmPlantParams p;
  p.arm = test_arm();
  p.arm.viscous[0] = 0.5;
  p.arm.coulomb[1] = 0.3;
  p.tau_max[0] = 2.0;
  p.tau_max[1] = 1.0;
  ArmPlant clamped, direct;
  Error err;
  check(clamped.configure(p, err) == Status::kOk, err.message);
  check(direct.configure(p, err) == Status::kOk, err.message);
  const double big[2] = {50.0, -50.0}, lim[2] = {2.0, -1.0};
  for (int k = 0; k < 50; ++k) {
    clamped.step(big);
    direct.step(lim);
  }
  check(clamped.q() == direct.q() && clamped.qd() == direct.qd(), "torques clamped to tau_max");

  ArmPlantParams bad = p;
  bad.sub_rate = 500.0;
  check(clamped.configure(bad, err) == Status::kConfigRange && std::strstr(err.message, "plant.arm.sub_rate = 500"),
        err.message);
  bad.sub_rate = 1250.0;  // 12.5 steps per period
  check(clamped.configure(bad, err) == Status::kConfigRange, "sub_rate not a multiple of 1/T refused");
  bad = p;
  bad.arm.l1 = 0.0;
  check(clamped.configure(bad, err) == Status::kConfigRange && std::strstr(err.message, "plant.arm.l1 = 0"),
        err.message);
}

// A 3-axis single integrator with K = 1 and input 0 holds its initial state: outputs 1, 2, 3.
LinearPlantParams constant_plant() {
  LinearPlantParams lp = uniform_linear_params(single_integrator_axis(1.0), 3, 0.01);
  for (int j = 0; j < 3; ++j) lp.axis[j].x0[0] = j + 1.0;
  return lp;
}

void test_quantisation_and_dac() {
  LinearPlant plant;
  Error err;
  LinearPlantParams lp = constant_plant();
  lp.axis[0].x0[0] = 0.0123456;
  lp.axis[1].x0[0] = -2.7183;
  lp.axis[2].x0[0] = 7.5;
  check(plant.configure(lp, err) == Status::kOk, err.message);
  IoParams io;
  io.in[0].quantum = 0.001;
  io.in[1].quantum = 2.0 * kPi / 4096.0;  // 12-bit encoder
  io.in[2].min = -5.0;
  io.in[2].max = 5.0;
  for (int i = 0; i < 3; ++i) io.out[i] = {-10.0, 10.0, 12};
  EmulatedIo card;
  check(card.configure(plant, io, err) == Status::kOk, err.message);
  card.sample(0);
  double y[3];
  check(card.read(y), "fresh sample");
  check_close(y[0], 0.012, 1e-18, "A/D: 0.0123456 with quantum 0.001 -> 0.012");
  check_close(y[1], -1772.0 * 2.0 * kPi / 4096.0, 1e-15, "encoder: -2.7183 rad -> -1772 counts");
  check_close(y[2], 5.0, 0.0, "A/D range clamp to 5");
  // 12-bit D/A over +-10 V: LSB = 20/4096 V
  const double u[3] = {3.3, 11.0, -11.0};
  card.write(u);
  check_close(card.dac()[0], -10.0 + 2724.0 * 20.0 / 4096.0, 0.0, "D/A 3.3 V -> code 2724");
  check_close(card.dac()[1], 10.0 - 20.0 / 4096.0, 0.0, "D/A clamp high -> top code");
  check_close(card.dac()[2], -10.0, 0.0, "D/A clamp low -> code 0");
  const double z[3] = {0.0, -0.0, std::numeric_limits<double>::quiet_NaN()};
  card.write(z);
  check(card.dac()[0] == 0.0 && card.dac()[1] == 0.0 && card.dac()[2] == 0.0, "zero and NaN -> 0 V exactly");
  check(card.rejected_writes() == 1, "the NaN is counted, zeros are not");
  // No non-finite value reaches the plant: +-Inf get the zero output too, not the clamped
  // full-scale one (a fully open valve), on a quantising and on a plain D/A.
  const double big[3] = {3.3, 11.0, -11.0};
  card.write(big);
  const double inf = std::numeric_limits<double>::infinity();
  const double w[3] = {inf, -inf, 2.0};
  card.write(w);
  check(card.dac()[0] == 0.0 && card.dac()[1] == 0.0, "D/A: +Inf and -Inf -> 0 V, not the last value or a rail");
  check_close(card.dac()[2], -10.0 + 2458.0 * 20.0 / 4096.0, 0.0, "D/A: the finite channel converts as usual");
  check(card.rejected_writes() == 3, "every non-finite value counted");
  {
    IoParams plain;  // infinite range, no codes: a clamp cannot turn Inf into a number
    EmulatedIo c2;
    check(c2.configure(plant, plain, err) == Status::kOk, err.message);
    const double v[3] = {inf, -std::numeric_limits<double>::quiet_NaN(), -1e300};
    c2.write(v);
    check(c2.dac()[0] == 0.0 && c2.dac()[1] == 0.0 && c2.dac()[2] == -1e300 && c2.rejected_writes() == 2,
          "plain D/A: Inf and NaN -> 0, finite values pass");
    c2.reset();
    check(c2.rejected_writes() == 0, "reset() clears the count");
  }
  {
    IoParams wide;  // (1e308 - -1e308) / 2^12 overflows: refused at configuration, not NaN later
    for (int i = 0; i < 3; ++i) wide.out[i] = {-1e308, 1e308, 12};
    EmulatedIo c3;
    check(c3.configure(plant, wide, err) == Status::kConfigRange, "an overflowing D/A range is refused");
    lqtrack::test::check_msg(err, "card.dac_min[0], dac_max[0] = -1e+308, 1e+308 with dac_bits[0] = 12", "message names the keys");
    lqtrack::test::check_msg(err, "= inf, expected a finite normal number", "message says why");
  }
  card.advance();
  check(plant.steps() == 1, "advance() steps the plant once");
}

void test_noise() {
  LinearPlant plant;
  Error err;
  check(plant.configure(constant_plant(), err) == Status::kOk, err.message);
  IoParams io;
  io.in[0].noise_std = 0.5;
  io.in[2].noise_std = 0.02;
  io.seed = 12345;
  EmulatedIo a, b;
  check(a.configure(plant, io, err) == Status::kOk, err.message);
  check(b.configure(plant, io, err) == Status::kOk, err.message);
  const int N = 20000;
  double s0 = 0, ss0 = 0, s2 = 0, ss2 = 0;
  bool same = true, clean = true;
  for (int k = 0; k < N; ++k) {
    double ya[3], yb[3];
    a.sample(k);
    b.sample(k);
    a.read(ya);
    b.read(yb);
    same = same && std::memcmp(ya, yb, sizeof ya) == 0;
    clean = clean && ya[1] == 2.0;
    s0 += ya[0] - 1.0;
    ss0 += (ya[0] - 1.0) * (ya[0] - 1.0);
    s2 += ya[2] - 3.0;
    ss2 += (ya[2] - 3.0) * (ya[2] - 3.0);
  }
  check(same, "same seed: bit-identical samples");
  check(clean, "channel without noise untouched");
  // mean within 5 standard errors; std within 5 standard errors of the sample std (sigma/sqrt(2N))
  const double m0 = s0 / N, sd0 = std::sqrt(ss0 / N - m0 * m0);
  const double m2 = s2 / N, sd2 = std::sqrt(ss2 / N - m2 * m2);
  check_value(std::fabs(m0) < 5 * 0.5 / std::sqrt(N), "noise mean 0 (std 0.5)", m0, 0.0);
  check_value(std::fabs(sd0 - 0.5) < 5 * 0.5 / std::sqrt(2.0 * N), "noise std 0.5", sd0, 0.5);
  check_value(std::fabs(m2) < 5 * 0.02 / std::sqrt(N), "noise mean 0 (std 0.02)", m2, 0.0);
  check_value(std::fabs(sd2 - 0.02) < 5 * 0.02 / std::sqrt(2.0 * N), "noise std 0.02", sd2, 0.02);

  // The noise is noise_std times the generator's ziggurat normals (their distribution:
  // test_rng.cpp), one per noisy channel in channel order, every tick, stale or not.
  io.faults = 1;
  io.fault[0] = {3, 2, kAllChannels, FaultKind::kStale, 0.0};
  check(a.configure(plant, io, err) == Status::kOk, err.message);
  Rng ref(io.seed);
  bool stream = true;
  for (int k = 0; k < 200; ++k) {
    double z[2], y[3];
    ref.normals(z, 2);
    a.sample(k);
    const bool fresh = a.read(y);
    if (fresh) {
      stream = stream && y[0] == 1.0 + 0.5 * z[0] && y[1] == 2.0 && y[2] == 3.0 + 0.02 * z[1];
    }
    stream = stream && fresh == (k < 3 || k > 4);
  }
  check(stream, "card noise = noise_std * Rng(seed).normals, noisy channels in order");
  io.faults = 0;

  io.seed = 12346;
  check(b.configure(plant, io, err) == Status::kOk, err.message);
  a.reset();
  a.sample(0);
  b.sample(0);
  check(a.sampled()[0] != b.sampled()[0], "different seed: different noise");
}

void test_faults() {
  LinearPlant plant;
  Error err;
  check(plant.configure(constant_plant(), err) == Status::kOk, err.message);
  IoParams io;
  io.faults = 6;
  io.fault[0] = {2, 2, 0, FaultKind::kNaN, 0.0};           // ticks 2, 3 on channel 0
  io.fault[1] = {5, 1, 1, FaultKind::kPosInf, 0.0};        // tick 5 on channel 1
  io.fault[2] = {6, 1, 2, FaultKind::kNegInf, 0.0};        // tick 6 on channel 2
  io.fault[3] = {7, 3, kAllChannels, FaultKind::kValue, 1e6};  // ticks 7-9, all
  io.fault[4] = {11, 1, 2, FaultKind::kOffset, 0.25};      // spike at tick 11 on channel 2
  io.fault[5] = {13, 2, 1, FaultKind::kStale, 0.0};        // ticks 13, 14 stale on channel 1
  EmulatedIo card;
  check(card.configure(plant, io, err) == Status::kOk, err.message);
  const double nominal[3] = {1.0, 2.0, 3.0};
  for (int k = 0; k < 18; ++k) {
    card.sample(k);
    double y[3];
    const bool fresh = card.read(y);
    for (int c = 0; c < 3; ++c) {
      double want = nominal[c];
      if (c == 0 && (k == 2 || k == 3)) want = std::numeric_limits<double>::quiet_NaN();
      if (c == 1 && k == 5) want = std::numeric_limits<double>::infinity();
      if (c == 2 && k == 6) want = -std::numeric_limits<double>::infinity();
      if (k >= 7 && k <= 9) want = 1e6;
      if (c == 2 && k == 11) want = 3.25;
      const bool ok = std::isnan(want) ? std::isnan(y[c]) : y[c] == want;
      if (!ok) {
        std::printf("  tick %d channel %d\n", k, c);
        check_value(false, "fault on the right tick and channel", y[c], want);
      }
    }
    check_value(fresh == !(k == 13 || k == 14), "stale ticks read() false, others true", fresh, k);
  }

  // Stale keeps the previous value of that channel while the others stay fresh.
  LinearPlant ramp;
  check(ramp.configure(uniform_linear_params(single_integrator_axis(1.0), 2, 0.01), err) == Status::kOk,
        err.message);
  IoParams io2;
  io2.faults = 1;
  io2.fault[0] = {3, 2, 1, FaultKind::kStale, 0.0};
  check(card.configure(ramp, io2, err) == Status::kOk, err.message);
  const double one[2] = {1.0, 1.0};
  card.write(one);
  double last1 = 0.0;
  for (int k = 0; k < 7; ++k) {
    card.sample(k);
    double y[2];
    const bool fresh = card.read(y);
    const double t = 0.01 * k;
    check_close(y[0], t, 1e-15, "fresh channel follows the plant");
    if (k == 3 || k == 4) {
      check_value(!fresh && y[1] == last1, "stale channel keeps its old value", y[1], last1);
    } else {
      check(fresh, "fresh");
      check_close(y[1], t, 1e-15, "channel 1 after the dropout");
    }
    last1 = y[1];
    card.advance();
  }

  IoParams bad;
  bad.faults = 1;
  bad.fault[0] = {0, 1, 5, FaultKind::kNaN, 0.0};
  check(card.configure(ramp, bad, err) == Status::kConfigRange && std::strstr(err.message, "card.fault[0].channel = 5"),
        err.message);
  bad.fault[0] = {0, 0, 0, FaultKind::kNaN, 0.0};
  check(card.configure(ramp, bad, err) == Status::kConfigRange && std::strstr(err.message, "card.fault[0].ticks = 0"),
        err.message);
  FaultKind k;
  check(parse_fault_kind("stale", k) && k == FaultKind::kStale, "parse_fault_kind");
  check(!parse_fault_kind("bogus", k), "unknown fault kind refused");
}

void test_no_allocation_in_ticks() {
  static EmulatedHardware hw;  // large: keep it off the stack
  static HardwareParams hp;
  hp.kind = PlantKind::kHydraulic;
  hp.hydraulic.joints = 6;
  hp.io.in[0].noise_std = 1e-3;
  hp.io.faults = 1;
  hp.io.fault[0] = {10, 5, kAllChannels, FaultKind::kStale, 0.0};
  Error err;
  check(hw.configure(hp, err) == Status::kOk, err.message);
  static EmulatedHardware arm;
  static HardwareParams ap;
  ap.kind = PlantKind::kArm;
  check(arm.configure(ap, err) == Status::kOk, err.message);
  double y[kMaxChannels], u[kMaxChannels] = {0.1, -0.1, 0.2, 0.0, 0.3, -0.3};
  const std::uint64_t before = g_allocations;
  for (int k = 0; k < 200; ++k) {
    for (EmulatedHardware* h : {&hw, &arm}) {
      h->io().sample(k);
      h->io().read(y);
      h->io().write(u);
      h->io().advance();
      h->plant().true_outputs(y);
    }
  }
  check_value(g_allocations == before, "no heap allocation in sample/read/write/advance",
        static_cast<double>(g_allocations - before), 0.0);

  // reset() repeats a run bit for bit (noise reseeded, plant at its initial state).
  auto run = [&](double* out) {
    for (int k = 0; k < 50; ++k) {
      hw.io().sample(k);
      hw.io().read(y);
      out[k] = y[0];
      hw.io().write(u);
      hw.io().advance();
    }
  };
  double first[50], second[50];
  hw.reset();
  run(first);
  hw.reset();
  run(second);
  check(std::memcmp(first, second, sizeof first) == 0, "EmulatedHardware::reset repeats the run");
  check(hw.plant().time() == 50 * 0.01, "time after reset and 50 ticks = 50 T");
  hp.hydraulic.joint[3].omega_h = 0.0;
  check(hw.configure(hp, err) == Status::kConfigRange &&
            std::strstr(err.message, "plant.hydraulic.omega_h = 0 (joint 3)"),
        err.message);
}

}  // namespace

void* operator new(std::size_t n) {
  ++g_allocations;
  if (void* p = std::malloc(n ? n : 1)) return p;
  throw std::bad_alloc();
}
void operator delete(void* p) noexcept { std::free(p); }
void operator delete(void* p, std::size_t) noexcept { std::free(p); }

int main() {
  test_hydraulic_ramp();
  test_valve();
  test_hydraulic_mismatch();
  test_integrators();
  test_arm_inertia();
  test_arm_kinematics();
  test_arm_energy_and_limits();
  test_quantisation_and_dac();
  test_noise();
  test_faults();
  test_no_allocation_in_ticks();
  return lqtrack::test::finish("test_plants");
}
