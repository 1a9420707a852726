// The streamed reference of a preview run (`lqtrack-controller --reference FILE|-`): text lines
// read ahead into a ReferenceStream between ticks. Format (docs/runtime-config.md, "Reference
// stream"): one sample per line, axes x outputs numbers separated by spaces, tabs or commas,
// axis-major; blank lines and lines starting with '#' are skipped; the line `end` ends the
// program (its last sample is then held). A bad line, or the end of the input without `end`,
// breaks the stream: the controller faults (kFaultReferenceDry) and the line is reported.
#pragma once

#include <cstdint>
#include <string>

#include "lqtrack/preview.hpp"
#include "lqtrack/status.hpp"

namespace lqtrack {

class ReferenceReader {
 public:
  ReferenceReader() = default;
  ReferenceReader(const ReferenceReader&) = delete;
  ReferenceReader& operator=(const ReferenceReader&) = delete;
  ~ReferenceReader();

  // path "-" is stdin; width = values per sample.
  Status open(const char* path, int width, Error& err);
  bool is_open() const { return fd_ >= 0; }
  // Reads whole lines into `stream` until it is full or the program has ended. wait = false
  // (real-time runs) reads only what has arrived (poll, no blocking). On a bad line or an
  // input ended without `end` the stream is marked failed and err says which line and why
  // (kConfigSyntax); later calls do nothing and return kOk.
  Status fill(ReferenceStream& stream, bool wait, Error& err);
  const char* name() const { return name_.c_str(); }

 private:
  Status take_line(ReferenceStream& stream, const char* line, std::size_t len, Error& err);

  int fd_ = -1;
  bool own_ = false, eof_ = false, broken_ = false;
  std::string name_;
  std::int64_t line_ = 0;
  int width_ = 0;
  char buf_[1 << 16];
  std::size_t len_ = 0;  // bytes in buf_ not yet consumed
};

}  // namespace lqtrack
