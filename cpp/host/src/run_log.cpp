#include "lqtrack/run_log.hpp"

#include <sys/stat.h>
#include <unistd.h>

#include <cerrno>
#include <charconv>
#include <cstdlib>
#include <cstring>
#include <filesystem>

namespace lqtrack {

namespace {

constexpr std::size_t kBufferBytes = std::size_t{1} << 20;
constexpr std::size_t kRowBytesMax = static_cast<std::size_t>(kMaxLogColumns) * 32 + 2;

std::string indexed(const char* stem, int j, int i, bool several) {
  std::string s = stem + std::to_string(j);
  if (several) s += "." + std::to_string(i);
  return s;
}

}  // namespace

void LogLayout::init(int axes, int p, int m, bool arm) {
  axes_ = axes, p_ = p, m_ = m, arm_ = arm;
  per_axis_ = 3 * p + 2 * m;
  names_ = {"tick", "t", "status", "fault"};
  for (int j = 0; j < axes; ++j) {
    for (int i = 0; i < p; ++i) names_.push_back(indexed("r", j, i, p > 1));
    for (int i = 0; i < p; ++i) names_.push_back(indexed("y", j, i, p > 1));
    for (int i = 0; i < p; ++i) names_.push_back(indexed("ytrue", j, i, p > 1));
    for (int i = 0; i < m; ++i) names_.push_back(indexed("u", j, i, m > 1));
    for (int i = 0; i < m; ++i) names_.push_back(indexed("uff", j, i, m > 1));
  }
  if (arm) {
    for (int i = 0; i < 2; ++i) {
      names_.push_back("q" + std::to_string(i));
      names_.push_back("tau" + std::to_string(i));
    }
  }
}

int format_g17(char* buf, double v) {
  // std::to_chars with a precision formats as printf would in the C locale, and is faster.
  const std::to_chars_result res = std::to_chars(buf, buf + 31, v, std::chars_format::general, 17);
  *res.ptr = '\0';
  return static_cast<int>(res.ptr - buf);
}

Status CsvLog::open(const char* path, const LogLayout& layout, Error& err, const char* preamble) {
  abandon();
  // The temp file is renamed onto the path at the end: refuse now what that rename would
  // refuse (a directory) or wreck (a device or pipe replaced by a regular file).
  struct stat st {};
  if (::stat(path, &st) == 0 && !S_ISREG(st.st_mode)) {
    return err.set(Status::kConfigIo, "%s: cannot write the log there: %s, expected a file name",
                   path, S_ISDIR(st.st_mode) ? "it is a directory" : "it is not a regular file");
  }
  path_ = path;
  temp_ = path_ + ".XXXXXX";
  std::vector<char> name(temp_.begin(), temp_.end());
  name.push_back('\0');
  const int fd = ::mkstemp(name.data());
  if (fd < 0) {
    const int e = errno;
    const std::string dir = std::filesystem::path(path_).parent_path().string();
    return err.set(Status::kConfigIo, "%s: cannot create the log in directory %s: %s", path,
                   dir.empty() ? "." : dir.c_str(), std::strerror(e));
  }
  temp_ = name.data();
  // mkstemp makes the file 0600; a log is an ordinary file (0666 less the umask).
  const mode_t mask = ::umask(0);
  ::umask(mask);
  ::fchmod(fd, 0666 & ~mask);
  file_ = ::fdopen(fd, "wb");
  if (file_ == nullptr) {
    ::close(fd);
    std::remove(temp_.c_str());
    return err.set(Status::kConfigIo, "%s: cannot create the log: %s", path, std::strerror(errno));
  }
  // Unbuffered: rows are already gathered in buf_, and stdio's own buffer would be allocated
  // at the first write, in the middle of a run.
  std::setvbuf(file_, nullptr, _IONBF, 0);
  columns_ = layout.columns();
  for (int c = 0; c < columns_ && c < kMaxLogColumns; ++c) integer_[c] = layout.integer_column(c);
  buf_.assign(kBufferBytes + kRowBytesMax, '\0');
  used_ = 0;
  write_failed_ = false;
  // "# ..." lines before the column names (e.g. both plant models with plant.model_mismatch).
  const std::size_t pre = preamble ? std::strlen(preamble) : 0;
  if (pre > 0 && pre < kBufferBytes / 2) {
    std::memcpy(buf_.data(), preamble, pre);
    used_ = pre;
  }
  for (int c = 0; c < columns_; ++c) {
    const std::string& n = layout.name(c);
    if (c) buf_[used_++] = ',';
    std::memcpy(buf_.data() + used_, n.data(), n.size());
    used_ += n.size();
  }
  buf_[used_++] = '\n';
  return Status::kOk;
}

void CsvLog::append(const double* row) {
  if (file_ == nullptr) return;
  char* p = buf_.data() + used_;
  for (int c = 0; c < columns_; ++c) {
    if (c) *p++ = ',';
    if (integer_[c]) {
      p = std::to_chars(p, p + 24, static_cast<long long>(row[c])).ptr;
    } else {
      p += format_g17(p, row[c]);
    }
  }
  *p++ = '\n';
  used_ = static_cast<std::size_t>(p - buf_.data());
  if (used_ >= kBufferBytes) flush();
}

void CsvLog::flush() {
  if (used_ > 0 && std::fwrite(buf_.data(), 1, used_, file_) != used_) write_failed_ = true;
  used_ = 0;
}

Status CsvLog::commit(Error& err) {
  if (file_ == nullptr) return err.set(Status::kConfigIo, "%s: log not open", path_.c_str());
  flush();
  const int saved = errno;
  const bool bad = write_failed_ || std::fflush(file_) != 0 || std::ferror(file_) != 0;
  const int close_rc = std::fclose(file_);
  file_ = nullptr;
  if (bad || close_rc != 0) {
    std::remove(temp_.c_str());
    return err.set(Status::kConfigIo, "%s: cannot write the log: %s", path_.c_str(),
                   std::strerror(errno ? errno : saved));
  }
  if (std::rename(temp_.c_str(), path_.c_str()) != 0) {
    const int e = errno;
    std::remove(temp_.c_str());
    return err.set(Status::kConfigIo, "%s: cannot write the log: %s", path_.c_str(), std::strerror(e));
  }
  return Status::kOk;
}

void CsvLog::abandon() {
  if (file_ != nullptr) {
    std::fclose(file_);
    file_ = nullptr;
    std::remove(temp_.c_str());
  }
}

MemoryLog::MemoryLog(const LogLayout& layout, std::int64_t capacity)
    : cols_(static_cast<std::size_t>(layout.columns())), capacity_(capacity) {
  for (auto& c : cols_) c.resize(static_cast<std::size_t>(capacity));
}

void MemoryLog::append(const double* row) {
  if (rows_ >= capacity_) return;
  const auto n = static_cast<std::size_t>(rows_);
  for (std::size_t c = 0; c < cols_.size(); ++c) cols_[c][n] = row[c];
  ++rows_;
}

}  // namespace lqtrack
