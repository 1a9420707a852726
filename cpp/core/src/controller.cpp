#include "lqtrack/controller.hpp"

#include <Eigen/LU>
#include <Eigen/QR>
#include <cmath>
#include <cstdio>
#include <limits>
#include <type_traits>

#include "lqtrack/urdf_table.hpp"

namespace lqtrack {

namespace {

double sign(double v) { return v > 0.0 ? 1.0 : (v < 0.0 ? -1.0 : 0.0); }

// Axis j's nf feedback values are input channels j*nf .. j*nf + nf - 1; NF known at compile
// time makes this a few moves instead of a copy call per axis.
template <int NF>
void copy_feedback(const double* y, VecN<kMaxFeedback>* x, int axes) {
  for (int j = 0; j < axes; ++j) {
    double* xj = x[j].data();
    for (int c = 0; c < NF; ++c) xj[c] = y[j * NF + c];
  }
}

// One measured output per axis (p = 1), y_j = D x_j with NF states: the loops of the general
// case unrolled, the same sum from 0.0 in the same order (so the same bits).
template <int NF>
void single_output(const MatN<kMaxOutputs, kMaxFeedback>& D, const VecN<kMaxFeedback>* x,
                   double* y, int axes) {
  double d[NF];
  for (int c = 0; c < NF; ++c) d[c] = D(0, c);
  for (int j = 0; j < axes; ++j) {
    const double* xj = x[j].data();
    double s = 0.0;
    for (int c = 0; c < NF; ++c) s += d[c] * xj[c];
    y[j] = s;
  }
}

// u_j = u_ff_j + G_j x_j + F_j r_j + Kv_j (r_j - r_{j-1}) / T for one-input, one-output axes,
// the sums of law_fixed in its order (so the same bits), with x_j read in place from the card's
// channels j NF .. j NF + NF - 1. Every array behind its own pointer: the compiler vectorises
// over the axes without alias checks.
template <class Elem, int NF, bool ConstG>
void law_axes(int axes, TypedRow<Elem> G, TypedRow<Elem> r, TypedRow<Elem> rp, TypedRow<Elem> uff,
              const double* __restrict Gc, const double* __restrict F, const double* __restrict Kv,
              double T, const double* __restrict x, double* __restrict u, double* __restrict out,
              double* __restrict uff_used, double* __restrict r_used) {
  for (int j = 0; j < axes; ++j) {
    const double ff = uff[j];
    double s = ff;
    for (int c = 0; c < NF; ++c) {
      if constexpr (ConstG) {
        s += Gc[j * NF + c] * x[j * NF + c];
      } else {
        s += G[j * NF + c] * x[j * NF + c];
      }
    }
    const double rj = r[j];
    s += F[j] * rj + Kv[j] * ((rj - rp[j]) / T);
    u[j] = s;
    out[j] = s;
    uff_used[j] = ff;
    r_used[j] = rj;
  }
}

}  // namespace

Status Controller::configure(const ControllerOptions& opt, const Table& table, IoCard& card,
                             Error& err) {
  table_ = nullptr;
  card_ = nullptr;
  tick_fn_ = nullptr;
  if (!table.loaded()) return err.set(Status::kNotLoaded, "controller: no table loaded");
  // Only what the core needs to index the table, the card and its options safely. Whether a
  // table suits a configuration, with the reason, is the host's one check (check_table and the
  // TableExpect of the load), made before this.
  const bool arm = table.law() == Law::kComputedTorque;
  const int J = table.axes(), nf = table.feedback(), m = table.inputs(), p = table.outputs();
  const bool est_feedback = table.law() == Law::kLqEstimated;
  // Law 10: the card senses q then q' of every joint and drives one torque per joint.
  const bool urdf = table.law() == Law::kUrdfTorque;
  const int nv = urdf ? table.model_size() - kUrdfLawParams : 0;
  const int nin = arm ? 4 : urdf ? 2 * nv : J * (est_feedback ? p : nf);
  const int nout = arm ? 2 : urdf ? nv : J * m;
  const bool fits =
      (arm || urdf) == (opt.source == FeedbackSource::kArmKinematics) && nf == opt.map_cols && p == opt.map_rows &&
      card.input_channels() == nin && card.output_channels() == nout && opt.input_channels == nin &&
      opt.output_channels == nout && (!opt.watchdog || table.has_trajectory()) &&
      (!arm || (J == 2 && nf == 2 && m == 1 && p == 1 && table.model_size() == kArmModelParams)) &&
      opt.rate_hz > 0.0 && std::fabs(table.period() * opt.rate_hz - 1.0) <= 1e-9;
  if (!fits) {
    return err.set(Status::kTableExpectMismatch,
                   "controller: table (law %s, %d axes, feedback %d, inputs %d, outputs %d, T %.17g s) does not "
                   "fit the options (%d/%d channels, rate %.17g Hz) and card (%d/%d channels)",
                   law_name(table.law()), J, nf, m, p, table.period(), opt.input_channels,
                   opt.output_channels, opt.rate_hz, card.input_channels(), card.output_channels());
  }
  est_on_ = est_feedback_ = false;
  if (table.has_estimator()) {
    if (est_.configure(table, err) != Status::kOk) return err.status;
    est_on_ = true;
    est_feedback_ = est_feedback;
  }
  for (double& v : est_u_) v = 0.0;
  opt_ = opt;
  arm_ = arm;
  urdf_ = urdf;
  if (urdf && urdf_from_table(table.urdf_model(), table.urdf_values(), table.model(), table.model_size(), J,
                              urdf_model_, urdf_law_, err) != Status::kOk) {
    urdf_ = false;
    return err.status;
  }
  if (arm) {
    const TableRow md = table.model();
    model_ = ArmParams();
    model_.l1 = md[0], model_.l2 = md[1], model_.m1 = md[2], model_.m2 = md[3];
    model_.lc1 = md[4], model_.lc2 = md[5], model_.I1 = md[6], model_.I2 = md[7], model_.g = md[8];
    opt_.arm_model = model_;
  }
  J_ = J, nf_ = nf, m_ = m, p_ = p, nin_ = nin, nout_ = nout;
  N_ = table.samples();
  T_ = table.period();
  t0_ = table.t0();
  D_.resize(p, nf);
  for (int i = 0; i < p; ++i) {
    for (int c = 0; c < nf; ++c) D_(i, c) = opt.output_map[i][c];
  }
  identity_map_ = p == nf;
  for (int i = 0; i < p; ++i) {
    for (int c = 0; c < nf; ++c) identity_map_ = identity_map_ && D_(i, c) == (i == c ? 1.0 : 0.0);
  }
  // Least-squares inverse: the state that gives a held output (y = [1 0 0] x -> x = [y 0 0]).
  const Eigen::MatrixXd Dd = D_;
  const Eigen::MatrixXd pinv = Dd.completeOrthogonalDecomposition().pseudoInverse();
  Dpinv_ = pinv;
  for (auto& x : x_) x.setZero(nf);
  table_ = &table;
  card_ = &card;
  next_ = 0;
  st_ = ControllerStatus();
  overrun_pending_ = 0;
  cycle_row_ = 0;
  computed_ = closed_ = target_pending_ = false;
  good_tick_ = -1;
  preview_ = table.law() == Law::kPreview;
  if (stream_ != nullptr && (!preview_ || stream_->width() != J * p ||
                             stream_->capacity() < table.preview_rows() + 1)) {
    table_ = nullptr;
    return err.set(Status::kTableExpectMismatch,
                   "controller: a streamed reference needs a preview table with %d values per sample "
                   "and a ring of at least %lld samples (law %s, ring of %lld samples of %d values)",
                   J * p, static_cast<long long>(table.preview_rows() + 1), law_name(table.law()),
                   static_cast<long long>(stream_->capacity()), stream_->width());
  }
  double r0[kMaxAxes * kMaxOutputs];
  const TableRow tr0 = table.r(0);
  for (int i = 0; i < J * p; ++i) r0[i] = stream_ != nullptr ? stream_->at(0)[i] : tr0[i];
  for (int i = 0; i < J * p; ++i) {
    r_prev_[i] = r_prev2_[i] = r_used_[i] = r0[i];
    y_meas_[i] = last_good_[i] = hold_[i] = stop_vel_[i] = 0.0;
  }
  for (double& v : u_axis_) v = 0.0;
  for (double& v : uff_used_) v = 0.0;
  for (double& v : pending_) v = 0.0;
  for (double& v : out_) v = 0.0;
  for (double& v : y_) v = 0.0;  // the channels past nin stay 0: tick_lanes checks them against 0
  for (int i = 0; i < kMaxChannels; ++i) {
    sensor_ok_[i] = i < nin ? std::fmin(opt.sensor_limit[i], std::numeric_limits<double>::max()) : 0.0;
    out_ok_[i] = i < nout ? std::fmin(opt.u_max[i], std::numeric_limits<double>::max()) : 0.0;
  }
  if (arm) terms_ = arm_terms(model_);
  choose_law_kernel(table);
  return Status::kOk;
}

// Everything about the law that does not change from tick to tick is settled here: the element
// type, the per-axis shape, where the rows lie, the constant gains as double.
void Controller::choose_law_kernel(const Table& tb) {
  const bool f32 = tb.stored_as_float32();
  law_fn_ = f32 ? &Controller::law_as<float> : &Controller::law_as<double>;
  if (tb.law() == Law::kConstrained) {
    law_fn_ = f32 ? &Controller::law_constrained<float> : &Controller::law_constrained<double>;
    return;
  }
  // A preview table has no u_ff section (law_preview forms it), a compact one no h: law_as.
  if (preview_ || tb.compact()) return;
  const std::ptrdiff_t item = f32 ? 4 : 8;
  const std::int64_t last = N_ - 1;
  const bool const_g = !tb.per_sample_gains();
  G_base_ = tb.G(0).bytes();
  r_base_ = tb.r(0).bytes();
  uff_base_ = tb.u_ff(0).bytes();
  G_step_ = const_g ? 0 : item * J_ * m_ * nf_;
  r_step_ = item * J_ * p_;
  uff_step_ = item * J_ * m_;
  const TableRow G0 = tb.G(0), F = tb.F(), Kv = tb.Kv();
  for (int i = 0; i < J_ * m_ * nf_; ++i) G_const_[i] = G0[i];
  for (int i = 0; i < J_ * m_ * p_; ++i) F_const_[i] = F[i], Kv_const_[i] = Kv[i];
  // Direct row addressing only where the table's accessors agree with it.
  const bool affine = tb.G(last).bytes() == G_base_ + last * G_step_ &&
                      tb.r(last).bytes() == r_base_ + last * r_step_ &&
                      tb.u_ff(last).bytes() == uff_base_ + last * uff_step_;
  if (!affine || m_ != 1 || p_ != 1) return;
  // The lanes tick where the rest of the tick is the plain one: the outputs are the axes' u, the
  // feedback the card's channels, no estimator, watchdog or streamed reference.
  const bool lanes = !arm_ && !urdf_ && !est_on_ && !opt_.watchdog && stream_ == nullptr;
  using Kernel = void (Controller::*)(const Row&);
  using Tick = void (Controller::*)();
  auto pick = [&](auto nf) {
    constexpr int NF = decltype(nf)::value;
    if (f32) {
      law_fn_ = const_g ? Kernel(&Controller::law_fixed<float, NF, 1, 1, true>)
                        : Kernel(&Controller::law_fixed<float, NF, 1, 1, false>);
      tick_fn_ = const_g ? Tick(&Controller::tick_lanes<float, NF, true>)
                         : Tick(&Controller::tick_lanes<float, NF, false>);
    } else {
      law_fn_ = const_g ? Kernel(&Controller::law_fixed<double, NF, 1, 1, true>)
                        : Kernel(&Controller::law_fixed<double, NF, 1, 1, false>);
      tick_fn_ = const_g ? Tick(&Controller::tick_lanes<double, NF, true>)
                         : Tick(&Controller::tick_lanes<double, NF, false>);
    }
    if (!lanes) tick_fn_ = nullptr;
  };
  switch (nf_) {
    case 1: pick(std::integral_constant<int, 1>{}); break;  // P laws
    case 2: pick(std::integral_constant<int, 2>{}); break;  // computed torque, 2-state plants
    case 3: pick(std::integral_constant<int, 3>{}); break;  // full state of a hydraulic joint
    default: break;
  }
}

bool Controller::measurement_ok(int& bad) const {
  // One compare per value without a branch; the first bad channel is looked for only on a fault.
  bool ok = true;
  for (int i = 0; i < nin_; ++i) ok &= std::fabs(y_[i]) <= sensor_ok_[i];
  if (ok) {
    bad = -1;
    return true;
  }
  for (int i = 0; i < nin_; ++i) {
    if (!std::isfinite(y_[i]) || std::fabs(y_[i]) > opt_.sensor_limit[i]) {
      bad = i;
      return false;
    }
  }
  bad = -1;
  return true;
}

void Controller::form_feedback() {
  if (arm_) {
    const Vec2 q(y_[0], y_[1]), qd(y_[2], y_[3]);
    trig_ = arm_trig(q);  // the tick's only sines and cosines
    const Vec2 pos = arm_tip(model_, trig_);
    const Vec2 vel = arm_jacobian(model_, trig_) * qd;
    for (int i = 0; i < 2; ++i) {
      x_[i](0) = pos(i);
      x_[i](1) = vel(i);
      y_meas_[i] = pos(i);
      q_[i] = y_[i];
      qd_[i] = y_[2 + i];
    }
    return;
  }
  if (urdf_) {  // x of a joint axis [q_i, q_i'], of a task axis [p_i, p_i'] (urdf_task_state)
    const int nv = urdf_model_.nv;
    const double* q = y_;
    const double* qd = y_ + nv;
    urdf_pose(urdf_model_, q, urdf_pose_);
    double pos[3], vel[kMaxUrdfJoints];
    urdf_task_state(urdf_model_, urdf_law_, urdf_pose_, qd, pos, vel);
    for (int i = 0; i < J_; ++i) {
      x_[i](0) = urdf_law_.task ? pos[i] : q[i];
      x_[i](1) = vel[i];
      y_meas_[i] = x_[i](0);
    }
    return;
  }
  if (est_feedback_) {  // law 8: x = xhat, the card's channels are the outputs
    const double* xh = est_.state();
    for (int j = 0; j < J_; ++j) {
      for (int c = 0; c < nf_; ++c) x_[j](c) = xh[j * nf_ + c];
    }
    for (int i = 0; i < J_ * p_; ++i) y_meas_[i] = y_[i];
    return;
  }
  switch (nf_) {
    case 1: copy_feedback<1>(y_, x_, J_); break;
    case 2: copy_feedback<2>(y_, x_, J_); break;
    case 3: copy_feedback<3>(y_, x_, J_); break;
    default:
      for (int j = 0; j < J_; ++j) {
        for (int c = 0; c < nf_; ++c) x_[j](c) = y_[j * nf_ + c];
      }
  }
  if (identity_map_) {  // p = nf: y_meas_[j p + i] = y_[j nf + i] is one contiguous copy
    for (int i = 0; i < J_ * p_; ++i) y_meas_[i] = y_[i];
    return;
  }
  if (p_ == 1 && nf_ == 2) return single_output<2>(D_, x_, y_meas_, J_);
  if (p_ == 1 && nf_ == 3) return single_output<3>(D_, x_, y_meas_, J_);
  for (int j = 0; j < J_; ++j) {
    for (int i = 0; i < p_; ++i) {
      double s = 0.0;
      for (int c = 0; c < nf_; ++c) s += D_(i, c) * x_[j](c);
      y_meas_[j * p_ + i] = s;
    }
  }
}

void Controller::target_from_position() {
  const int n = J_ * p_;
  // A sample older than the last tick is not where the axis is (a dropout, a stale run, no
  // valid sample since tick 0): hold that instead would drive the axis back to it.
  target_pending_ = good_tick_ < 0 || good_tick_ < st_.tick - 1;
  for (int i = 0; i < n; ++i) {
    hold_[i] = target_pending_ ? r_prev_[i] : last_good_[i];
    stop_vel_[i] = 0.0;
  }
}

void Controller::latch(Status s, Reaction r, int channel, double value, double limit) {
  if (st_.fault != Status::kOk) return;
  st_.fault = s;
  st_.reaction = r;
  st_.fault_tick = st_.tick;
  st_.fault_t = st_.t;
  st_.fault_channel = channel;
  st_.fault_value = value;
  st_.fault_limit = limit;
  const int n = J_ * p_;
  if (r == Reaction::kHold || (r == Reaction::kStop && !closed_)) {
    // Before any normal tick the reference has neither tracked value nor velocity to brake
    // from: the axis is at rest where it is, and stop holds there like hold.
    target_from_position();
  } else if (r == Reaction::kStop) {
    // From the reference and velocity of the last normally computed tick: this one when the
    // fault comes after the control was computed (saturation, non-finite output, overrun).
    for (int i = 0; i < n; ++i) {
      if (computed_) {
        hold_[i] = r_used_[i];
        stop_vel_[i] = st_.tick > 0 ? (r_used_[i] - r_prev_[i]) / T_ : 0.0;
      } else {
        hold_[i] = r_prev_[i];
        stop_vel_[i] = (r_prev_[i] - r_prev2_[i]) / T_;
      }
    }
  } else {
    for (int i = 0; i < n; ++i) hold_[i] = r_prev_[i], stop_vel_[i] = 0.0;
  }
}

void Controller::report_overrun(std::int64_t missed) { overrun_pending_ = missed; }

void Controller::latch_pending_overrun() {
  if (overrun_pending_ == 0) return;
  latch(Status::kFaultOverrun, opt_.overrun_reaction, -1, static_cast<double>(overrun_pending_),
        static_cast<double>(opt_.overrun_limit));
  overrun_pending_ = 0;
}

bool Controller::sample_and_check(bool fresh) {
  st_.fresh = fresh;
  if (!fresh) {
    ++st_.stale_run;
    ++st_.stale_total;
    if (st_.stale_run > opt_.dropout_limit) {
      latch(Status::kFaultDropout, opt_.dropout_reaction, -1, st_.stale_run, opt_.dropout_limit);
    }
  } else {
    st_.stale_run = 0;
  }
  int bad = -1;
  const bool meas_ok = measurement_ok(bad);
  if (!meas_ok) latch(Status::kFaultSensor, opt_.sensor_reaction, bad, y_[bad], opt_.sensor_limit[bad]);
  if (est_on_) estimator_sample(meas_ok && fresh);
  form_feedback();
  if (meas_ok && fresh) {
    for (int i = 0; i < J_ * p_; ++i) last_good_[i] = y_meas_[i];
    good_tick_ = st_.tick;
  }
  return meas_ok;
}

inline Controller::Row Controller::table_row(std::int64_t k) {
  Row rw{k, k > 0 ? k - 1 : 0};
  const std::int64_t cycle_row = cycle_row_;  // k mod N, kept without a division per tick
  cycle_row_ = cycle_row + 1 == N_ ? 0 : cycle_row + 1;
  st_.beyond_table = false;
  if (k >= N_) {
    if (opt_.at_end == AtEnd::kRepeat) {
      rw.row = cycle_row;
      rw.prev = rw.row == 0 ? N_ - 1 : rw.row - 1;
    } else {
      rw.row = rw.prev = N_ - 1;
      st_.beyond_table = true;
      if (opt_.at_end == AtEnd::kStop) {
        latch(Status::kFaultEndOfTable, Reaction::kStop, -1, static_cast<double>(N_), 0.0);
      }
    }
  }
  return rw;
}

void Controller::watchdog(std::int64_t row, bool meas_ok) {
  if (!opt_.watchdog || st_.fault != Status::kOk || !meas_ok) return;
  const TableRow yo = table_->y_opt(row);
  // With an estimator the filtered output C xhat, not one noisy sample, is compared.
  const double* y = est_on_ ? est_.output() : y_meas_;
  for (int j = 0; j < J_; ++j) {
    for (int i = 0; i < p_; ++i) {
      const double e = y[j * p_ + i] - yo[j * p_ + i];
      if (std::fabs(e) > opt_.watchdog_limit[j]) {
        latch(Status::kFaultWatchdog, opt_.watchdog_reaction, j, e, opt_.watchdog_limit[j]);
        return;
      }
    }
  }
}

void Controller::law(const Row& rw) {
  if (preview_) {  // the feedforward from the kernel (preview.cpp)
    law_preview(rw);
    return;
  }
  (this->*law_fn_)(rw);
}

// The same sums in the same order as law_as, so the same bits.
template <class Elem, int NF, int M, int P, bool ConstG>
void Controller::law_fixed(const Row& rw) {
  const TypedRow<Elem> G(G_base_ + rw.row * G_step_);
  const TypedRow<Elem> r(r_base_ + rw.row * r_step_), rp(r_base_ + rw.prev * r_step_);
  const TypedRow<Elem> uff(uff_base_ + rw.row * uff_step_);
  const double T = T_;
  for (int j = 0; j < J_; ++j) {
    const double* xj = x_[j].data();
    for (int a = 0; a < M; ++a) {
      const int ja = j * M + a;
      const double ff = uff[ja];
      double s = ff;
      for (int c = 0; c < NF; ++c) {
        if constexpr (ConstG) {
          s += G_const_[ja * NF + c] * xj[c];
        } else {
          s += G[ja * NF + c] * xj[c];
        }
      }
      for (int i = 0; i < P; ++i) {
        const double ri = r[j * P + i];
        s += F_const_[ja * P + i] * ri + Kv_const_[ja * P + i] * ((ri - rp[j * P + i]) / T);
      }
      u_axis_[ja] = s;
      uff_used_[ja] = ff;
    }
  }
  for (int i = 0; i < J_ * P; ++i) r_used_[i] = r[i];
  computed_ = closed_ = true;
}

template <class Elem>
void Controller::law_as(const Row& rw) {
  const Table& tb = *table_;
  const auto G = tb.G(rw.row).as<Elem>();
  const auto F = tb.F().as<Elem>();
  const auto Kv = tb.Kv().as<Elem>();
  const auto r = tb.r(rw.row).as<Elem>();
  const auto rp = tb.r(rw.prev).as<Elem>();
  const auto uff = tb.u_ff(rw.row).as<Elem>();
  for (int j = 0; j < J_; ++j) {
    const auto rj = r + j * p_;
    const auto rpj = rp + j * p_;
    const auto Gj = G + j * m_ * nf_;
    const auto Fj = F + j * m_ * p_;
    const auto Kj = Kv + j * m_ * p_;
    for (int a = 0; a < m_; ++a) {
      double s = uff[j * m_ + a];
      for (int c = 0; c < nf_; ++c) s += Gj[a * nf_ + c] * x_[j](c);
      for (int i = 0; i < p_; ++i) s += Fj[a * p_ + i] * rj[i] + Kj[a * p_ + i] * ((rj[i] - rpj[i]) / T_);
      u_axis_[j * m_ + a] = s;
      uff_used_[j * m_ + a] = uff[j * m_ + a];
    }
  }
  for (int i = 0; i < J_ * p_; ++i) r_used_[i] = r[i];
  computed_ = closed_ = true;
}

// Law 7: u_k = u*_k + G_k (x_k - x*_k) about the constrained optimum (|u*| <= u_max), so the
// output leaves u* only by the feedback on the deviation from x*; the log's u_ff is
// u*_k - G_k x*_k, the same law in the affine form u = G_k x + u_ff.
template <class Elem>
void Controller::law_constrained(const Row& rw) {
  const Table& tb = *table_;
  const auto G = tb.G(rw.row).as<Elem>();
  const auto xo = tb.x_opt(rw.row).as<Elem>();
  const auto uo = tb.u_opt(rw.row).as<Elem>();
  const auto r = tb.r(rw.row).as<Elem>();
  for (int j = 0; j < J_; ++j) {
    const auto Gj = G + j * m_ * nf_;
    const auto xj = xo + j * nf_;
    for (int a = 0; a < m_; ++a) {
      double s = uo[j * m_ + a];
      double ff = s;
      for (int c = 0; c < nf_; ++c) {
        const double g = Gj[a * nf_ + c];
        s += g * (x_[j](c) - xj[c]);
        ff -= g * xj[c];
      }
      u_axis_[j * m_ + a] = s;
      uff_used_[j * m_ + a] = ff;
    }
  }
  for (int i = 0; i < J_ * p_; ++i) r_used_[i] = r[i];
  computed_ = closed_ = true;
}

bool Controller::safe_state(bool meas_ok) {
  const int np = J_ * p_;
  const Reaction mode = st_.reaction;
  // Only a valid fresh sample is the axis now: on any other there is nothing to regulate
  // against, and a target still to be taken waits for one.
  const bool usable = meas_ok && st_.fresh;
  if (target_pending_ && usable && mode != Reaction::kZero) {
    for (int i = 0; i < np; ++i) hold_[i] = last_good_[i];
    target_pending_ = false;
  }
  const bool force_zero = mode == Reaction::kZero || !usable || target_pending_;
  // Feedback only with the steady-state gain G_0 (a backward Riccati solution has converged at
  // the first row), towards the held output or along the stop profile.
  if (mode == Reaction::kStop) {
    for (int i = 0; i < np; ++i) {
      const double decel = opt_.stop_decel[i / p_];
      const double v = stop_vel_[i];
      const double speed = std::fabs(v) - decel * T_;
      stop_vel_[i] = speed > 0.0 ? sign(v) * speed : 0.0;
      hold_[i] += stop_vel_[i] * T_;
    }
  }
  const TableRow G = table_->G(0);
  for (int j = 0; j < J_; ++j) {
    // x - x_ref with x_ref = D^+ y_target, the state that gives the target output at rest.
    double e[kMaxFeedback];
    for (int c = 0; c < nf_; ++c) {
      double xr = 0.0;
      for (int i = 0; i < p_; ++i) xr += Dpinv_(c, i) * hold_[j * p_ + i];
      e[c] = x_[j](c) - xr;
    }
    const TableRow Gj = G + j * m_ * nf_;
    for (int a = 0; a < m_; ++a) {
      double s = 0.0;
      for (int c = 0; c < nf_; ++c) s += Gj[a * nf_ + c] * e[c];
      u_axis_[j * m_ + a] = force_zero ? 0.0 : s;
      uff_used_[j * m_ + a] = 0.0;
    }
  }
  for (int i = 0; i < np; ++i) r_used_[i] = hold_[i];
  return force_zero;
}

void Controller::output_channels_from_law(bool force_zero) {
  if (arm_) {
    if (force_zero) {
      out_[0] = out_[1] = 0.0;
    } else {
      const Vec2 qd(qd_[0], qd_[1]);
      const Vec2 ut(u_axis_[0], u_axis_[1]);
      const Mat2 Jq = arm_jacobian(model_, trig_);
      const Vec2 qdd = Jq.inverse() * (ut - arm_jdot_qdot(model_, trig_, qd));
      const Vec2 tau = arm_inertia(terms_, trig_) * qdd - arm_bias(terms_, trig_, qd);
      out_[0] = tau(0);
      out_[1] = tau(1);
    }
  } else if (urdf_) {
    if (force_zero) {
      for (int c = 0; c < nout_; ++c) out_[c] = 0.0;
    } else {
      const int nv = urdf_model_.nv;
      urdf_law_torque(urdf_model_, urdf_law_, urdf_pose_, y_, y_ + nv, u_axis_, out_);
    }
  } else {
    for (int c = 0; c < nout_; ++c) out_[c] = force_zero ? 0.0 : u_axis_[c];
  }
}

void Controller::limit_and_check() {
  // Finiteness before anything is committed; then the limits.
  bool finite = true;
  for (int c = 0; c < nout_; ++c) finite &= std::isfinite(out_[c]);
  int nonfinite = -1;
  for (int c = 0; c < nout_ && nonfinite < 0 && !finite; ++c) {
    if (!std::isfinite(out_[c])) nonfinite = c;
  }
  if (nonfinite >= 0) {
    if (st_.fault == Status::kOk) {
      latch(Status::kFaultNonFiniteOutput, Reaction::kZero, nonfinite, out_[nonfinite], 0.0);
    } else {
      ++st_.zeroed_outputs;
    }
    for (int c = 0; c < nout_; ++c) out_[c] = 0.0;
    for (int i = 0; i < J_ * m_; ++i) u_axis_[i] = 0.0;
  }
  // One pass without branches: the clamp, the first saturated channel, and u_axis_ = out_.
  int sat_channel = nout_;
  const bool copy_u = !arm_ && !urdf_;  // computed torque: u stays the acceleration command
  for (int c = nout_ - 1; c >= 0; --c) {
    const double lim = opt_.u_max[c], v = out_[c];
    const bool hi = v > lim, lo = v < -lim;
    const double o = hi ? lim : (lo ? -lim : v);
    sat_channel = hi || lo ? c : sat_channel;
    out_[c] = o;
    if (copy_u) u_axis_[c] = o;
  }
  const bool saturated = sat_channel < nout_;
  count_saturation(saturated, saturated ? sat_channel : -1);
}

inline void Controller::count_saturation(bool saturated, int sat_channel) {
  st_.saturated = saturated;
  st_.saturated_run = saturated ? st_.saturated_run + 1 : 0;
  if (opt_.saturation_check && st_.fault == Status::kOk &&
      static_cast<double>(st_.saturated_run) * T_ > opt_.saturation_time) {
    latch(Status::kFaultSaturation, opt_.saturation_reaction, sat_channel,
          static_cast<double>(st_.saturated_run) * T_, opt_.saturation_time);
  }
}

void Controller::write_outputs(std::int64_t k, bool normal) {
  for (int i = 0; i < J_ * p_; ++i) {
    r_prev2_[i] = r_prev_[i];
    r_prev_[i] = r_used_[i];
  }
  computed_ = false;  // committed: a later latch (overrun) starts from r_prev_ and r_prev2_
  if (!opt_.delay) {
    card_->write(out_);
    estimator_written(out_);
    return;
  }
  // One tick late, except that nothing computed before the fault is written at or after it:
  // the fault tick writes 0, and this tick's output goes out next only if the safe state made it.
  const bool fault_now = st_.fault != Status::kOk && st_.fault_tick == k;
  if (fault_now) {
    for (int c = 0; c < nout_; ++c) pending_[c] = 0.0;
  }
  card_->write(pending_);
  estimator_written(pending_);
  const bool keep = !(fault_now && normal);
  for (int c = 0; c < nout_; ++c) pending_[c] = keep ? out_[c] : 0.0;
}

void Controller::estimator_sample(bool usable) { est_.correct(y_, usable); }

void Controller::estimator_written(const double* u) {
  if (!est_on_) return;
  for (int c = 0; c < nout_; ++c) est_u_[c] = u[c];
  est_.predict(est_u_);
}

void Controller::sub_sample() {
  if (table_ == nullptr || !est_on_) return;
  const bool fresh = card_->read(y_);
  int bad = -1;
  const bool meas_ok = measurement_ok(bad);
  if (!meas_ok) latch(Status::kFaultSensor, opt_.sensor_reaction, bad, y_[bad], opt_.sensor_limit[bad]);
  estimator_sample(meas_ok && fresh);
  est_.predict(est_u_);
}

void Controller::tick() {
  if (table_ == nullptr) return;
  if (tick_fn_ != nullptr) {
    (this->*tick_fn_)();
    return;
  }
  const std::int64_t k = begin_tick();
  finish_tick(k, sample_and_check(card_->read(y_)));
}

inline std::int64_t Controller::begin_tick() {
  const std::int64_t k = next_;
  computed_ = false;
  st_.tick = k;
  st_.t = t0_ + static_cast<double>(k) * T_;
  // A deadline missed after the previous tick: this tick is the first in the safe state.
  latch_pending_overrun();
  return k;
}

void Controller::finish_tick(std::int64_t k, bool meas_ok) {
  const Row rw = stream_ != nullptr ? stream_row(k) : table_row(k);
  watchdog(rw.row, meas_ok);
  const bool normal = st_.reaction == Reaction::kNone;
  bool force_zero = false;
  if (normal) {
    law(rw);
  } else {
    force_zero = safe_state(meas_ok);
  }
  output_channels_from_law(force_zero);
  if (force_zero) ++st_.zeroed_outputs;
  limit_and_check();
  write_outputs(k, normal);
  if (stream_ != nullptr) stream_->release_before(k);  // tick k + 1 reads from sample k on
  next_ = k + 1;
}

// The steps of tick() for a normal tick, each over kMaxAxes lanes (NF kMaxAxes input channels)
// with a trip count known at compile time; the lanes past the axes hold 0 and are never read.
template <class Elem, int NF, bool ConstG>
void Controller::tick_lanes() {
  const std::int64_t k = begin_tick();
  const bool fresh = card_->read(y_);
  // One mask for the whole tick: a fresh sample, every channel within its limit (so finite),
  // no fault latched, a row to read. Anything else: the general steps from the sample on.
  bool ok = fresh && st_.fault == Status::kOk && (k < N_ || opt_.at_end == AtEnd::kRepeat);
  for (int i = 0; i < kMaxAxes * NF; ++i) ok &= std::fabs(y_[i]) <= sensor_ok_[i];
  if (!ok) {
    finish_tick(k, sample_and_check(fresh));
    return;
  }
  st_.fresh = true;
  st_.stale_run = 0;
  // y = D x as form_feedback() forms it: a copy for D = I, else the sum from 0.0 in its order.
  if (NF == 1 && identity_map_) {
    for (int i = 0; i < kMaxAxes; ++i) y_meas_[i] = y_[i];
  } else {
    double d[NF];
    for (int c = 0; c < NF; ++c) d[c] = D_(0, c);
    for (int j = 0; j < kMaxAxes; ++j) {
      double s = 0.0;
      for (int c = 0; c < NF; ++c) s += d[c] * y_[j * NF + c];
      y_meas_[j] = s;
    }
  }
  for (int i = 0; i < kMaxAxes; ++i) last_good_[i] = y_meas_[i];
  good_tick_ = k;

  const Row rw = table_row(k);
  law_axes<Elem, NF, ConstG>(J_, TypedRow<Elem>(G_base_ + rw.row * G_step_),
                             TypedRow<Elem>(r_base_ + rw.row * r_step_),
                             TypedRow<Elem>(r_base_ + rw.prev * r_step_),
                             TypedRow<Elem>(uff_base_ + rw.row * uff_step_), G_const_, F_const_,
                             Kv_const_, T_, y_, u_axis_, out_, uff_used_, r_used_);
  computed_ = closed_ = true;

  // The outputs' mask: all finite and inside u_max leaves nothing to limit or latch.
  bool inside = true;
  for (int c = 0; c < kMaxAxes; ++c) inside &= std::fabs(out_[c]) <= out_ok_[c];
  if (inside) {
    count_saturation(false, -1);
  } else {
    limit_and_check();
  }
  if (opt_.delay) {
    write_outputs(k, true);
  } else {
    for (int i = 0; i < kMaxAxes; ++i) {
      r_prev2_[i] = r_prev_[i];
      r_prev_[i] = r_used_[i];
    }
    computed_ = false;
    card_->write(out_);
  }
  next_ = k + 1;
}

void Controller::describe_fault(char* buf, std::size_t size) const {
  if (size == 0) return;
  if (st_.fault == Status::kOk) {
    std::snprintf(buf, size, "no fault");
    return;
  }
  char why[200];
  const double v = st_.fault_value, lim = st_.fault_limit;
  const int ch = st_.fault_channel;
  switch (st_.fault) {
    case Status::kFaultSensor:
      std::snprintf(why, sizeof why, "input channel %d = %.17g (limit |y| <= %g)", ch, v, lim);
      break;
    case Status::kFaultDropout:
      std::snprintf(why, sizeof why, "%.0f consecutive stale samples (limit %.0f)", v, lim);
      break;
    case Status::kFaultWatchdog:
      std::snprintf(why, sizeof why, "axis %d: y - y_opt = %.17g (limit %g)", ch, v, lim);
      break;
    case Status::kFaultSaturation:
      std::snprintf(why, sizeof why, "output channel %d at its limit for %g s (limit %g s)", ch, v, lim);
      break;
    case Status::kFaultEndOfTable:
      std::snprintf(why, sizeof why, "after %.0f rows, at_end = stop", v);
      break;
    case Status::kFaultOverrun:
      std::snprintf(why, sizeof why, "%.0f missed deadlines (limit %.0f)", v, lim);
      break;
    case Status::kFaultNonFiniteOutput:
      std::snprintf(why, sizeof why, "output channel %d = %g", ch, v);
      break;
    case Status::kFaultReferenceDry:
      std::snprintf(why, sizeof why, "%.0f samples received, the preview window needs %.0f", v, lim);
      break;
    default:
      std::snprintf(why, sizeof why, "code %d", static_cast<int>(st_.fault));
      break;
  }
  std::snprintf(buf, size, "fault at tick %lld (t = %.6f s): %s (%s); reaction: %s",
                static_cast<long long>(st_.fault_tick), st_.fault_t, status_message(st_.fault), why,
                reaction_name(st_.reaction));
}

}  // namespace lqtrack
