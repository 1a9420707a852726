#include "lqtrack/hil.hpp"

#include <pthread.h>
#include <signal.h>
#include <time.h>

#include <algorithm>
#include <atomic>
#include <cerrno>
#include <chrono>
#include <cmath>
#include <cstring>
#include <thread>

namespace lqtrack {

namespace {

constexpr std::int64_t kJitterBins = 100000;  // 1 us each: up to 100 ms, the rest in the last
constexpr std::int64_t kMaxTicks = std::int64_t{1} << 40;

std::int64_t to_ns(const timespec& t) {
  return static_cast<std::int64_t>(t.tv_sec) * 1000000000LL + t.tv_nsec;
}
timespec from_ns(std::int64_t ns) {
  timespec t;
  t.tv_sec = static_cast<time_t>(ns / 1000000000LL);
  t.tv_nsec = static_cast<long>(ns % 1000000000LL);
  return t;
}
std::int64_t now_ns() {
  timespec t;
  clock_gettime(CLOCK_MONOTONIC, &t);
  return to_ns(t);
}

// Per-interval tracking statistics of e = r - ytrue, printed as one JSON line.
struct Stats {
  std::int64_t ticks = 0;
  double t_first = 0.0, t_last = 0.0;
  double sum_sq[kMaxAxes * kMaxOutputs] = {};
  double max_e[kMaxAxes * kMaxOutputs] = {};
  double max_u[kMaxAxes * kMaxInputs] = {};

  void add(const LogLayout& L, const double* row) {
    if (ticks == 0) t_first = row[1];
    t_last = row[1];
    ++ticks;
    for (int j = 0; j < L.axes(); ++j) {
      for (int i = 0; i < L.p(); ++i) {
        const double e = row[L.r(j, i)] - row[L.ytrue(j, i)];
        const int n = j * L.p() + i;
        sum_sq[n] += e * e;
        max_e[n] = std::max(max_e[n], std::fabs(e));
      }
      for (int i = 0; i < L.m(); ++i) {
        const int n = j * L.m() + i;
        max_u[n] = std::max(max_u[n], std::fabs(row[L.u(j, i)]));
      }
    }
  }

  // False when the line could not be written (full disk, closed pipe: errno says which).
  bool print(const LogLayout& L, std::FILE* out) {
    if (ticks == 0) return true;
    char num[32];
    std::fprintf(out, "{\"t_start\": %s", (format_g17(num, t_first), num));
    std::fprintf(out, ", \"t_end\": %s, \"ticks\": %lld", (format_g17(num, t_last), num),
                 static_cast<long long>(ticks));
    const int ne = L.axes() * L.p(), nu = L.axes() * L.m();
    auto list = [&](const char* key, const double* v, int n, bool rms) {
      std::fprintf(out, ", \"%s\": [", key);
      for (int i = 0; i < n; ++i) {
        const double x = rms ? std::sqrt(v[i] / static_cast<double>(ticks)) : v[i];
        format_g17(num, x);
        std::fprintf(out, "%s%s", i ? ", " : "", std::isfinite(x) ? num : "null");
      }
      std::fputc(']', out);
    };
    list("rms_error", sum_sq, ne, true);
    list("max_error", max_e, ne, false);
    list("max_abs_u", max_u, nu, false);
    std::fputs("}\n", out);
    errno = 0;
    const bool ok = std::fflush(out) == 0 && std::ferror(out) == 0;
    *this = Stats();
    return ok;
  }
};

// What becomes of each row after its tick: the log and the statistics lines. Inline in batch
// mode, on the writer thread with --realtime. The first failed write stops it for good.
class RowOutput {
 public:
  RowOutput(const LogLayout& L, LogSink* sink, std::int64_t stats_every, std::FILE* out)
      : L_(L), sink_(sink), every_(stats_every), out_(out) {}

  bool take(const double* row) {
    if (sink_ != nullptr && !sink_->append(row)) {
      sink_->describe_error(error_, sizeof error_);
      return false;
    }
    if (every_ > 0) {
      stats_.add(L_, row);
      if (stats_.ticks >= every_) return print();
    }
    return true;
  }
  // The last, partial statistics interval.
  bool finish() { return every_ == 0 || print(); }
  const char* error() const { return error_; }

