// The per-tick run log (docs/runtime-config.md): header `tick,t,fault_code,reaction`, then per axis j
// `r{j},y{j},ytrue{j},u{j},uff{j}` (with p or m > 1: `r{j}.{i}` ...), and for the arm per joint i
// `q{i},tau{i}`. The HIL loop fills one row of doubles after each tick; sinks store it. The CSV
// sink formats the row after the tick into a buffer it flushes now and then (never inside the
// control tick) and writes the file atomically: a temp file `.NAME.lqtrack-tmp.PID.N` beside
// the target, renamed at commit. A run cut short ends with the line `# truncated: REASON`.
#pragma once

#include <cstdint>
#include <cstdio>
#include <string>
#include <vector>

#include "lqtrack/status.hpp"
#include "lqtrack/types.hpp"

namespace lqtrack {

constexpr int kMaxLogColumns =
    4 + kMaxAxes * (3 * kMaxOutputs + 2 * kMaxInputs) + 4 + 2 * kMaxAxes * kMaxStates;

class LogLayout {
 public:
  void init(int axes, int p, int m, bool arm);
  // Laws 8, 9: after init, per axis j and state c the columns `xhat{j}.{c}` (the estimate at
  // the control tick's sample) and `xtrue{j}.{c}` (the emulated plant's state then).
  void add_estimate(int states);
  int states() const { return n_; }
  int xhat(int axis, int c) const { return est_first_ + 2 * axis * n_ + c; }
  int xtrue(int axis, int c) const { return est_first_ + 2 * axis * n_ + n_ + c; }
  int columns() const { return static_cast<int>(names_.size()); }
  const std::string& name(int c) const { return names_[static_cast<std::size_t>(c)]; }
  bool integer_column(int c) const { return c == 0 || c == 2 || c == 3; }
  // Column indices.
  int r(int axis, int i) const { return 4 + axis * per_axis_ + i; }
  int y(int axis, int i) const { return 4 + axis * per_axis_ + p_ + i; }
  int ytrue(int axis, int i) const { return 4 + axis * per_axis_ + 2 * p_ + i; }
  int u(int axis, int i) const { return 4 + axis * per_axis_ + 3 * p_ + i; }
  int uff(int axis, int i) const { return 4 + axis * per_axis_ + 3 * p_ + m_ + i; }
  int q(int joint) const { return 4 + axes_ * per_axis_ + 2 * joint; }
  int tau(int joint) const { return q(joint) + 1; }
  int axes() const { return axes_; }
  int p() const { return p_; }
  int m() const { return m_; }
  bool arm() const { return arm_; }

 private:
  std::vector<std::string> names_;
  int axes_ = 0, p_ = 1, m_ = 1, per_axis_ = 0, n_ = 0, est_first_ = 0;
  bool arm_ = false;
};

// Receives one row per tick (layout.columns() doubles). Must not allocate in append().
class LogSink {
 public:
  virtual ~LogSink() = default;
  // False once a write has failed: the run stops at once and describe_error() says why.
  virtual bool append(const double* row) = 0;
  virtual void describe_error(char* buf, std::size_t size) const;
};

// Marks the temp files of CsvLog; the part after it is the writer's pid.
constexpr const char* kTempTag = ".lqtrack-tmp.";

// One double -> text exactly as printf("%.17g"); returns the length. buf needs 32 bytes.
int format_g17(char* buf, double v);

class CsvLog : public LogSink {
 public:
  CsvLog() = default;
  CsvLog(const CsvLog&) = delete;
  CsvLog& operator=(const CsvLog&) = delete;
  ~CsvLog() override { abandon(); }

  // Creates a temp file beside `path` and writes the header. Refused (nothing created): a path
  // that is a directory or not a regular file, a missing or unwritable directory. First removes
  // the temp files of earlier writers of the same path that are no longer alive (SIGKILL).
  // `preamble`: optional "# ..." lines written before the header.
  Status open(const char* path, const LogLayout& layout, Error& err, const char* preamble = nullptr);
  bool append(const double* row) override;
  void describe_error(char* buf, std::size_t size) const override;
  // Ends the rows with the line `# truncated: <reason>` (a run cut short by a signal).
  void mark_truncated(const char* reason);
  // Flushes, closes and renames the temp file onto the path; on a write error the temp file is
  // removed and nothing is left under the path.
  Status commit(Error& err);
  const std::string& temp_path() const { return temp_; }
  // Closes and removes the temp file (a refused or failed run leaves nothing).
  void abandon();
  bool is_open() const { return file_ != nullptr; }

 private:
  void flush();
  std::FILE* file_ = nullptr;
  std::string path_, temp_;
  int columns_ = 0;
  bool integer_[kMaxLogColumns] = {};
  std::vector<char> buf_;
  std::size_t used_ = 0;
  bool write_failed_ = false;
  int write_errno_ = 0;
};

// Keeps every row in memory, column by column (for the Python bindings: the columns become
// numpy arrays without a copy). Capacity is taken at construction.
class MemoryLog : public LogSink {
 public:
  MemoryLog(const LogLayout& layout, std::int64_t capacity);
  bool append(const double* row) override;
  std::int64_t rows() const { return rows_; }
  std::vector<double>& column(int c) { return cols_[static_cast<std::size_t>(c)]; }

 private:
  std::vector<std::vector<double>> cols_;
  std::int64_t rows_ = 0, capacity_ = 0;
};

// Sends each row to two sinks.
class TeeLog : public LogSink {
 public:
  TeeLog(LogSink* a, LogSink* b) : a_(a), b_(b) {}
  bool append(const double* row) override {
    if (a_ && !a_->append(row)) {
      failed_ = a_;
      return false;
    }
    if (b_ && !b_->append(row)) {
      failed_ = b_;
      return false;
    }
    return true;
  }
  void describe_error(char* buf, std::size_t size) const override {
    if (failed_) failed_->describe_error(buf, size);
    else LogSink::describe_error(buf, size);
  }

 private:
  LogSink* a_;
  LogSink* b_;
  const LogSink* failed_ = nullptr;
};

}  // namespace lqtrack
