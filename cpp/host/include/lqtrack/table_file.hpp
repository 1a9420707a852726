// A table file on the host: opened, checked to be a regular file of bounded size, mapped
// read-only, and validated as a core lqtrack::Table view over the mapping. Nothing is read into
// RAM or widened: the resident memory a table costs is the mapping's pages the reader and the
// controller touch, in the file's element type.
#pragma once

#include <cstddef>
#include <cstdint>

#include "lqtrack/status.hpp"
#include "lqtrack/table.hpp"

namespace lqtrack {

class TableFile {
 public:
  TableFile() = default;
  TableFile(const TableFile&) = delete;
  TableFile& operator=(const TableFile&) = delete;
  ~TableFile() { close(); }

  // Refuses at once what is not a regular file (FIFO, device, directory, socket) and a file
  // over kMaxTableBytes (from fstat, before mapping), then validates the mapping; every
  // refusal is one line "PATH: reason" in err and leaves the table empty and nothing mapped.
  Status load(const char* path, const TableExpect& expect, Error& err);
  // The expectation checks on the loaded table, prefixed with the path like load's.
  Status check_expect(const char* path, const TableExpect& expect, Error& err) const;

  // The view; valid until the next load() or close() (a controller configured with it too).
  const Table& table() const { return table_; }
  void close();

 private:
  Table table_;
  void* map_ = nullptr;
  std::size_t map_size_ = 0;
};

}  // namespace lqtrack
