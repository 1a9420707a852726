// The 100 Hz tracking controller: configured once from a loaded Table and the options, then one
// tick() per period. Per axis j at tick k (docs/table-format.md; x the feedback vector):
//   u_k = G_k x_k + F r_k + Kv (r_k - r_{k-1}) / T + u_ff_k,  r_{-1} := r_0
// the Kv term being the 1988 controller's reference velocity by finite difference (46). For
// computed torque u is the task-space acceleration command of (34) and the joint torques are
//   tau = M(q) J^-1(q) (u - Jdot(q) qdot) - n(q, qdot)  (paper §5)
// with the table's arm model; for kUrdfTorque tau = M(q) a + b(q, qdot) + f(qdot) with a from u
// in joint or task space (urdf_law.hpp) and the table's urdf_model. Everything is sized in configure(); tick() never allocates,
// throws or does I/O. Faults and their reactions: docs/faults.md.
#pragma once

#include <cstddef>
#include <cstdint>

#include "lqtrack/arm_model.hpp"
#include "lqtrack/controller_options.hpp"
#include "lqtrack/estimator.hpp"
#include "lqtrack/io.hpp"
#include "lqtrack/preview.hpp"
#include "lqtrack/status.hpp"
#include "lqtrack/table.hpp"
#include "lqtrack/types.hpp"
#include "lqtrack/urdf_law.hpp"
#include "lqtrack/urdf_model.hpp"

namespace lqtrack {

struct ControllerStatus {
  std::int64_t tick = -1;     // index k of the last tick (-1 before the first)
  double t = 0.0;             // its time, t0 + k T
  bool fresh = true;          // the last tick's sample was fresh
  bool saturated = false;     // an output was limited at the last tick
  bool beyond_table = false;  // the last tick ran past the last row (at_end hold or stop)
  int stale_run = 0;          // consecutive stale samples so far
  std::int64_t stale_total = 0;
  std::int64_t saturated_run = 0;       // consecutive limited ticks so far
  std::int64_t zeroed_outputs = 0;      // safe-state ticks whose output had to be forced to 0

  // The first fault, latched: the controller stays in `reaction` from then on.
  Status fault = Status::kOk;
  Reaction reaction = Reaction::kNone;
  std::int64_t fault_tick = -1;
  double fault_t = 0.0;
  int fault_channel = -1;    // input/output channel or axis concerned, -1 if none
  double fault_value = 0.0;  // the measurement, tracking error, duration or count
  double fault_limit = 0.0;  // the limit it broke
};

class Controller {
 public:
  // The table and the card must outlive the controller. Checks the table's dimensions against
  // the options and the card (a mismatch is a kTableExpectMismatch naming both).
  Status configure(const ControllerOptions& opt, const Table& table, IoCard& card, Error& err);

  // Preview tables only: take the reference from `stream` (filled by the caller between ticks,
  // holding at least sample 0) instead of the table's r; call before configure() (after it,
  // kUsage). nullptr: the table's r. The stream must outlive the controller.
  Status attach_reference(ReferenceStream* stream, Error& err);

  // One control period: read the card, form x, compute, limit, check, write.
  void tick();
  // A deadline missed outside the tick (--realtime): latched as the overrun fault at the
  // start of the next tick (the first in the safe state), or by latch_pending_overrun() when
  // the run ends first (then at the tick that overran).
  void report_overrun(std::int64_t missed);
  void latch_pending_overrun();
  // Laws 8 and 9: one card sample between control ticks (est_steps - 1 of them per tick):
  // read the card, check the sample, correct the estimate, predict over the held output. A
  // sensor fault is latched here and acted on at the next tick.
  void sub_sample();

  const ControllerStatus& status() const { return st_; }
  bool faulted() const { return st_.fault != Status::kOk; }
  // "fault at tick K (t = ... s): <reason>; reaction: <name>" (call outside the tick).
  void describe_fault(char* buf, std::size_t size) const;

  int axes() const { return J_; }
  int outputs_per_axis() const { return p_; }
  int inputs_per_axis() const { return m_; }
  int output_channels() const { return nout_; }
  bool computed_torque() const { return arm_; }
  bool urdf_torque() const { return urdf_; }
  const UrdfLaw& urdf_law() const { return urdf_law_; }  // law 10: joint or task space, rows
  double period() const { return T_; }
  double t0() const { return t0_; }
  std::int64_t samples() const { return N_; }