 private:
  bool print() {
    if (stats_.print(L_, out_)) return true;
    const int e = errno ? errno : EIO;
    std::snprintf(error_, sizeof error_, "cannot write the statistics to %s: %s",
                  out_ == stdout ? "stdout" : "their stream", std::strerror(e));
    return false;
  }

  const LogLayout& L_;
  LogSink* sink_;
  std::int64_t every_;
  std::FILE* out_;
  Stats stats_;
  char error_[400] = {0};
};

// Fixed-size lock-free single-producer (control thread) single-consumer (writer thread) ring
// of log rows over storage taken before the first tick. push() never blocks: a full ring is
// reported, and the run ends (the log must never silently lose a row).
class RowRing {
 public:
  RowRing(double* storage, int columns, std::int64_t rows)
      : buf_(storage), columns_(columns), rows_(rows) {}

  bool push(const double* row) {
    const std::int64_t h = head_.load(std::memory_order_relaxed);
    if (h - tail_.load(std::memory_order_acquire) >= rows_) return false;
    std::memcpy(slot(h), row, sizeof(double) * static_cast<std::size_t>(columns_));
    head_.store(h + 1, std::memory_order_release);
    return true;
  }
  std::int64_t backlog() const {
    return head_.load(std::memory_order_relaxed) - tail_.load(std::memory_order_acquire);
  }
  const double* front() const {
    const std::int64_t t = tail_.load(std::memory_order_relaxed);
    return t == head_.load(std::memory_order_acquire) ? nullptr : slot(t);
  }
  void pop() { tail_.store(tail_.load(std::memory_order_relaxed) + 1, std::memory_order_release); }

  std::atomic<bool> closed{false};  // producer: no more rows (drain them)
  std::atomic<bool> discard{false}; // producer: the run failed, drop what is left
  std::atomic<bool> failed{false};  // consumer: a write failed, RowOutput::error() says why

 private:
  double* slot(std::int64_t i) const { return buf_ + (i % rows_) * columns_; }

