// Hardware-in-the-loop run: the controller against the emulated hardware, stepped in lockstep
//   card.sample(k) -> controller.tick() -> plant.step(card.dac())
// either as fast as possible (batch) or paced to absolute real-time deadlines (--realtime,
// clock_nanosleep on CLOCK_MONOTONIC) with the tick jitter and missed deadlines measured. Log
// rows and statistics are produced between ticks, never inside one. In batch mode they are
// written inline; with --realtime the control thread only copies each row into a fixed-size
// single-producer single-consumer ring, and a writer thread does the formatting and file I/O,
// so a slow log or statistics device never delays a deadline.
#pragma once

#include <csignal>
#include <cstdint>
#include <cstdio>
#include <string>
#include <vector>

#include "lqtrack/config.hpp"
#include "lqtrack/controller.hpp"
#include "lqtrack/reference_reader.hpp"
#include "lqtrack/hardware.hpp"
#include "lqtrack/run_log.hpp"
#include "lqtrack/status.hpp"
#include "lqtrack/table.hpp"
#include "lqtrack/table_file.hpp"
#include "lqtrack/udp_card.hpp"

namespace lqtrack {

struct HilOptions {
  std::int64_t ticks = -1;        // ticks to run; -1: the table's rows
  bool realtime = false;
  double stats_interval = 0.0;    // s of controller time per JSON statistics line; 0: none
  std::FILE* stats_out = nullptr; // where those lines go (stdout if null)
  // Non-zero (set by a signal handler): the run ends after the current tick.
  const volatile std::sig_atomic_t* stop = nullptr;
  // --realtime: rows the writer thread may fall behind the control thread (the ring's size).
  std::int64_t ring_rows = 1024;
};

// The plant on the far side of the I/O link (docs/io-protocol.md) instead of the built-in
// emulation: the controller's card is then a UdpCard. The local emulation is still configured,
// for the channel counts only; it is never stepped.
struct RemoteIo {
  UdpEndpoint plant;
  double timeout = 1.0;  // s to wait for each tick's sample before it counts as stale
};

struct RealtimeReport {
  std::int64_t missed = 0;       // ticks that ended after the next tick's deadline
  double jitter_median = 0.0;    // s: wake-up lateness against the absolute deadline
  double jitter_max = 0.0;
  std::int64_t backlog_max = 0;  // most rows waiting in the ring for the writer thread
};

struct HilResult {
  std::int64_t ticks = 0;        // ticks run
  ControllerStatus status;       // the controller's status after the last tick
  char fault[400] = {0};         // the fault's one-line description when faulted, else empty
  RealtimeReport realtime;
  double wall_seconds = 0.0;     // wall-clock time of the loop
  bool stopped = false;          // ended early by HilOptions::stop
  bool output_failed = false;    // ended at the first failed write of a row or statistics line
  char output_error[400] = {0};  // ... and why
};

class HilRun {
 public:
  HilRun() = default;
  HilRun(const HilRun&) = delete;
  HilRun& operator=(const HilRun&) = delete;

  // Loads and checks the table against the configuration, builds plant and card with the
  // table's period and t0, and configures the controller.
  Status setup(const RunConfig& cfg, const char* table_path, Error& err,
               const RemoteIo* remote = nullptr);

  // Preview tables: take the reference from the text stream at `path` ("-": stdin,
  // reference_reader.hpp) instead of the table's r. Call before setup(), which reads the
  // first window ahead and refuses a bad first line. Without run()'s tick count the run
  // lasts until the stream's program ends.
  void set_reference(const char* path) { reference_path_ = path != nullptr ? path : ""; }
  bool streaming() const { return reader_.is_open(); }
  // The stream's first error during the run ("" if none): which line and why.
  const char* reference_error() const { return stream_failed_ ? stream_err_.message : ""; }

  // round(seconds * rate_hz) ticks, or an error for a non-positive / non-finite / huge value.
  Status ticks_for(double seconds, std::int64_t& ticks, Error& err) const;

  // Runs from the current tick. The run ends after o.ticks ticks, or post_fault_time after a
  // fault, whichever is first; or after the current tick when *o.stop becomes non-zero, or at
  // the first output that cannot be written (res.output_failed). sink may be null (no log).
  Status run(const HilOptions& o, LogSink* sink, HilResult& res, Error& err);

  // One lockstep tick (bindings and tests); fills row() with its log row.
  void step();
  const double* row() const { return row_; }
  // The controller's tick alone, against the card's last sample (benchmarks).
  void controller_tick() { ctl_.tick(); }

  const RunConfig& config() const { return cfg_; }
  const Table& table() const { return table_; }
  const Controller& controller() const { return ctl_; }
  const LogLayout& layout() const { return layout_; }
  EmulatedHardware& hardware() { return hw_; }
  bool remote() const { return remote_; }
  const LinkCounters& link_counters() const { return udp_.counters(); }
  std::int64_t tick() const { return k_; }
  // Ticks after the fault tick that a faulted run keeps going: round(post_fault_time * rate).
  std::int64_t post_fault_ticks() const;

 private:
  void fill_row();
  Status open_reference(Error& err);  // the stream of set_reference, read ahead
  void feed_reference();              // between ticks: read what the ring can take
  void describe_fault(char* buf, std::size_t size) const;

  RunConfig cfg_;
  TableFile table_file_;                     // the mapped table file
  const Table& table_ = table_file_.table();  // its view, which the controller reads
  EmulatedHardware hw_;
  UdpCard udp_;
  bool remote_ = false;
  Controller ctl_;
  LogLayout layout_;
  std::int64_t k_ = 0;
  double ytrue_[kMaxChannels] = {};
  int truth_of_axis_[kMaxAxes] = {};  // the true output logged as axis j's ytrue (p = 1)
  double row_[kMaxLogColumns] = {};
  std::vector<std::int64_t> jitter_hist_;  // 1 us bins, taken at setup
  std::vector<double> ring_;               // --realtime rows for the writer, taken before the loop
  std::string reference_path_;
  ReferenceReader reader_;
  ReferenceStream stream_;
  std::vector<double> stream_buf_;  // the stream's ring, taken at setup
  bool stream_wait_ = true;         // batch runs block for the next lines; --realtime polls
  bool stream_failed_ = false;
  Error stream_err_;
};

}  // namespace lqtrack
