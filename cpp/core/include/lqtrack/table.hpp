// The table file (docs/table-format.md), as the controller sees it: a validated view over one
// caller-owned byte buffer (a read-only file mapping on the host, flash or RAM on a board),
// checked once at load time, then read through const accessors that never allocate or copy.
// Sections stay in their stored element type: a float32 table stays float32 in memory.
//
// Control law the tables encode, per axis j at tick k (x the controller's feedback vector:
// the full model state for state-feedback laws, the measured outputs for P laws):
//   u_k = G_k x_k + F r_k + Kv (r_k - r_{k-1}) / T + u_ff_k
// with G (m x nf, per sample or constant), F and Kv (m x p, constant), r (p) and u_ff (m)
// per sample. For kComputedTorque u is the task-space acceleration command of (34) and the
// joint torques follow from tau = M(q) J^-1(q) (u - Jdot qdot) - n(q, qdot) (paper §5).
#pragma once

#include <cstddef>
#include <cstdint>
#include <cstring>
#include <string_view>

#include "lqtrack/status.hpp"

namespace lqtrack {

enum class Law : std::uint8_t {
  kLqContinuous = 1,    // u = G x - P^-1 B^T h, (13), gains and h sampled from the continuous solution
  kLqDiscrete = 2,      // u_k = G_k x_k + u_ff_k, the discrete-time LQ tracker at the sample period
  kPFeedback = 3,       // per-joint P feedback on the measured output, with optional feedforward
                        // ((44), (46) and (41))
  kFixedFeedback = 4,   // P feedback (47) plus the sub-optimal h of the full model (§6)
  kComputedTorque = 5,  // task-space computed torque (§5) with u from (34)
  kPreview = 6,         // constant G, F, Kv; u_ff computed on line from the preview kernel and
                        // the next L reference samples (lqtrack/preview.hpp); nf = n or p
  kConstrained = 7,     // u_k = u*_k + G_k (x_k - x*_k) about the constrained optimum of the
                        // x_opt, u_opt sections (|u*| <= u_max); nf = n
  // With the steady-state Kalman filter of the est_* sections (card sampled at 1 / est_period):
  kLqEstimated = 8,     // u_k = G_k xhat_k + u_ff_k, full-state LQ on the estimate (nf = n)
  kPEstimated = 9,      // a P law (nf = p) on the measured output; the estimate feeds the
                        // watchdog and the log
  kUrdfTorque = 10,     // computed torque on a URDF arm (urdf_law.hpp): the urdf_model section
                        // is the arm, the model section the law's parameters (kUrdfLawParams)
};

// incompat_flags bit 3: the table carries an estimator (laws 8 and 9, sections 19-21).
constexpr std::uint32_t kIncompatEstimator = 1u << 3;
// Largest card-to-control rate ratio T / est_period.
constexpr int kMaxEstimatorSteps = 1000;

const char* law_name(Law law);

// Arm model carried by a kComputedTorque table (the controller's model of the arm), in this
// order: l1, l2, m1, m2, lc1, lc2, I1, I2, g.
constexpr int kArmModelParams = 9;

// The model section of a kUrdfTorque table: space (0 joint, 1 task), the task rows (three, -1
// past the axes), null_kp, null_kd, coulomb_velocity, then q_rest (one per joint): 7 + nv.
constexpr int kUrdfLawParams = 7;

// What the controller is configured for; a table that disagrees is refused.
// A field left at 0 is not checked.
struct TableExpect {
  int axes = 0;
  int feedback = 0;       // feedback vector length per axis
  int inputs = 0;
  int outputs = 0;
  double period = 0.0;    // s; compared to 1e-9 relative
  bool need_trajectory = false;  // the watchdog needs y_opt
};

// Most preview-kernel rows (samples of reference ahead) a kPreview table may carry.
constexpr std::int64_t kMaxPreview = std::int64_t{1} << 20;

// Largest table file the reader accepts; the host refuses anything larger before mapping it.
constexpr std::uint64_t kMaxTableBytes = std::uint64_t{1} << 32;

// Little-endian element loads through memcpy: no alignment requirement (a Python bytes buffer
// is only 8-byte aligned at best) and, on a big-endian board, the byte order of the file.
inline double load_le_f64(const std::uint8_t* p) {
  std::uint64_t bits;
#if defined(__BYTE_ORDER__) && __BYTE_ORDER__ == __ORDER_LITTLE_ENDIAN__
  std::memcpy(&bits, p, sizeof bits);
#else
  bits = 0;
  for (int i = 7; i >= 0; --i) bits = (bits << 8) | p[i];
#endif
  double v;
  std::memcpy(&v, &bits, sizeof v);
  return v;
}
inline float load_le_f32(const std::uint8_t* p) {
  std::uint32_t bits;
#if defined(__BYTE_ORDER__) && __BYTE_ORDER__ == __ORDER_LITTLE_ENDIAN__
  std::memcpy(&bits, p, sizeof bits);
#else
  bits = 0;
  for (int i = 3; i >= 0; --i) bits = (bits << 8) | p[i];
#endif
  float v;
  std::memcpy(&v, &bits, sizeof v);
  return v;
}

// Consecutive elements of one section in the file's element type, read as double (float32
// widens exactly). Indexing and offsetting work like a const double*, so the tick's loops
// read the stored values directly.
// A row of one stored element type, known at compile time: the control law's inner loops use
// it so that the float32/float64 choice is made once per tick, not once per value.
template <class Elem>
class TypedRow {
 public:
  explicit TypedRow(const std::uint8_t* bytes) : p_(bytes) {}
  double operator[](std::ptrdiff_t i) const {
    if constexpr (sizeof(Elem) == 4) {
      return static_cast<double>(load_le_f32(p_ + i * 4));
    } else {
      return load_le_f64(p_ + i * 8);
    }
  }
  TypedRow operator+(std::ptrdiff_t i) const {
    return TypedRow(p_ + i * static_cast<std::ptrdiff_t>(sizeof(Elem)));
  }

