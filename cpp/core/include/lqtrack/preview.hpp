// Preview mode (law kPreview, docs/method.md "Preview mode"): the controller computes the
// feedforward on line, u_ff_k = sum_{i<L} W_i r_{k+i}, from the table's kernel W and a window of
// the next L reference samples. The samples come from the table's r section or from a
// ReferenceStream that the host fills between ticks (a file read ahead, or stdin).
#pragma once

#include <cstdint>

#include "lqtrack/status.hpp"

namespace lqtrack {

// A ring of reference samples over caller-owned storage: the host pushes samples (and the end
// of the program) outside the tick; the controller reads samples k-1 .. k+L-1 at tick k and
// then releases the ones before k. Nothing allocates; O(L) memory.
class ReferenceStream {
 public:
  // storage holds capacity * width doubles; width = axes * outputs; capacity >= L + 1.
  Status init(double* storage, std::int64_t capacity, int width, Error& err);

  int width() const { return width_; }
  std::int64_t capacity() const { return capacity_; }
  std::int64_t begin() const { return begin_; }  // oldest sample kept
  std::int64_t end() const { return end_; }      // one past the newest sample
  bool full() const { return end_ - begin_ == capacity_; }
  bool closed() const { return closed_; }        // the program's last sample has come
  bool failed() const { return failed_; }        // the stream broke (bad line, no end line)

  // Host side, between ticks.
  bool push(const double* sample);  // false when full (nothing copied)
  void close() { closed_ = true; }
  void fail() { failed_ = true; }

  // Controller side. Sample s (begin() <= s): the pushed one, or the last one held once the
  // program has ended (s >= end() and closed()). available(s) says whether at(s) is defined.
  bool available(std::int64_t s) const { return s < end_ || (closed_ && end_ > 0); }
  const double* at(std::int64_t s) const {
    const std::int64_t i = s < end_ ? s : end_ - 1;
    return data_ + (i % capacity_) * width_;
  }
  void release_before(std::int64_t s) {
    if (s > begin_) begin_ = s < end_ ? s : end_;
  }

 private:
  double* data_ = nullptr;
  std::int64_t capacity_ = 0, begin_ = 0, end_ = 0;
  int width_ = 0;
  bool closed_ = false, failed_ = false;
};

}  // namespace lqtrack