  // Values of the last tick, axis-major (for the log).
  const double* reference() const { return r_used_; }      // J*p: the reference used
  const double* measured() const { return y_meas_; }       // J*p: y = D x
  const double* control() const { return u_axis_; }        // J*m: per-axis u (task space: CT)
  const double* feedforward() const { return uff_used_; }  // J*m: u_ff used (0 in a safe state)
  const double* outputs() const { return out_; }           // output channels, limited
  const double* joints() const { return q_; }              // CT: measured q1, q2
  // Laws 8, 9: the estimator, its corrected estimate of the last sample (J*n) and C xhat (J*p).
  bool has_estimator() const { return est_on_; }
  const Estimator& estimator() const { return est_; }
  const double* estimate() const { return est_.state(); }
  int card_steps() const { return est_on_ ? est_.steps() : 1; }  // card samples per tick

 private:
  using XVec = VecN<kMaxFeedback>;

  // The row of one tick: `row` for G, r, u_ff, y_opt; `prev` for the Kv term's r_{k-1}.
  struct Row {
    std::int64_t row, prev;
  };

  // The general tick in three parts: tick k's time and a pending overrun (begin_tick); the
  // card's sample checked and the feedback formed (sample_and_check); from the table row on.
  std::int64_t begin_tick();
  void finish_tick(std::int64_t k, bool meas_ok);
  // The tick of one-input, one-output axes with NF feedback values (the P laws, full-state
  // LQ), over kMaxAxes padded lanes; chosen in configure() (choose_law_kernel). It runs the
  // normal tick alone and hands anything else (a stale or bad sample, a fault, the end of the
  // table, an output at or past its limit) to the general steps at the point it is found.
  template <class Elem, int NF, bool ConstG>
  void tick_lanes();
  void latch(Status s, Reaction r, int channel, double value, double limit);
  // The safe state's target where the axis is: the last valid fresh measurement when it is at
  // most one tick old, else the first one to come (the outputs stay 0 until then).
  void target_from_position();

  // The steps of one tick, in order.
  bool sample_and_check(bool fresh);     // the card's sample: dropout and sensor checks
  void form_feedback();
  bool measurement_ok(int& bad) const;
  Row table_row(std::int64_t k);         // row index, end of table / repeat / stop
  void watchdog(std::int64_t row, bool meas_ok);
  void law(const Row& row);              // u = G x + F r + Kv dr/T + u_ff (per axis)
  template <class Elem>
  void law_as(const Row& row);           // law() over the table's stored element type
  template <class Elem>
  void law_constrained(const Row& row);  // law 7: u*_k + G_k (x_k - x*_k)
  // Preview mode (preview.cpp): the row of a streamed tick, the table sample of window index
  // s (held or wrapped at the end), and the law with the on-line feedforward.
  Row stream_row(std::int64_t k);
  std::int64_t preview_index(std::int64_t s) const;
  void law_preview(const Row& row);
  template <class Elem, class Ref>
  void law_preview_as(const Row& row, const Ref& ref);
  // law() for one element type and per-axis shape known at compile time, with constant gains
  // held as double (ConstG) or read per row; chosen once in configure() (choose_law_kernel).
  template <class Elem, int NF, int M, int P, bool ConstG>
  void law_fixed(const Row& row);
  void choose_law_kernel(const Table& table);
  bool safe_state(bool meas_ok);         // zero / hold / stop; true if the outputs are forced to 0
  void output_channels_from_law(bool force_zero);  // per-axis u, or computed torque
  void limit_and_check();                // finiteness, u_max, saturation check
  void count_saturation(bool saturated, int channel);  // the run at the limit and its fault
  void write_outputs(std::int64_t k, bool normal);  // commit the history; write (or delay)
  void estimator_sample(bool usable);    // correct with the card's sample (laws 8, 9)
  void estimator_written(const double* u);  // predict over what the card was given