 private:
  const std::uint8_t* p_;
};

class TableRow {
 public:
  TableRow() = default;
  TableRow(const std::uint8_t* bytes, bool float32) : p_(bytes), f32_(float32) {}
  double operator[](std::ptrdiff_t i) const {
    return f32_ ? static_cast<double>(load_le_f32(p_ + i * 4)) : load_le_f64(p_ + i * 8);
  }
  TableRow operator+(std::ptrdiff_t i) const { return TableRow(p_ + i * (f32_ ? 4 : 8), f32_); }
  const std::uint8_t* bytes() const { return p_; }
  bool float32() const { return f32_; }
  // The same row as a TypedRow<float> or TypedRow<double>; Elem must match float32().
  template <class Elem>
  TypedRow<Elem> as() const {
    return TypedRow<Elem>(p_);
  }

 private:
  const std::uint8_t* p_ = nullptr;
  bool f32_ = false;
};

class Table {
 public:
  // Validates everything (size, magic, version, flags, CRC, dimensions, directory, sections,
  // finiteness, expectations) before keeping anything; on failure the table stays empty.
  // The view keeps pointers into data: the buffer must stay valid and unchanged while the
  // table (or a controller configured with it) is used. Nothing is copied or allocated.
  Status load_buffer(const std::uint8_t* data, std::size_t size, const TableExpect& expect,
                     Error& err);
  // The expectation checks alone (#19-#21 of docs/table-format.md), on a loaded table.
  Status check_expect(const TableExpect& expect, Error& err) const;

  bool loaded() const { return samples_ > 0; }
  Law law() const { return law_; }
  int axes() const { return axes_; }
  int states() const { return states_; }      // n: model states per axis (h, x_opt)
  int feedback() const { return feedback_; }  // nf: feedback vector per axis
  int inputs() const { return inputs_; }      // m
  int outputs() const { return outputs_; }    // p
  std::int64_t samples() const { return samples_; }
  double period() const { return period_; }
  double t0() const { return t0_; }
  bool per_sample_gains() const { return per_sample_gains_; }
  bool has_trajectory() const { return has_trajectory_; }  // y_opt present (the watchdog's)
  bool stored_as_float32() const { return float32_; }
  std::uint32_t crc() const { return crc_; }
  int version_major() const { return version_major_; }
  int version_minor() const { return version_minor_; }
  std::uint32_t compat_flags() const { return compat_flags_; }
  std::size_t size() const { return size_; }  // bytes of the file
  // The provenance JSON object (validated UTF-8, no NUL), not NUL-terminated.
  std::string_view provenance() const { return provenance_; }
  // The canonical description of the plant model the tables were computed for (section
  // plant_model, docs/table-format.md); empty when the file has none.
  std::string_view plant_model() const { return plant_model_; }

