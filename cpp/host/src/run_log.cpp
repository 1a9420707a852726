#include "lqtrack/run_log.hpp"

#include <dirent.h>
#include <fcntl.h>
#include <limits.h>
#include <signal.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <cerrno>
#include <charconv>
#include <cstdlib>
#include <cstring>
#include <filesystem>

namespace lqtrack {

namespace {

constexpr std::size_t kBufferBytes = std::size_t{1} << 20;
constexpr std::size_t kRowBytesMax = static_cast<std::size_t>(kMaxLogColumns) * 32 + 2;

// Temp files of one process for the same path get a sequence number each.
std::atomic<unsigned> g_temp_sequence{0};

// The temp name's stem: "." + the log's file name, cut so that stem + kTempTag + pid + "." + seq
// fits NAME_MAX (a legal 254-byte log name still gets a temp file).
std::string temp_stem(const std::string& name) {
  constexpr std::size_t kSuffixMax = 13 + 10 + 1 + 10;  // kTempTag, pid, '.', sequence
  const std::size_t keep = std::min(name.size(), static_cast<std::size_t>(NAME_MAX) - 1 - kSuffixMax);
  return "." + name.substr(0, keep) + kTempTag;
}

// Removes `dir/<stem><pid>.<seq>` files whose pid is no longer alive: what a writer killed by
// SIGKILL (or a power cut) left behind. A live pid, ours included, is never touched; neither
// is anything but a regular file.
void remove_stale_temps(const std::string& dir, const std::string& stem) {
  DIR* d = ::opendir(dir.c_str());
  if (d == nullptr) return;
  const long self = static_cast<long>(::getpid());
  while (const dirent* e = ::readdir(d)) {
    const char* name = e->d_name;
    if (std::strncmp(name, stem.c_str(), stem.size()) != 0) continue;
    const char* digits = name + stem.size();
    char* end = nullptr;
    errno = 0;
    const long pid = std::strtol(digits, &end, 10);
    if (errno != 0 || end == digits || *end != '.' || pid <= 0 || pid == self) continue;
    if (::kill(static_cast<pid_t>(pid), 0) == 0 || errno != ESRCH) continue;  // alive (or not ours to ask)
    const std::string path = dir + "/" + name;
    struct stat st {};
    if (::lstat(path.c_str(), &st) == 0 && S_ISREG(st.st_mode)) ::unlink(path.c_str());
  }
  ::closedir(d);
}

std::string indexed(const char* stem, int j, int i, bool several) {
  std::string s = stem + std::to_string(j);
  if (several) s += "." + std::to_string(i);
  return s;
}

}  // namespace

void LogLayout::init(int axes, int p, int m, bool arm) {
  axes_ = axes, p_ = p, m_ = m, arm_ = arm, n_ = 0, est_first_ = 0;
  per_axis_ = 3 * p + 2 * m;
  names_ = {"tick", "t", "fault_code", "reaction"};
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

void LogLayout::add_estimate(int states) {
  n_ = states;
  est_first_ = columns();
  for (int j = 0; j < axes_; ++j) {
    for (int c = 0; c < states; ++c) names_.push_back(indexed("xhat", j, c, true));
    for (int c = 0; c < states; ++c) names_.push_back(indexed("xtrue", j, c, true));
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
  const std::filesystem::path target(path_);
  const std::string dir = target.parent_path().string();
  const std::string stem = temp_stem(target.filename().string());
  remove_stale_temps(dir.empty() ? "." : dir, stem);
  temp_ = (dir.empty() ? std::string() : dir + "/") + stem + std::to_string(::getpid()) + "." +
          std::to_string(g_temp_sequence.fetch_add(1));
  // O_EXCL: never write into a file someone else made; the mode is 0666 less the umask, an
  // ordinary file's.
  const int fd = ::open(temp_.c_str(), O_WRONLY | O_CREAT | O_EXCL | O_CLOEXEC, 0666);
  if (fd < 0) {
    const int e = errno;
    return err.set(Status::kConfigIo, "%s: cannot create the log in directory %s: %s", path,
                   dir.empty() ? "." : dir.c_str(), std::strerror(e));
  }
  file_ = ::fdopen(fd, "wb");
  if (file_ == nullptr) {
    const int e = errno;
    ::close(fd);
    std::remove(temp_.c_str());
    return err.set(Status::kConfigIo, "%s: cannot create the log: %s", path, std::strerror(e));
  }
  // Unbuffered: rows are already gathered in buf_, and stdio's own buffer would be allocated
  // at the first write, in the middle of a run.
  std::setvbuf(file_, nullptr, _IONBF, 0);
  columns_ = layout.columns();
  for (int c = 0; c < columns_ && c < kMaxLogColumns; ++c) integer_[c] = layout.integer_column(c);
  buf_.assign(kBufferBytes + kRowBytesMax, '\0');
  used_ = 0;
  write_failed_ = false;
  write_errno_ = 0;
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

void LogSink::describe_error(char* buf, std::size_t size) const {
  std::snprintf(buf, size, "the log could not be written");
}

bool CsvLog::append(const double* row) {
  if (file_ == nullptr || write_failed_) return false;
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
  return !write_failed_;
}

void CsvLog::flush() {
  if (used_ > 0 && !write_failed_ && std::fwrite(buf_.data(), 1, used_, file_) != used_) {
    write_failed_ = true;
    write_errno_ = errno;
  }
  used_ = 0;
}

void CsvLog::describe_error(char* buf, std::size_t size) const {
  std::snprintf(buf, size, "%s: cannot write the log: %s", path_.c_str(),
                std::strerror(write_errno_ ? write_errno_ : EIO));
}

void CsvLog::mark_truncated(const char* reason) {
  if (file_ == nullptr) return;
  if (used_ + 256 > buf_.size()) flush();
  const int n = std::snprintf(buf_.data() + used_, 256, "# truncated: %.200s\n", reason);
  if (n > 0) used_ += static_cast<std::size_t>(std::min(n, 255));
}

Status CsvLog::commit(Error& err) {
  if (file_ == nullptr) return err.set(Status::kConfigIo, "%s: log not open", path_.c_str());
  flush();
  errno = 0;
  bool bad = write_failed_ || std::fflush(file_) != 0 || std::ferror(file_) != 0;
  if (bad && write_errno_ == 0) write_errno_ = errno;
  if (std::fclose(file_) != 0 && !bad) {  // a full disk may show only here (NFS, quotas)
    bad = true;
    write_errno_ = errno;
  }
  file_ = nullptr;
  if (bad) {
    std::remove(temp_.c_str());
    char msg[sizeof err.message];
    describe_error(msg, sizeof msg);
    return err.set(Status::kConfigIo, "%s", msg);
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

bool MemoryLog::append(const double* row) {
  if (rows_ >= capacity_) return true;  // sized by the caller for the run; the rest is not kept
  const auto n = static_cast<std::size_t>(rows_);
  for (std::size_t c = 0; c < cols_.size(); ++c) cols_[c][n] = row[c];
  ++rows_;
  return true;
}

}  // namespace lqtrack
