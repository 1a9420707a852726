// Preview mode: the reference ring, and the controller's on-line feedforward (law kPreview).
#include "lqtrack/preview.hpp"

#include "lqtrack/controller.hpp"

namespace lqtrack {

Status ReferenceStream::init(double* storage, std::int64_t capacity, int width, Error& err) {
  *this = ReferenceStream();
  if (storage == nullptr || capacity < 2 || width < 1 || width > kMaxAxes * kMaxOutputs) {
    return err.set(Status::kUsage, "reference stream: capacity %lld samples of %d values, expected >= 2 of 1..%d",
                   static_cast<long long>(capacity), width, kMaxAxes * kMaxOutputs);
  }
  data_ = storage;
  capacity_ = capacity;
  width_ = width;
  return Status::kOk;
}

bool ReferenceStream::push(const double* sample) {
  if (full() || closed_) return false;
  double* dst = data_ + (end_ % capacity_) * width_;
  for (int i = 0; i < width_; ++i) dst[i] = sample[i];
  ++end_;
  return true;
}

Status Controller::attach_reference(ReferenceStream* stream, Error& err) {
  if (table_ != nullptr) {  // configure() chose the tick from the stream it saw
    return err.set(Status::kUsage, "controller: attach_reference after configure (attach first)");
  }
  if (stream != nullptr && stream->end() < 1) {
    return err.set(Status::kUsage, "controller: the reference stream has no sample yet");
  }
  stream_ = stream;
  return Status::kOk;
}

std::int64_t Controller::preview_index(std::int64_t s) const {
  if (s < N_) return s;
  return opt_.at_end == AtEnd::kRepeat ? s % N_ : N_ - 1;
}

// The row of tick k when the reference is streamed: the sample index itself, held at the last
// sample once the program has ended; a window the stream cannot fill is the dry fault (stop,
// braking from the last reference velocity). A broken stream (a bad line, no end line) gets no
// more samples: the ones it gave are used, and it runs dry where they end.
Controller::Row Controller::stream_row(std::int64_t k) {
  st_.beyond_table = false;
  const ReferenceStream& s = *stream_;
  const std::int64_t last = k + table_->preview_rows() - 1;
  if (!s.available(last)) {
    latch(Status::kFaultReferenceDry, Reaction::kStop, -1, static_cast<double>(s.end()),
          static_cast<double>(last + 1));
    return Row{k, k > 0 ? k - 1 : 0};
  }
  if (s.closed() && k >= s.end()) {
    st_.beyond_table = true;
    if (opt_.at_end == AtEnd::kStop) {
      latch(Status::kFaultEndOfTable, Reaction::kStop, -1, static_cast<double>(s.end()), 0.0);
    }
    return Row{s.end() - 1, s.end() - 1};
  }
  return Row{k, k > 0 ? k - 1 : 0};
}

// u = G x + F r + Kv (r_k - r_{k-1}) / T + sum_i W_i r_{k+i}: the law of laws 1-4 with the
// feedforward from the kernel and the window of reference ahead. ref(s) points at sample s;
// the pointer is valid until the next call.
template <class Elem, class Ref>
void Controller::law_preview_as(const Row& rw, const Ref& ref) {
  const Table& tb = *table_;
  const auto G = tb.G(0).as<Elem>();
  const auto F = tb.F().as<Elem>();
  const auto Kv = tb.Kv().as<Elem>();
  const std::int64_t L = tb.preview_rows();
  const int w = J_ * p_, mp = m_ * p_;
  double r[kMaxAxes * kMaxOutputs], rp[kMaxAxes * kMaxOutputs];
  const double* src = ref(rw.prev);
  for (int c = 0; c < w; ++c) rp[c] = src[c];
  src = ref(rw.row);
  for (int c = 0; c < w; ++c) r[c] = src[c];
  double uff[kMaxAxes * kMaxInputs] = {};
  for (std::int64_t i = 0; i < L; ++i) {
    const auto W = tb.kernel(i).as<Elem>();
    const double* ri = i == 0 ? r : ref(rw.row + i);
    for (int j = 0; j < J_; ++j) {
      for (int a = 0; a < m_; ++a) {
        double s = 0.0;
        for (int c = 0; c < p_; ++c) s += W[j * mp + a * p_ + c] * ri[j * p_ + c];
        uff[j * m_ + a] += s;
      }
    }
  }
  for (int j = 0; j < J_; ++j) {
    const auto Gj = G + j * m_ * nf_;
    const auto Fj = F + j * m_ * p_;
    const auto Kj = Kv + j * m_ * p_;
    for (int a = 0; a < m_; ++a) {
      double s = uff[j * m_ + a];
      for (int c = 0; c < nf_; ++c) s += Gj[a * nf_ + c] * x_[j](c);
      for (int i = 0; i < p_; ++i) {
        s += Fj[a * p_ + i] * r[j * p_ + i] + Kj[a * p_ + i] * ((r[j * p_ + i] - rp[j * p_ + i]) / T_);
      }
      u_axis_[j * m_ + a] = s;
      uff_used_[j * m_ + a] = uff[j * m_ + a];
    }
  }
  for (int i = 0; i < w; ++i) r_used_[i] = r[i];
  computed_ = closed_ = true;
}

void Controller::law_preview(const Row& rw) {
  const bool f32 = table_->stored_as_float32();
  if (stream_ != nullptr) {
    // past the program's end ReferenceStream::at holds the last sample
    const ReferenceStream& s = *stream_;
    const auto ref = [&s](std::int64_t i) { return s.at(i); };
    if (f32) {
      law_preview_as<float>(rw, ref);
    } else {
      law_preview_as<double>(rw, ref);
    }
    return;
  }
  // the table's r, in its stored type, widened into a scratch sample (hold or wrap at the end)
  const Table& tb = *table_;
  const int w = J_ * p_;
  double* buf = ref_scratch_;
  const auto ref = [this, &tb, w, buf](std::int64_t i) {
    const TableRow r = tb.r(preview_index(i));
    for (int c = 0; c < w; ++c) buf[c] = r[c];
    return static_cast<const double*>(buf);
  };
  if (f32) {
    law_preview_as<float>(rw, ref);
  } else {
    law_preview_as<double>(rw, ref);
  }
}

}  // namespace lqtrack