  // Row accessors: k in [0, samples()); rows are axis-major, row-major inside an axis.
  TableRow G(std::int64_t k) const;      // axes * m * nf (k ignored for constant gains)
  TableRow F() const;                    // axes * m * p
  TableRow Kv() const;                   // axes * m * p
  TableRow r(std::int64_t k) const;      // axes * p
  TableRow u_ff(std::int64_t k) const;   // axes * m
  TableRow h(std::int64_t k) const;      // axes * n
  TableRow x_opt(std::int64_t k) const;  // axes * n, only if has_trajectory()
  TableRow y_opt(std::int64_t k) const;  // axes * p, only if has_trajectory()
  TableRow u_opt(std::int64_t k) const;  // axes * m, only if has_trajectory()
  TableRow model() const;                // model_size() values, law-specific
  int model_size() const { return model_size_; }
  // The estimator (laws 8, 9): est_model (J, n + p, n + m) is per axis the sampled model
  // [[Phi, Gamma], [C, 0]] at est_period; est_gain (J, n, p) the filter gain L of
  // xhat = xbar + L (y - C xbar); est_period the card's sample period, T / est_period an integer.
  bool has_estimator() const { return off_[kEstModel] != 0; }
  TableRow est_model() const { return row(kEstModel, 0, 0); }
  TableRow est_gain() const { return row(kEstGain, 0, 0); }
  double est_period() const { return est_period_; }
  int est_steps() const { return est_steps_; }  // card samples per table row, T / est_period
  // kUrdfTorque: the exported arm model (docs/arms.md), always float64, urdf_values() of them.
  TableRow urdf_model() const { return TableRow(data_ + off_[kUrdfModel], false); }
  std::int64_t urdf_values() const { return urdf_values_; }
  // kPreview (format 1.2): kernel row i in [0, preview_rows()), axes * m * p values W_i with
  // u_ff_k = sum_i W_i r_{k+i}; the cut tolerance, the window the 1e-9 bound needs and the
  // decay ||(A_cl^T)^L|| at the cut, from the preview section.
  TableRow kernel(std::int64_t i) const;
  std::int64_t preview_rows() const { return preview_rows_; }
  double preview_tolerance() const { return preview_[0]; }
  std::int64_t preview_window_needed() const { return static_cast<std::int64_t>(preview_[1]); }
  double preview_decay() const { return preview_[2]; }
  // Compact tables (incompat bit 0, format 1.2): no h, the trajectory may be y_opt alone, and
  // the gains are the constant G before gain_segment_start() and the G_seg rows from there to
  // N - 1 (G(k) reads the right one). 0 rows: no segment.
  bool compact() const { return compact_; }
  std::int64_t gain_segment_rows() const { return seg_rows_; }
  std::int64_t gain_segment_start() const { return samples_ - seg_rows_; }
  // Whether a section (kUff, kH, ...) is in the file; all required ones are for laws 1-5.
  bool has_section(int section) const { return off_[section] != 0; }

  // Section ids of docs/table-format.md; the array sections are kG..kModel.
  enum Section : int {
    kG = 1, kF, kKv, kR, kUff, kH, kX, kY, kU, kModel, kProvenance, kPlantModel,
    kKernel = 13, kPreviewInfo = 14, kGSeg = 15, kEstModel = 19, kEstGain = 20,
    kEstPeriod = 21, kUrdfModel = 22, kNumSections
  };

 private:
  struct Header;
  struct Directory;
  // The three stages of the checks, in the documented order; load_buffer keeps the result
  // only when all pass.
  static Status parse_header(const std::uint8_t* data, std::size_t size, Header& h, Error& err);
  static Status parse_directory(const std::uint8_t* data, std::size_t size, const Header& h,
                                Directory& dir, Error& err);
  static Status check_sections(const std::uint8_t* data, const Header& h, const Directory& dir,
                               Error& err);
  static Status check_urdf(const std::uint8_t* data, const Header& h, const Directory& dir,
                           Error& err);
  static Status check_estimator(const std::uint8_t* data, const Header& h, const Directory& dir,
                                int& steps, double& Te, Error& err);
  TableRow row(int section, std::int64_t k, std::int64_t width) const {
    return TableRow(data_ + off_[section], float32_) + static_cast<std::ptrdiff_t>(k * width);
  }

  Law law_ = Law::kPFeedback;
  int axes_ = 0, states_ = 0, feedback_ = 0, inputs_ = 0, outputs_ = 0, model_size_ = 0;
  std::int64_t samples_ = 0;
  double period_ = 0.0, t0_ = 0.0, est_period_ = 0.0;
  int est_steps_ = 0;
  bool per_sample_gains_ = false, has_trajectory_ = false, float32_ = false, compact_ = false;
  std::int64_t seg_rows_ = 0;
  std::uint32_t crc_ = 0, compat_flags_ = 0;
  int version_major_ = 0, version_minor_ = 0;
  std::size_t size_ = 0;
  std::int64_t preview_rows_ = 0;
  std::int64_t urdf_values_ = 0;
  double preview_[3] = {0.0, 0.0, 0.0};
  std::string_view provenance_, plant_model_;
  // The caller's buffer and each section's byte offset in it (0 when absent).
  const std::uint8_t* data_ = nullptr;
  std::size_t off_[kNumSections] = {};
};

}  // namespace lqtrack