  const Table* table_ = nullptr;
  IoCard* card_ = nullptr;
  ReferenceStream* stream_ = nullptr;  // preview: the streamed reference, else the table's r
  bool preview_ = false;
  double ref_scratch_[kMaxAxes * kMaxOutputs] = {};
  // The law's kernel for this table (law_as or a law_fixed), set in configure().
  void (Controller::*law_fn_)(const Row&) = nullptr;
  // The whole tick when a tick_lanes suits the table and options, else nullptr (set in configure()).
  void (Controller::*tick_fn_)() = nullptr;
  // The sections the law reads each tick, as first row and row stride in bytes (the table's
  // rows are contiguous, docs/table-format.md; configure checks the accessors agree), and the
  // constant gains widened once to double (exact for float32).
  const std::uint8_t* G_base_ = nullptr;
  const std::uint8_t* r_base_ = nullptr;
  const std::uint8_t* uff_base_ = nullptr;
  std::ptrdiff_t G_step_ = 0, r_step_ = 0, uff_step_ = 0;
  double G_const_[kMaxAxes * kMaxInputs * kMaxFeedback] = {};
  double F_const_[kMaxAxes * kMaxInputs * kMaxOutputs] = {};
  double Kv_const_[kMaxAxes * kMaxInputs * kMaxOutputs] = {};
  // Sensor limits clipped to the largest double, so one compare |y| <= limit also refuses a
  // non-finite y.
  double sensor_ok_[kMaxChannels] = {};
  // The same for the output limits: |u| <= out_ok_ is a finite output inside u_max (0 past the
  // last channel, whose outputs stay 0).
  double out_ok_[kMaxChannels] = {};
  ArmTerms terms_{};  // the model's constant products (computed torque)
  ArmTrig trig_{};    // sin/cos of this tick's q, formed once in form_feedback()
  ControllerOptions opt_;
  ArmParams model_;
  bool arm_ = false;
  // kUrdfTorque: the arm and law from the table (configure), this tick's pose (form_feedback).
  bool urdf_ = false;
  UrdfModel urdf_model_;
  UrdfLaw urdf_law_;
  UrdfPose urdf_pose_;
  int J_ = 0, nf_ = 0, m_ = 0, p_ = 0, nin_ = 0, nout_ = 0;
  std::int64_t N_ = 0;
  double T_ = 0.0, t0_ = 0.0;
  std::int64_t next_ = 0;  // index of the next tick
  std::int64_t cycle_row_ = 0;  // next_ mod N
  bool computed_ = false;  // this tick's normal control has been computed (for latch)
  bool closed_ = false;    // a normal tick has run: the reference has a value and a velocity
  bool target_pending_ = false;  // hold / stop waits for a valid fresh sample to hold
  std::int64_t good_tick_ = -1;  // tick of the last valid fresh measurement (-1: none yet)
  std::int64_t overrun_pending_ = 0;
  ControllerStatus st_;

  // Output map D (p x nf) and its pseudo-inverse (nf x p), the same for every axis.
  MatN<kMaxOutputs, kMaxFeedback> D_;
  MatN<kMaxFeedback, kMaxOutputs> Dpinv_;
  bool identity_map_ = false;  // D = I: the measured outputs are the feedback vector

  double y_[kMaxChannels] = {};        // card samples
  XVec x_[kMaxAxes];                   // feedback vectors
  double y_meas_[kMaxAxes * kMaxOutputs] = {};
  double last_good_[kMaxAxes * kMaxOutputs] = {};  // outputs of the sample at good_tick_
  double r_used_[kMaxAxes * kMaxOutputs] = {};
  double r_prev_[kMaxAxes * kMaxOutputs] = {};  // reference used at the previous tick
  double r_prev2_[kMaxAxes * kMaxOutputs] = {};  // and the one before (stop velocity)
  double hold_[kMaxAxes * kMaxOutputs] = {};    // hold target / stop profile position
  double stop_vel_[kMaxAxes * kMaxOutputs] = {};
  double u_axis_[kMaxAxes * kMaxInputs] = {};
  double uff_used_[kMaxAxes * kMaxInputs] = {};
  double out_[kMaxChannels] = {};
  double pending_[kMaxChannels] = {};  // delay: computed last tick, written this tick
  double q_[2] = {0.0, 0.0}, qd_[2] = {0.0, 0.0};

  // Laws 8, 9: the filter, and what the D/A holds (the estimator's u between ticks).
  Estimator est_;
  bool est_on_ = false;        // the table has an estimator
  bool est_feedback_ = false;  // law 8: x is the estimate, the card measures only the outputs
  double est_u_[kMaxChannels] = {};
};

}  // namespace lqtrack
