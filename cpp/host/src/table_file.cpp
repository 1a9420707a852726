#include "lqtrack/table_file.hpp"

#include <fcntl.h>
#include <sys/mman.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>

namespace lqtrack {
namespace {

using ull = unsigned long long;

const char* file_kind(mode_t mode) {
  if (S_ISDIR(mode)) return "a directory";
  if (S_ISFIFO(mode)) return "a FIFO";
  if (S_ISCHR(mode)) return "a character device";
  if (S_ISBLK(mode)) return "a block device";
  if (S_ISSOCK(mode)) return "a socket";
  return "not a regular file";
}

// err's message with "PATH: " in front.
Status prefix(const char* path, Error& err) {
  char detail[sizeof err.message];
  std::memcpy(detail, err.message, sizeof detail);
  return err.set(err.status, "%s: %s", path, detail);
}

struct Fd {
  int fd;
  ~Fd() {
    if (fd >= 0) ::close(fd);
  }
};

}  // namespace

void TableFile::close() {
  table_ = Table();
  if (map_ != nullptr) ::munmap(map_, map_size_);
  map_ = nullptr;
  map_size_ = 0;
}

Status TableFile::load(const char* path, const TableExpect& expect, Error& err) {
  close();
  err = Error();
  // O_NONBLOCK: opening a FIFO without a writer returns at once instead of waiting for one.
  const Fd f{::open(path, O_RDONLY | O_CLOEXEC | O_NONBLOCK | O_NOCTTY)};
  if (f.fd < 0) return err.set(Status::kTableIo, "%s: cannot open: %s", path, std::strerror(errno));
  struct stat st;
  if (::fstat(f.fd, &st) != 0) {
    return err.set(Status::kTableIo, "%s: cannot stat: %s", path, std::strerror(errno));
  }
  if (!S_ISREG(st.st_mode)) {
    return err.set(Status::kTableIo, "%s: is %s, expected a regular table file", path,
                   file_kind(st.st_mode));
  }
  const std::uint64_t size = static_cast<std::uint64_t>(st.st_size);
  if (size > kMaxTableBytes) {
    return err.set(Status::kTableTooLarge,
                   "%s: file has %llu bytes, this reader accepts at most %llu", path,
                   static_cast<ull>(size), static_cast<ull>(kMaxTableBytes));
  }
  static const std::uint8_t kEmpty[1] = {0};
  const std::uint8_t* data = kEmpty;  // mmap refuses length 0; the view refuses the size
  if (size > 0) {
    void* m = ::mmap(nullptr, static_cast<std::size_t>(size), PROT_READ, MAP_PRIVATE, f.fd, 0);
    if (m == MAP_FAILED) {
      return err.set(Status::kTableIo, "%s: cannot map: %s", path, std::strerror(errno));
    }
    map_ = m;
    map_size_ = static_cast<std::size_t>(size);
    data = static_cast<const std::uint8_t*>(m);
  }
  if (table_.load_buffer(data, static_cast<std::size_t>(size), expect, err) != Status::kOk) {
    close();
    return prefix(path, err);
  }
  return Status::kOk;
}

Status TableFile::check_expect(const char* path, const TableExpect& expect, Error& err) const {
  err = Error();
  if (table_.check_expect(expect, err) != Status::kOk) return prefix(path, err);
  return Status::kOk;
}

}  // namespace lqtrack
