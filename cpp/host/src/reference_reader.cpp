// The reference stream reader: whole lines from a file or stdin, parsed into samples and pushed
// into the controller's ReferenceStream between ticks (never inside the tick).
#include "lqtrack/reference_reader.hpp"

#include <fcntl.h>
#include <poll.h>
#include <unistd.h>

#include <cerrno>
#include <charconv>
#include <cmath>
#include <cstring>

#include "lqtrack/types.hpp"

namespace lqtrack {
namespace {

constexpr std::size_t kMaxLine = 4096;

bool separator(char c) { return c == ' ' || c == '\t' || c == ',' || c == '\r'; }

}  // namespace

ReferenceReader::~ReferenceReader() {
  if (own_ && fd_ >= 0) ::close(fd_);
}

Status ReferenceReader::open(const char* path, int width, Error& err) {
  const bool stdin_path = std::strcmp(path, "-") == 0;
  name_ = stdin_path ? "stdin" : path;
  width_ = width;
  if (stdin_path) {
    fd_ = 0;
    own_ = false;
    return Status::kOk;
  }
  fd_ = ::open(path, O_RDONLY | O_CLOEXEC);
  if (fd_ < 0) {
    return err.set(Status::kConfigIo, "--reference %s: %s", path, std::strerror(errno));
  }
  own_ = true;
  return Status::kOk;
}

Status ReferenceReader::take_line(ReferenceStream& stream, const char* line, std::size_t len,
                                  Error& err) {
  ++line_;
  std::size_t b = 0, e = len;
  while (b < e && separator(line[b])) ++b;
  while (e > b && separator(line[e - 1])) --e;
  if (b == e || line[b] == '#') return Status::kOk;
  if (stream.closed()) {
    return err.set(Status::kConfigSyntax, "%s line %lld: a sample after the 'end' line", name_.c_str(),
                   static_cast<long long>(line_));
  }
  if (e - b == 3 && std::memcmp(line + b, "end", 3) == 0) {
    if (stream.end() == 0) {
      return err.set(Status::kConfigSyntax, "%s line %lld: 'end' before any sample", name_.c_str(),
                     static_cast<long long>(line_));
    }
    stream.close();
    return Status::kOk;
  }
  double v[kMaxAxes * kMaxOutputs];
  int count = 0;
  std::size_t i = b;
  while (i < e) {
    std::size_t j = i;
    while (j < e && !separator(line[j])) ++j;
    double x = 0.0;
    const auto res = std::from_chars(line + i, line + j, x);
    if (res.ec != std::errc() || res.ptr != line + j || !std::isfinite(x)) {
      return err.set(Status::kConfigSyntax, "%s line %lld: '%.*s' is not a finite number", name_.c_str(),
                     static_cast<long long>(line_), static_cast<int>(j - i > 40 ? 40 : j - i), line + i);
    }
    if (count < width_) v[count] = x;
    ++count;
    i = j;
    while (i < e && separator(line[i])) ++i;
  }
  if (count != width_) {
    return err.set(Status::kConfigSyntax, "%s line %lld: %d values, expected %d (axes x outputs)",
                   name_.c_str(), static_cast<long long>(line_), count, width_);
  }
  stream.push(v);
  return Status::kOk;
}

Status ReferenceReader::fill(ReferenceStream& stream, bool wait, Error& err) {
  if (fd_ < 0 || broken_ || stream.failed()) return Status::kOk;
  while (!stream.closed() && !stream.full()) {
    // a whole line in the buffer: take it
    char* nl = static_cast<char*>(std::memchr(buf_, '\n', len_));
    if (nl != nullptr || (eof_ && len_ > 0)) {
      const std::size_t n = nl != nullptr ? static_cast<std::size_t>(nl - buf_) : len_;
      if (take_line(stream, buf_, n, err) != Status::kOk) {
        broken_ = true;
        stream.fail();
        return err.status;
      }
      const std::size_t used = nl != nullptr ? n + 1 : n;
      std::memmove(buf_, buf_ + used, len_ - used);
      len_ -= used;
      continue;
    }
    if (eof_) {
      broken_ = true;
      stream.fail();
      return err.set(Status::kConfigSyntax,
                     "%s: input ended after %lld samples without the 'end' line: the reference ran dry",
                     name_.c_str(), static_cast<long long>(stream.end()));
    }
    if (len_ >= kMaxLine) {
      broken_ = true;
      stream.fail();
      return err.set(Status::kConfigSyntax, "%s line %lld: longer than %zu bytes", name_.c_str(),
                     static_cast<long long>(line_ + 1), kMaxLine);
    }
    if (!wait) {
      pollfd p{fd_, POLLIN, 0};
      if (::poll(&p, 1, 0) <= 0) return Status::kOk;  // nothing has arrived: read it next tick
    }
    const ssize_t got = ::read(fd_, buf_ + len_, sizeof buf_ - len_);
    if (got < 0) {
      if (errno == EINTR) continue;
      if (errno == EAGAIN || errno == EWOULDBLOCK) return Status::kOk;
      broken_ = true;
      stream.fail();
      return err.set(Status::kConfigIo, "%s: %s", name_.c_str(), std::strerror(errno));
    }
    if (got == 0) eof_ = true;
    len_ += static_cast<std::size_t>(got);
  }
  return Status::kOk;
}

}  // namespace lqtrack