  double* buf_;
  int columns_;
  std::int64_t rows_;
  std::atomic<std::int64_t> head_{0}, tail_{0};
};

void writer_work(RowRing& ring, RowOutput& out) {
  const timespec idle = from_ns(1000000);  // 1 ms: the ring holds far more than that
  for (;;) {
    if (ring.discard.load(std::memory_order_acquire)) return;
    if (const double* row = ring.front()) {
      if (!out.take(row)) {
        ring.failed.store(true, std::memory_order_release);
        return;
      }
      ring.pop();
      continue;
    }
    if (ring.closed.load(std::memory_order_acquire)) {
      if (ring.front() != nullptr) continue;  // pushed just before closing
      if (!out.finish()) ring.failed.store(true, std::memory_order_release);
      return;
    }
    nanosleep(&idle, nullptr);
  }
}

void writer_loop(RowRing& ring, RowOutput& out, std::atomic<bool>& done) {
  writer_work(ring, out);
  done.store(true, std::memory_order_release);
}

// The writer thread's wake-up: a write blocked on a stalled device returns EINTR when the run
// must end now (a full ring, or a signal and the backlog not written within kDrainWait).
extern "C" void on_wake(int) {}
constexpr std::int64_t kDrainWaitNs = 2000000000;  // 2 s

}  // namespace

Status HilRun::setup(const RunConfig& cfg, const char* table_path, Error& err, const RemoteIo* remote) {
  cfg_ = cfg;
  k_ = 0;
  remote_ = remote != nullptr;
  if (table_file_.load(table_path, table_expect(cfg_), err) != Status::kOk) return err.status;
  if (check_table(cfg_, table_, table_path, err) != Status::kOk) return err.status;
  HardwareParams& hw = cfg_.hardware;
  // The plant and the card step at the card rate (card_steps samples per control tick).
  const double T = table_.period() / cfg_.card_steps, t0 = table_.t0();
  hw.linear.T = hw.hydraulic.T = hw.arm.T = hw.urdf.T = T;
  hw.linear.t0 = hw.hydraulic.t0 = hw.arm.t0 = hw.urdf.t0 = t0;
  if (hw_.configure(hw, err) != Status::kOk) {
    char inner[sizeof err.message];
    std::memcpy(inner, err.message, sizeof inner);
    return err.set(err.status, "%s: %s", cfg_.source.c_str(), inner);
  }
  if (remote_ && udp_.open(remote->plant, hw_.io().input_channels(), hw_.io().output_channels(),
                           hw_.truth_count(), remote->timeout, err) != Status::kOk) {
    return err.status;
  }
  if (!reference_path_.empty() && open_reference(err) != Status::kOk) return err.status;
  IoCard& card = remote_ ? static_cast<IoCard&>(udp_) : hw_.io();
  if (ctl_.configure(cfg_.controller, table_, card, err) != Status::kOk) {
    char inner[sizeof err.message];
    std::memcpy(inner, err.message, sizeof inner);
    return err.set(err.status, "%s with %s: %s", table_path, cfg_.source.c_str(), inner);
  }
  layout_.init(ctl_.axes(), ctl_.outputs_per_axis(), ctl_.inputs_per_axis(), ctl_.computed_torque());
  // A URDF arm's true outputs are the frame origin then q: each axis logs its own component.
  for (int j = 0; j < kMaxAxes; ++j) truth_of_axis_[j] = j;
  if (ctl_.urdf_torque()) {
    for (int j = 0; j < ctl_.axes(); ++j) truth_of_axis_[j] = ctl_.urdf_law().task ? ctl_.urdf_law().rows[j] : 3 + j;
  }
  if (ctl_.has_estimator()) {
    if (remote_ && hw_.truth_count() < hw_.plant().outputs() + ctl_.axes() * hw_.true_states()) {
      return err.set(Status::kUsage, "%s: the true states of %d axes do not fit in an I/O link frame "
                     "beside the outputs (%d values at most, docs/io-protocol.md)",
                     cfg_.source.c_str(), ctl_.axes(), kMaxChannels);
    }
    layout_.add_estimate(ctl_.estimator().states());
  }
  jitter_hist_.assign(static_cast<std::size_t>(kJitterBins), 0);
  return Status::kOk;
}

// Samples the ring holds beyond the window: how far the reader may run ahead of the ticks.
constexpr std::int64_t kReadAhead = 1024;

Status HilRun::open_reference(Error& err) {
  const char* path = reference_path_.c_str();
  if (table_.law() != Law::kPreview) {
    return err.set(Status::kUsage, "--reference %s: needs a preview table (lqtrack generate --preview), "
                   "the table has law %s", path, law_name(table_.law()));
  }
  const int w = table_.axes() * table_.outputs();
  const std::int64_t cap = table_.preview_rows() + 1 + kReadAhead;
  stream_buf_.assign(static_cast<std::size_t>(cap * w), 0.0);
  if (stream_.init(stream_buf_.data(), cap, w, err) != Status::kOk) return err.status;
  if (reader_.open(path, w, err) != Status::kOk) return err.status;
  // the first window before the first tick: a bad line here refuses the run (nothing ran)
  if (reader_.fill(stream_, true, err) != Status::kOk) return err.status;
  if (stream_.end() == 0) return err.set(Status::kConfigSyntax, "%s: no reference sample", reader_.name());
  stream_failed_ = false;
  return ctl_.attach_reference(&stream_, err);
}

void HilRun::feed_reference() {
  if (stream_failed_) return;
  Error e;
  if (reader_.fill(stream_, stream_wait_, e) != Status::kOk) {
    stream_err_ = e;
    stream_failed_ = true;
  }
}

Status HilRun::ticks_for(double seconds, std::int64_t& ticks, Error& err) const {
  const double n = std::round(seconds * cfg_.controller.rate_hz);
  if (!std::isfinite(seconds) || !(seconds > 0.0) || n < 1.0 || n > static_cast<double>(kMaxTicks)) {
    return err.set(Status::kUsage, "--duration %g: expected seconds > 0 giving 1 to 2^40 ticks at %g Hz",
                   seconds, cfg_.controller.rate_hz);
  }
  ticks = static_cast<std::int64_t>(n);
  return Status::kOk;
}

std::int64_t HilRun::post_fault_ticks() const {
  return std::llround(cfg_.controller.post_fault_time * cfg_.controller.rate_hz);
}

void HilRun::step() {
  const int steps = cfg_.card_steps;
  if (remote_) {  // the sample (and the true outputs for the log) of tick k from the plant
    // One frame per card sample, on the card's grid: the plant steps at T / steps as here.
    const double Tc = table_.period() / steps;
    udp_.exchange(k_ * steps, Tc, table_.t0());
    std::memcpy(ytrue_, udp_.truth(), sizeof(double) * static_cast<std::size_t>(hw_.plant().outputs()));
    if (reader_.is_open()) feed_reference();
    ctl_.tick();
    fill_row();
    for (int s = 1; s < steps; ++s) {
      udp_.exchange(k_ * steps + s, Tc, table_.t0());
      ctl_.sub_sample();
    }
    ++k_;
    return;
  }
  EmulatedIo& io = hw_.io();
  io.sample(k_ * steps);
  hw_.plant().true_outputs(ytrue_);  // before the plant moves on: same instant as the sample
  if (reader_.is_open()) feed_reference();  // file or pipe I/O here, never inside the tick
  ctl_.tick();
  fill_row();
  io.advance();
  // The card's other samples of this control period (laws 8, 9 at the estimator's rate).
  for (int s = 1; s < steps; ++s) {
    io.sample(k_ * steps + s);
    ctl_.sub_sample();
    io.advance();
  }
  ++k_;
}

void HilRun::fill_row() {
  const ControllerStatus& st = ctl_.status();
  const LogLayout& L = layout_;
  row_[0] = static_cast<double>(st.tick);
  row_[1] = st.t;
  row_[2] = static_cast<double>(static_cast<int>(st.fault));
  row_[3] = static_cast<double>(static_cast<int>(st.reaction));
  const double* r = ctl_.reference();
  const double* y = ctl_.measured();
  const double* u = ctl_.control();
  const double* uff = ctl_.feedforward();
  const int p = L.p(), m = L.m();
  if (p == 1 && m == 1) {  // one output and one input per axis (the P laws): no inner loops
    for (int j = 0; j < L.axes(); ++j) {
      row_[L.r(j, 0)] = r[j];
      row_[L.y(j, 0)] = y[j];
      row_[L.ytrue(j, 0)] = ytrue_[truth_of_axis_[j]];
      row_[L.u(j, 0)] = u[j];
      row_[L.uff(j, 0)] = uff[j];
    }
  } else {
    for (int j = 0; j < L.axes(); ++j) {
      for (int i = 0; i < p; ++i) {
        row_[L.r(j, i)] = r[j * p + i];
        row_[L.y(j, i)] = y[j * p + i];
        row_[L.ytrue(j, i)] = ytrue_[j * p + i];
      }
      for (int i = 0; i < m; ++i) {
        row_[L.u(j, i)] = u[j * m + i];
        row_[L.uff(j, i)] = uff[j * m + i];
      }
    }
  }
  if (L.states() > 0) {
    const double* xh = ctl_.estimate();
    const int n = L.states();
    for (int j = 0; j < L.axes(); ++j) {
      // the plant process's truth frame: its true outputs, then each axis's true state
      const double* xt = remote_ ? udp_.truth() + hw_.plant().outputs() + j * hw_.true_states()
                                 : hw_.true_state(j);
      for (int c = 0; c < n; ++c) {
        row_[L.xhat(j, c)] = xh[j * n + c];
        row_[L.xtrue(j, c)] = xt[c];
      }
    }
  }
  if (L.arm()) {
    for (int i = 0; i < 2; ++i) {
      row_[L.q(i)] = ctl_.joints()[i];
      row_[L.tau(i)] = ctl_.outputs()[i];
    }
  }
}

Status HilRun::run(const HilOptions& o, LogSink* sink, HilResult& res, Error& err) {
  res = HilResult();
  if (!hw_.configured()) return err.set(Status::kNotLoaded, "HIL run not set up");
  // a streamed program runs until its end line has come and its last sample has been used
  const bool until_end = reader_.is_open() && o.ticks < 0;
  const std::int64_t total = until_end ? kMaxTicks : o.ticks < 0 ? table_.samples() : o.ticks;
  stream_wait_ = !o.realtime;
  if (total < 1 || total > kMaxTicks) {
    return err.set(Status::kUsage, "HIL run of %lld ticks, expected 1 to 2^40", static_cast<long long>(total));
  }
  if (o.realtime && o.ring_rows < 1) {
    return err.set(Status::kUsage, "HIL run with a ring of %lld rows, expected >= 1",
                   static_cast<long long>(o.ring_rows));
  }
  std::FILE* stats_out = o.stats_out ? o.stats_out : stdout;
  std::int64_t stats_every = 0;
  if (o.stats_interval > 0.0) {
    stats_every = std::max<std::int64_t>(1, std::llround(o.stats_interval * cfg_.controller.rate_hz));
  }
  RowOutput output(layout_, sink, stats_every, stats_out);
  // --realtime: the ring and the writer thread exist before the first deadline.
  if (o.realtime) ring_.assign(static_cast<std::size_t>(o.ring_rows * layout_.columns()), 0.0);
  RowRing ring(ring_.data(), layout_.columns(), o.ring_rows);
  std::thread writer;
  std::atomic<bool> writer_done{false};
  const int wake = SIGRTMIN;
  struct sigaction wake_old {};
  if (o.realtime) {
    struct sigaction sa {};
    sa.sa_handler = on_wake;
    sigemptyset(&sa.sa_mask);
    sa.sa_flags = 0;  // no SA_RESTART: the blocked write returns
    sigaction(wake, &sa, &wake_old);
    // Signals (SIGINT, SIGTERM, ...) are for the control thread, which ends the run; the
    // writer inherits a mask that blocks all but its wake-up.
    sigset_t mask, old;
    sigfillset(&mask);
    sigdelset(&mask, wake);
    pthread_sigmask(SIG_SETMASK, &mask, &old);
    writer = std::thread(writer_loop, std::ref(ring), std::ref(output), std::ref(writer_done));
    pthread_sigmask(SIG_SETMASK, &old, nullptr);
  }
  bool overflow = false;
  const std::int64_t first = k_;
  std::int64_t end = k_ + total;
  bool fault_seen = ctl_.faulted();
  const std::int64_t period_ns = std::llround(table_.period() * 1e9);
  std::int64_t missed = 0, jitter_max = 0, paced = 0, backlog_max = 0;
  std::fill(jitter_hist_.begin(), jitter_hist_.end(), 0);
  const std::int64_t start_ns = now_ns() + 1000000;  // first deadline 1 ms ahead
  const auto wall0 = std::chrono::steady_clock::now();
  const auto stop_requested = [&o] { return o.stop != nullptr && *o.stop != 0; };

  while (k_ < end) {
    if (until_end && !ctl_.faulted() && stream_.closed() && k_ >= stream_.end()) break;
    if (stop_requested()) {
      res.stopped = true;
      break;
    }
    const std::int64_t n = k_ - first;
    std::int64_t deadline = 0;
    if (o.realtime) {
      deadline = start_ns + n * period_ns;
      const timespec ts = from_ns(deadline);
      while (clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &ts, nullptr) == EINTR && !stop_requested()) {
      }
      if (stop_requested()) {
        res.stopped = true;
        break;
      }
      const std::int64_t late = std::max<std::int64_t>(0, now_ns() - deadline);
      jitter_max = std::max(jitter_max, late);
      ++jitter_hist_[static_cast<std::size_t>(std::min(late / 1000, kJitterBins - 1))];
      ++paced;
      for (int s = 0; s < cfg_.stalls; ++s) {
        if (cfg_.stall[s].tick == k_) {
          const timespec d = from_ns(std::llround(cfg_.stall[s].seconds * 1e9));
          while (clock_nanosleep(CLOCK_MONOTONIC, 0, &d, nullptr) == EINTR) {
          }
        }
      }
    }
    step();
    if (o.realtime) {
      // No file I/O here: the row is copied for the writer thread.
      if (!ring.push(row_)) {
        overflow = true;
        break;
      }
      backlog_max = std::max(backlog_max, ring.backlog());
      if (ring.failed.load(std::memory_order_acquire)) break;
    } else if (!output.take(row_)) {
      res.output_failed = true;
      break;
    }
    if (o.realtime && now_ns() > deadline + period_ns) {
      ++missed;
      if (missed > cfg_.controller.overrun_limit) ctl_.report_overrun(missed);
    }
    if (!fault_seen && ctl_.faulted()) {
      fault_seen = true;
      end = std::min(end, ctl_.status().fault_tick + 1 + post_fault_ticks());
    }
  }
  if (o.realtime) {
    (overflow ? ring.discard : ring.closed).store(true, std::memory_order_release);
    // A run that ends normally waits for its backlog however slow the device; one that must
    // end now (full ring, signal) wakes a writer stuck in a write, which then fails.
    const std::int64_t wait_until = now_ns() + (overflow ? 0 : kDrainWaitNs);
    const timespec poll = from_ns(10000000);
    while ((overflow || res.stopped) && !writer_done.load(std::memory_order_acquire)) {
      if (now_ns() >= wait_until) {
        ring.discard.store(true, std::memory_order_release);
        pthread_kill(writer.native_handle(), wake);
      }
      nanosleep(&poll, nullptr);
    }
    writer.join();
    sigaction(wake, &wake_old, nullptr);
    if (overflow) {
      res.output_failed = true;
      std::snprintf(res.output_error, sizeof res.output_error,
                    "the log writer fell more than %lld rows behind at tick %lld (--log-buffer): "
                    "the log or stdout cannot keep up; run stopped",
                    static_cast<long long>(o.ring_rows), static_cast<long long>(k_ - 1));
    } else if (ring.discard.load(std::memory_order_acquire)) {  // woken: rows dropped, no log
      res.output_failed = true;
      std::snprintf(res.output_error, sizeof res.output_error,
                    "the log writer could not write its last rows within 2 s of the signal%s%.300s",
                    ring.failed.load(std::memory_order_acquire) ? ": " : "",
                    ring.failed.load(std::memory_order_acquire) ? output.error() : "");
    } else if (ring.failed.load(std::memory_order_acquire)) {
      res.output_failed = true;
      std::snprintf(res.output_error, sizeof res.output_error, "%s", output.error());
    }
  } else if (res.output_failed || !output.finish()) {
    res.output_failed = true;
    std::snprintf(res.output_error, sizeof res.output_error, "%s", output.error());
  }
  if (!ctl_.faulted() && !res.stopped && !res.output_failed) ctl_.latch_pending_overrun();  // the last tick overran
  if (remote_) udp_.end();

