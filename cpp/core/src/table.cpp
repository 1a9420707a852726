// The table reader (docs/table-format.md). Checks run in the documented order, each with its
// own Status and a message naming the field, the value found and the value expected; the
// messages are the same text as offline_py/lqtrack/tables.py produces.
#include "lqtrack/table.hpp"

#include <cerrno>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <initializer_list>
#include <memory>
#include <new>
#include <utility>

#include "lqtrack/crc32.hpp"
#include "lqtrack/json_check.hpp"
#include "lqtrack/types.hpp"

namespace lqtrack {
namespace {

constexpr std::uint8_t kMagic[8] = {0x89, 'L', 'Q', 'T', '\r', '\n', 0x1a, '\n'};
constexpr std::uint16_t kVersionMajor = 1;
constexpr std::uint32_t kKnownIncompatFlags = 0;  // format 1.0 defines none
constexpr std::size_t kHeaderSize = 128;
constexpr std::size_t kCrcOffset = 124;
constexpr std::size_t kDirEntrySize = 24;
constexpr std::uint32_t kMaxSections = 32;
constexpr std::uint64_t kAlign = 64;
constexpr std::uint32_t kMaxModel = 64;

// Section ids; the array sections in the order the data_ store holds them.
enum Sec : int {
  kG = 1, kF, kKv, kR, kUff, kH, kX, kY, kU, kModel, kProvenance, kPlantModel, kNumSec
};
const char* const kSecName[kNumSec] = {"",      "G",     "F",     "Kv",    "r",
                                       "u_ff",  "h",     "x_opt", "y_opt", "u_opt",
                                       "model", "provenance", "plant_model"};
// Longest plant_model text (the canonical plant description, docs/table-format.md).
constexpr std::uint64_t kMaxPlantModel = 1024;

std::uint16_t le16(const std::uint8_t* p) {
  return static_cast<std::uint16_t>(p[0] | (p[1] << 8));
}
std::uint32_t le32(const std::uint8_t* p) {
  return static_cast<std::uint32_t>(p[0]) | (static_cast<std::uint32_t>(p[1]) << 8) |
         (static_cast<std::uint32_t>(p[2]) << 16) | (static_cast<std::uint32_t>(p[3]) << 24);
}
std::uint64_t le64(const std::uint8_t* p) {
  return static_cast<std::uint64_t>(le32(p)) | (static_cast<std::uint64_t>(le32(p + 4)) << 32);
}
double f64(const std::uint8_t* p) {
  const std::uint64_t bits = le64(p);
  double v;
  std::memcpy(&v, &bits, sizeof v);
  return v;
}
double f32(const std::uint8_t* p) {
  const std::uint32_t bits = le32(p);
  float v;
  std::memcpy(&v, &bits, sizeof v);
  return static_cast<double>(v);  // exact
}

// %.9g (or %.17g) as Python formats it (no "-nan").
struct Num {
  char s[40];
  explicit Num(double x, int digits = 9) {
    if (std::isnan(x)) {
      std::snprintf(s, sizeof s, "nan");
    } else if (std::isinf(x)) {
      std::snprintf(s, sizeof s, "%s", x > 0 ? "inf" : "-inf");
    } else {
      std::snprintf(s, sizeof s, "%.*g", digits, x);
    }
  }
};

using ull = unsigned long long;

struct Dims {
  std::uint32_t J, n, nf, m, p, k;
  std::uint64_t N, Ng;
};

// Element counts of each array section (all products fit in 64 bits once N <= file size).
void section_shape(const Dims& d, int sec, std::uint64_t shape[4], int& rank) {
  const std::uint64_t J = d.J, n = d.n, nf = d.nf, m = d.m, p = d.p, N = d.N;
  auto set = [&](std::initializer_list<std::uint64_t> s) {
    rank = 0;
    for (std::uint64_t v : s) shape[rank++] = v;
  };
  switch (sec) {
    case kG: set({d.Ng, J, m, nf}); break;
    case kF: case kKv: set({J, m, p}); break;
    case kR: case kY: set({N, J, p}); break;
    case kUff: case kU: set({N, J, m}); break;
    case kH: case kX: set({N, J, n}); break;
    case kModel: set({d.k}); break;
    default: rank = 0; break;
  }
}

std::uint64_t section_count(const Dims& d, int sec) {
  std::uint64_t shape[4];
  int rank = 0;
  section_shape(d, sec, shape, rank);
  std::uint64_t c = 1;
  for (int i = 0; i < rank; ++i) c *= shape[i];
  return c;
}

Status check_dims(Law law, const Dims& d, std::size_t file_size, Error& err) {
  if (d.N == 0) return err.set(Status::kTableZeroSamples, "N = 0 samples, expected >= 1");
  const struct { const char* key; std::uint32_t v; int hi; } limits[] = {
      {"J", d.J, kMaxAxes}, {"n", d.n, kMaxStates}, {"nf", d.nf, kMaxFeedback},
      {"m", d.m, kMaxInputs}, {"p", d.p, kMaxOutputs}};
  for (const auto& l : limits) {
    if (l.v < 1 || l.v > static_cast<std::uint32_t>(l.hi)) {
      return err.set(Status::kTableDimensions, "%s = %u, expected 1..%d", l.key, l.v, l.hi);
    }
  }
  if (d.k > kMaxModel) {
    return err.set(Status::kTableDimensions, "model_size = %u, expected 0..%u", d.k, kMaxModel);
  }
  if (d.N > file_size) {
    return err.set(Status::kTableDimensions, "N = %llu samples cannot fit in a file of %zu bytes",
                   static_cast<ull>(d.N), file_size);
  }
  if (d.Ng != 1 && d.Ng != d.N) {
    return err.set(Status::kTableDimensions, "Ng = %llu, expected 1 or N = %llu",
                   static_cast<ull>(d.Ng), static_cast<ull>(d.N));
  }
  if ((law == Law::kLqContinuous || law == Law::kLqDiscrete) && d.nf != d.n) {
    return err.set(Status::kTableDimensions,
                   "nf = %u, law %s feeds back the full state: expected n = %u", d.nf,
                   law_name(law), d.n);
  }
  if ((law == Law::kPFeedback || law == Law::kFixedFeedback) && d.nf != d.p) {
    return err.set(Status::kTableDimensions,
                   "nf = %u, law %s feeds back the outputs: expected p = %u", d.nf, law_name(law),
                   d.p);
  }
  if (law == Law::kComputedTorque) {
    const struct { const char* key; std::uint32_t v, want; } ct[] = {
        {"J", d.J, 2}, {"n", d.n, 2}, {"nf", d.nf, 2}, {"m", d.m, 1}, {"p", d.p, 1},
        {"model_size", d.k, static_cast<std::uint32_t>(kArmModelParams)}};
    for (const auto& c : ct) {
      if (c.v != c.want) {
        return err.set(Status::kTableDimensions, "%s = %u, law computed_torque expects %u", c.key,
                       c.v, c.want);
      }
    }
  }
  return Status::kOk;
}

}  // namespace

const char* law_name(Law law) {
  switch (law) {
    case Law::kLqContinuous: return "lq_continuous";
    case Law::kLqDiscrete: return "lq_discrete";
    case Law::kPFeedback: return "p_feedback";
    case Law::kFixedFeedback: return "fixed_feedback";
    case Law::kComputedTorque: return "computed_torque";
  }
  return "unknown";
}

Status Table::load_file(const char* path, const TableExpect& expect, Error& err) {
  *this = Table();
  err = Error();
  std::error_code ec;
  if (std::filesystem::is_directory(path, ec)) {
    return err.set(Status::kTableIo, "%s: is a directory, expected a table file", path);
  }
  std::FILE* f = std::fopen(path, "rb");
  if (!f) return err.set(Status::kTableIo, "%s: cannot open: %s", path, std::strerror(errno));
  struct Closer {
    std::FILE* f;
    ~Closer() { std::fclose(f); }
  } closer{f};
  // A directory opens but cannot be read: say so, rather than report its "size".
  if (std::fgetc(f) == EOF && std::ferror(f)) {
    return err.set(Status::kTableIo, "%s: cannot read: %s", path, std::strerror(errno));
  }
  // Size first, so an oversized file is refused before anything is allocated.
  if (std::fseek(f, 0, SEEK_END) != 0) {
    return err.set(Status::kTableIo, "%s: cannot seek: %s", path, std::strerror(errno));
  }
  const long end = std::ftell(f);
  if (end < 0 || std::fseek(f, 0, SEEK_SET) != 0) {
    return err.set(Status::kTableIo, "%s: cannot determine size", path);
  }
  const std::uint64_t size = static_cast<std::uint64_t>(end);
  if (size > kMaxTableBytes) {
    return err.set(Status::kTableTooLarge,
                   "%s: file has %llu bytes, this reader accepts at most %llu",
                   path, static_cast<ull>(size), static_cast<ull>(kMaxTableBytes));
  }
  std::unique_ptr<std::uint8_t[]> buf(new (std::nothrow) std::uint8_t[size ? size : 1]);
  if (!buf) {
    return err.set(Status::kTableIo, "%s: cannot allocate %llu bytes", path,
                   static_cast<ull>(size));
  }
  if (size && std::fread(buf.get(), 1, size, f) != size) {
    return err.set(Status::kTableIo, "%s: read error", path);
  }
  const Status s = load_buffer(buf.get(), static_cast<std::size_t>(size), expect, err);
  if (s != Status::kOk) {
    char detail[sizeof err.message];
    std::memcpy(detail, err.message, sizeof detail);
    err.set(s, "%s: %s", path, detail);
  }
  return s;
}

Status Table::load_buffer(const std::uint8_t* data, std::size_t size, const TableExpect& expect,
                          Error& err) {
  *this = Table();
  err = Error();
  Table t;
  const Status s = t.parse(data, size, expect, err);
  if (s == Status::kOk) *this = std::move(t);
  return s;
}

Status Table::parse(const std::uint8_t* data, std::size_t size, const TableExpect& expect,
                    Error& err) {
  if (size < kHeaderSize) {
    return err.set(Status::kTableTooSmall, "file has %zu bytes, the fixed header needs %zu", size,
                   kHeaderSize);
  }
  if (static_cast<std::uint64_t>(size) > kMaxTableBytes) {
    return err.set(Status::kTableTooLarge, "file has %zu bytes, this reader accepts at most %llu",
                   size, static_cast<ull>(kMaxTableBytes));
  }
  if (std::memcmp(data, kMagic, sizeof kMagic) != 0) {
    return err.set(Status::kTableBadMagic,
                   "magic = %02x %02x %02x %02x %02x %02x %02x %02x, expected "
                   "89 4c 51 54 0d 0a 1a 0a",
                   data[0], data[1], data[2], data[3], data[4], data[5], data[6], data[7]);
  }
  const std::uint16_t major = le16(data + 8), minor = le16(data + 10);
  if (major != kVersionMajor) {
    return err.set(Status::kTableVersion, "format version = %u.%u, this reader reads %u.x",
                   major, minor, kVersionMajor);
  }
  const std::uint32_t incompat = le32(data + 12);
  if (incompat & ~kKnownIncompatFlags) {
    return err.set(Status::kTableIncompatibleFlags,
                   "incompatible_flags = 0x%08x, unknown bits 0x%08x", incompat,
                   incompat & ~kKnownIncompatFlags);
  }
  const std::uint64_t declared = le64(data + 80);
  if (size < declared) {
    return err.set(Status::kTableTruncated, "file has %zu bytes, header says %llu", size,
                   static_cast<ull>(declared));
  }
  if (size > declared) {
    return err.set(Status::kTableSizeMismatch, "file has %zu bytes, header says %llu", size,
                   static_cast<ull>(declared));
  }
  const std::uint32_t stored_crc = le32(data + kCrcOffset);
  const std::uint32_t crc = crc32_update(crc32_update(0, data, kCrcOffset), data + kHeaderSize,
                                         size - kHeaderSize);
  if (crc != stored_crc) {
    return err.set(Status::kTableCrc, "CRC-32 = 0x%08x, computed 0x%08x", stored_crc, crc);
  }
  const std::uint8_t dtype = data[20], law_code = data[21];
  if (dtype != 1 && dtype != 2) {
    return err.set(Status::kTableBadDtype, "dtype = %u, expected 1 (float64) or 2 (float32)",
                   dtype);
  }
  if (law_code < 1 || law_code > 5) {
    return err.set(Status::kTableBadLaw, "law = %u, expected 1..5", law_code);
  }
  const Law law = static_cast<Law>(law_code);
  const double T = f64(data + 64), t0 = f64(data + 72);
  if (!(std::isfinite(T) && T > 0)) {
    return err.set(Status::kTableBadHeader, "T = %s, expected finite and > 0", Num(T).s);
  }
  if (!std::isfinite(t0)) {
    return err.set(Status::kTableBadHeader, "t0 = %s, expected finite", Num(t0).s);
  }
  const Dims d{le32(data + 24), le32(data + 28), le32(data + 32), le32(data + 36),
               le32(data + 40), le32(data + 44), le64(data + 48), le64(data + 56)};
  if (check_dims(law, d, size, err) != Status::kOk) return err.status;
  const std::uint32_t nsec = le16(data + 22);
  if (nsec < 1 || nsec > kMaxSections) {
    return err.set(Status::kTableBadHeader, "section_count = %u, expected 1..%u", nsec,
                   kMaxSections);
  }
  const std::uint64_t dir_end = kHeaderSize + std::uint64_t{nsec} * kDirEntrySize;
  if (dir_end > size) {
    return err.set(Status::kTableTruncated,
                   "section directory ends at byte %llu, file has %zu bytes",
                   static_cast<ull>(dir_end), size);
  }

  // The directory: known sections located, unknown ones (a newer minor version) skipped.
  const std::size_t item = dtype == 1 ? 8 : 4;
  std::uint64_t sec_off[kNumSec] = {0}, sec_len[kNumSec] = {0};
  bool present[kNumSec] = {false};
  std::uint32_t seen_ids[kMaxSections];
  std::uint64_t prev_end = dir_end;
  for (std::uint32_t i = 0; i < nsec; ++i) {
    const std::uint8_t* e = data + kHeaderSize + i * kDirEntrySize;
    const std::uint32_t id = le32(e), reserved = le32(e + 4);
    const std::uint64_t off = le64(e + 8), len = le64(e + 16);
    char unknown[16];
    std::snprintf(unknown, sizeof unknown, "#%u", id);
    const bool known = id >= 1 && id < static_cast<std::uint32_t>(kNumSec);
    const char* name = known ? kSecName[id] : unknown;
    if (id == 0 || reserved != 0) {
      return err.set(Status::kTableBadHeader,
                     "directory entry %u: id = %u, reserved = %u, expected id >= 1 and "
                     "reserved = 0",
                     i, id, reserved);
    }
    for (std::uint32_t j = 0; j < i; ++j) {
      if (seen_ids[j] == id) {
        return err.set(Status::kTableBadHeader, "section %s appears twice", name);
      }
    }
    seen_ids[i] = id;
    if (off % kAlign) {
      return err.set(Status::kTableMisaligned,
                     "section %s offset = %llu, expected a multiple of %llu",
                     name, static_cast<ull>(off), static_cast<ull>(kAlign));
    }
    if (off < prev_end) {
      return err.set(Status::kTableBadHeader,
                     "section %s offset = %llu, expected >= %llu (after the %s)", name,
                     static_cast<ull>(off), static_cast<ull>(prev_end),
                     i ? "previous section" : "directory");
    }
    if (off > size || len > size - off) {  // no off + len: it could wrap
      return err.set(Status::kTableTruncated,
                     "section %s [%llu, +%llu) extends past the end of the file (%zu bytes)", name,
                     static_cast<ull>(off), static_cast<ull>(len), size);
    }
    if (known && id != kProvenance && id != kPlantModel) {
      const std::uint64_t want = section_count(d, static_cast<int>(id)) * item;
      if (len != want) {
        return err.set(Status::kTableSizeMismatch, "section %s length = %llu bytes, expected %llu",
                       name, static_cast<ull>(len), static_cast<ull>(want));
      }
    }
    if (known) {
      present[id] = true;
      sec_off[id] = off;
      sec_len[id] = len;
    }
    prev_end = off + len;
  }
  if (prev_end != size) {
    return err.set(Status::kTableSizeMismatch, "sections end at byte %llu, file has %zu bytes",
                   static_cast<ull>(prev_end), size);
  }
  for (int id : {kG, kF, kKv, kR, kUff, kH, kProvenance}) {
    if (!present[id]) {
      return err.set(Status::kTableMissingSection, "section %s absent", kSecName[id]);
    }
  }
  if (present[kModel] != (d.k > 0)) {
    return err.set(Status::kTableMissingSection, "section model %s with model_size = %u",
                   present[kModel] ? "present" : "absent", d.k);
  }
  const int traj[3] = {kX, kY, kU};
  const int ntraj = present[kX] + present[kY] + present[kU];
  if (ntraj != 0 && ntraj != 3) {
    int first = 0, missing = 0;
    for (int id : traj) {
      if (present[id] && !first) first = id;
      if (!present[id] && !missing) missing = id;
    }
    return err.set(Status::kTableMissingSection, "section %s present without %s", kSecName[first],
                   kSecName[missing]);
  }

  // Provenance: UTF-8, no NUL, one JSON object.
  const std::uint8_t* prov = data + sec_off[kProvenance];
  const std::size_t prov_len = static_cast<std::size_t>(sec_len[kProvenance]);
  std::size_t bad_at = 0;
  if (!utf8_valid(prov, prov_len, bad_at)) {
    return err.set(Status::kTableBadProvenance, "provenance is not UTF-8 (byte %zu)", bad_at);
  }
  if (std::memchr(prov, 0, prov_len)) {
    return err.set(Status::kTableBadProvenance, "provenance holds a NUL byte");
  }
  switch (json_check(reinterpret_cast<const char*>(prov), prov_len)) {
    case JsonCheck::kObject: break;
    case JsonCheck::kNotJson:
      return err.set(Status::kTableBadProvenance, "provenance is not valid JSON");
    case JsonCheck::kNotObject:
      return err.set(Status::kTableBadProvenance, "provenance is not a JSON object");
    case JsonCheck::kTooDeep:
      return err.set(Status::kTableBadProvenance, "provenance nests deeper than %d levels",
                     kMaxJsonDepth);
  }

  // Plant model: printable ASCII, what the tables were computed for (compared by the host).
  if (present[kPlantModel]) {
    const std::uint8_t* pm = data + sec_off[kPlantModel];
    const std::uint64_t pm_len = sec_len[kPlantModel];
    if (pm_len > kMaxPlantModel) {
      return err.set(Status::kTableBadHeader, "section plant_model length = %llu bytes, expected <= %llu",
                     static_cast<ull>(pm_len), static_cast<ull>(kMaxPlantModel));
    }
    for (std::uint64_t i = 0; i < pm_len; ++i) {
      if (pm[i] < 0x20 || pm[i] > 0x7e) {
        return err.set(Status::kTableBadHeader,
                       "section plant_model byte %llu = 0x%02x, expected printable ASCII",
                       static_cast<ull>(i), pm[i]);
      }
    }
  }

  // Every array section converted to double; the first non-finite value (in file order) refuses.
  std::uint64_t total = 0;
  std::size_t store_off[kNumSec] = {0};
  for (int id = kG; id <= kModel; ++id) {
    if (!present[id]) continue;
    store_off[id] = static_cast<std::size_t>(total);
    total += section_count(d, id);
  }
  std::vector<double> store(static_cast<std::size_t>(total));
  for (std::uint32_t i = 0; i < nsec; ++i) {  // directory order == file order
    const std::uint32_t id = seen_ids[i];
    if (id < kG || id > kModel) continue;
    const std::uint64_t count = section_count(d, static_cast<int>(id));
    const std::uint8_t* src = data + sec_off[id];
    double* dst = store.data() + store_off[id];
    for (std::uint64_t e = 0; e < count; ++e) {
      const double v = item == 8 ? f64(src + e * 8) : f32(src + e * 4);
      if (!std::isfinite(v)) {
        std::uint64_t shape[4];
        int rank = 0;
        section_shape(d, static_cast<int>(id), shape, rank);
        std::uint64_t idx[4];
        std::uint64_t rest = e;
        for (int r = rank - 1; r >= 0; --r) {
          idx[r] = rest % shape[r];
          rest /= shape[r];
        }
        char where[96] = {0};
        int used = 0;
        for (int r = 0; r < rank; ++r) {
          used += std::snprintf(where + used, sizeof where - static_cast<std::size_t>(used),
                                r ? ", %llu" : "%llu", static_cast<ull>(idx[r]));
        }
        return err.set(Status::kTableNonFinite, "section %s element [%s] = %s", kSecName[id],
                       where, Num(v).s);
      }
      dst[e] = v;
    }
  }

  // What the controller is configured for.
  const struct { const char* key; std::uint32_t have; int want; } ex[] = {
      {"axes", d.J, expect.axes}, {"feedback", d.nf, expect.feedback},
      {"inputs", d.m, expect.inputs}, {"outputs", d.p, expect.outputs}};
  for (const auto& c : ex) {
    if (c.want != 0 && static_cast<std::int64_t>(c.have) != c.want) {
      return err.set(Status::kTableExpectMismatch, "%s = %u, controller configured for %d", c.key,
                     c.have, c.want);
    }
  }
  if (expect.period != 0.0 && !(std::fabs(T - expect.period) <= 1e-9 * std::fabs(expect.period))) {
    return err.set(Status::kTablePeriodMismatch, "T = %s s, controller period %s s (%s Hz)",
                   Num(T, 17).s, Num(expect.period, 17).s, Num(1.0 / expect.period).s);
  }
  if (expect.need_trajectory && ntraj == 0) {
    return err.set(Status::kTableMissingSection,
                   "controller needs the predicted trajectory (y_opt), table has none");
  }

  // Keep.
  law_ = law;
  axes_ = static_cast<int>(d.J);
  states_ = static_cast<int>(d.n);
  feedback_ = static_cast<int>(d.nf);
  inputs_ = static_cast<int>(d.m);
  outputs_ = static_cast<int>(d.p);
  model_size_ = static_cast<int>(d.k);
  samples_ = static_cast<std::int64_t>(d.N);
  period_ = T;
  t0_ = t0;
  per_sample_gains_ = d.Ng > 1;
  has_trajectory_ = ntraj == 3;
  float32_ = dtype == 2;
  crc_ = crc;
  const char* prov_text = reinterpret_cast<const char*>(prov);
  provenance_.assign(prov_text, prov_text + prov_len);
  provenance_.push_back('\0');
  if (present[kPlantModel]) {
    const char* pm = reinterpret_cast<const char*>(data + sec_off[kPlantModel]);
    plant_model_.assign(pm, pm + sec_len[kPlantModel]);
    plant_model_.push_back('\0');
  }
  data_ = std::move(store);
  off_G_ = store_off[kG];
  off_F_ = store_off[kF];
  off_Kv_ = store_off[kKv];
  off_r_ = store_off[kR];
  off_uff_ = store_off[kUff];
  off_h_ = store_off[kH];
  off_x_ = store_off[kX];
  off_y_ = store_off[kY];
  off_u_ = store_off[kU];
  off_model_ = store_off[kModel];
  return Status::kOk;
}

const double* Table::G(std::int64_t k) const {
  const std::size_t row = static_cast<std::size_t>(axes_ * inputs_ * feedback_);
  return data_.data() + off_G_ + (per_sample_gains_ ? static_cast<std::size_t>(k) * row : 0);
}
const double* Table::F() const { return data_.data() + off_F_; }
const double* Table::Kv() const { return data_.data() + off_Kv_; }
const double* Table::r(std::int64_t k) const {
  return data_.data() + off_r_ + static_cast<std::size_t>(k * axes_ * outputs_);
}
const double* Table::u_ff(std::int64_t k) const {
  return data_.data() + off_uff_ + static_cast<std::size_t>(k * axes_ * inputs_);
}
const double* Table::h(std::int64_t k) const {
  return data_.data() + off_h_ + static_cast<std::size_t>(k * axes_ * states_);
}
const double* Table::x_opt(std::int64_t k) const {
  return data_.data() + off_x_ + static_cast<std::size_t>(k * axes_ * states_);
}
const double* Table::y_opt(std::int64_t k) const {
  return data_.data() + off_y_ + static_cast<std::size_t>(k * axes_ * outputs_);
}
const double* Table::u_opt(std::int64_t k) const {
  return data_.data() + off_u_ + static_cast<std::size_t>(k * axes_ * inputs_);
}
const double* Table::model() const { return data_.data() + off_model_; }

}  // namespace lqtrack
