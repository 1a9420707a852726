// The table file (docs/table-format.md), as the controller sees it: validated once at
// load time, then read through const accessors that never allocate.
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
#include <vector>

#include "lqtrack/status.hpp"

namespace lqtrack {

enum class Law : std::uint8_t {
  kLqContinuous = 1,    // u = G x - P^-1 B^T h, (13), gains and h sampled from the continuous solution
  kLqDiscrete = 2,      // u_k = G_k x_k + u_ff_k, the discrete-time LQ tracker at the sample period
  kPFeedback = 3,       // per-joint P feedback on the measured output, with optional feedforward
                        // ((44), (46) and (41))
  kFixedFeedback = 4,   // P feedback (47) plus the sub-optimal h of the full model (§6)
  kComputedTorque = 5,  // task-space computed torque (§5) with u from (34)
};

const char* law_name(Law law);

// Arm model carried by a kComputedTorque table (the controller's model of the arm), in this
// order: l1, l2, m1, m2, lc1, lc2, I1, I2, g.
constexpr int kArmModelParams = 9;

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

// Largest table file the reader accepts; anything larger is refused before allocating.
constexpr std::uint64_t kMaxTableBytes = std::uint64_t{1} << 32;

class Table {
 public:
  // Validates everything (size, magic, version, flags, dimensions, expectations, CRC,
  // finiteness) before keeping anything; on failure the table stays empty.
  Status load_file(const char* path, const TableExpect& expect, Error& err);
  Status load_buffer(const std::uint8_t* data, std::size_t size, const TableExpect& expect,
                     Error& err);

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
  bool has_trajectory() const { return has_trajectory_; }
  bool stored_as_float32() const { return float32_; }
  std::uint32_t crc() const { return crc_; }
  const char* provenance() const { return provenance_.data(); }  // JSON, NUL-terminated
  // The canonical description of the plant model the tables were computed for (section
  // plant_model, docs/table-format.md), NUL-terminated; "" when the file has none.
  const char* plant_model() const { return plant_model_.data(); }

  // Row accessors: k in [0, samples()); rows are axis-major, row-major inside an axis.
  const double* G(std::int64_t k) const;      // axes * m * nf (k ignored for constant gains)
  const double* F() const;                    // axes * m * p
  const double* Kv() const;                   // axes * m * p
  const double* r(std::int64_t k) const;      // axes * p
  const double* u_ff(std::int64_t k) const;   // axes * m
  const double* h(std::int64_t k) const;      // axes * n
  const double* x_opt(std::int64_t k) const;  // axes * n, only if has_trajectory()
  const double* y_opt(std::int64_t k) const;  // axes * p, only if has_trajectory()
  const double* u_opt(std::int64_t k) const;  // axes * m, only if has_trajectory()
  const double* model() const;                // model_size() values, law-specific
  int model_size() const { return model_size_; }

 private:
  // All checks, on a fresh Table; load_buffer keeps the result only on success.
  Status parse(const std::uint8_t* data, std::size_t size, const TableExpect& expect, Error& err);

  Law law_ = Law::kPFeedback;
  int axes_ = 0, states_ = 0, feedback_ = 0, inputs_ = 0, outputs_ = 0, model_size_ = 0;
  std::int64_t samples_ = 0;
  double period_ = 0.0, t0_ = 0.0;
  bool per_sample_gains_ = false, has_trajectory_ = false, float32_ = false;
  std::uint32_t crc_ = 0;
  std::vector<char> provenance_ = std::vector<char>(1, '\0');
  std::vector<char> plant_model_ = std::vector<char>(1, '\0');
  // All sections converted to double once at load; offsets index into data_.
  std::vector<double> data_;
  std::size_t off_G_ = 0, off_F_ = 0, off_Kv_ = 0, off_r_ = 0, off_uff_ = 0, off_h_ = 0,
              off_x_ = 0, off_y_ = 0, off_u_ = 0, off_model_ = 0;
};

}  // namespace lqtrack