  res.wall_seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - wall0).count();
  res.ticks = k_ - first;
  res.status = ctl_.status();
  if (ctl_.faulted()) describe_fault(res.fault, sizeof res.fault);
  if (o.realtime && paced > 0) {
    std::int64_t half = (paced + 1) / 2, acc = 0, bin = 0;
    for (; bin < kJitterBins; ++bin) {
      acc += jitter_hist_[static_cast<std::size_t>(bin)];
      if (acc >= half) break;
    }
    res.realtime.missed = missed;
    res.realtime.jitter_median = (static_cast<double>(bin) + 0.5) * 1e-6;
    res.realtime.jitter_max = static_cast<double>(jitter_max) * 1e-9;
  }
  res.realtime.backlog_max = backlog_max;
  return Status::kOk;
}

void HilRun::describe_fault(char* buf, std::size_t size) const {
  ctl_.describe_fault(buf, size);
  if (ctl_.status().fault != Status::kFaultOverrun) return;
  // Name the key that sets the limit, so the operator knows what to change.
  const std::size_t used = std::strlen(buf);
  if (used + 1 < size) {
    std::snprintf(buf + used, size - used, "; faults.overrun_limit = %lld in %s sets the missed deadlines tolerated",
                  static_cast<long long>(cfg_.controller.overrun_limit), cfg_.source.c_str());
  }
}

}  // namespace lqtrack
