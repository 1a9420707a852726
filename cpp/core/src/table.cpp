// The table reader (docs/table-format.md), the only one: the controller, `lqtrack-controller
// --check` and Python (through the bindings) all validate with it. Checks run in the documented
// order -- header, directory, sections -- each with its own Status and a message naming the
// field, the value found and the value expected. The header is checked before the CRC pass
// reads the rest of the buffer, so a mapped file with a bad magic costs one page.
#include "lqtrack/table.hpp"

#include <cmath>
#include <cstdio>
#include <cstring>
#include <initializer_list>

#include "lqtrack/crc32.hpp"
#include "lqtrack/json_check.hpp"
#include "lqtrack/types.hpp"
#include "lqtrack/urdf_table.hpp"

namespace lqtrack {
namespace {

constexpr std::uint8_t kMagic[8] = {0x89, 'L', 'Q', 'T', '\r', '\n', 0x1a, '\n'};
constexpr std::uint16_t kVersionMajor = 1;
// Format 1.2: bit 0 = compact (no h, y_opt may stand alone, a gain segment G_seg); bit 3 =
// the estimator sections (laws 8, 9).
constexpr std::uint32_t kFlagCompact = 1u << 0;
constexpr std::uint32_t kKnownIncompatFlags = kFlagCompact | kIncompatEstimator;
constexpr std::size_t kHeaderSize = 128;
constexpr std::size_t kCrcOffset = 124;
constexpr std::size_t kDirEntrySize = 24;
constexpr std::uint32_t kMaxSections = 32;
constexpr std::uint64_t kAlign = 64;
constexpr std::uint32_t kMaxModel = 64;

constexpr int kG = Table::kG, kF = Table::kF, kKv = Table::kKv, kR = Table::kR,
              kUff = Table::kUff, kH = Table::kH, kX = Table::kX, kY = Table::kY,
              kU = Table::kU, kModel = Table::kModel, kProvenance = Table::kProvenance,
              kPlantModel = Table::kPlantModel, kKernel = Table::kKernel,
              kPreviewInfo = Table::kPreviewInfo, kGSeg = Table::kGSeg,
              kNumSec = Table::kNumSections;
constexpr int kEstModel = Table::kEstModel, kEstGain = Table::kEstGain,
              kEstPeriod = Table::kEstPeriod, kUrdfModel = Table::kUrdfModel;
// Ids this reader knows have a name; the others (16-18 here) are skipped as unknown.
const char* const kSecName[kNumSec] = {"",      "G",     "F",     "Kv",    "r",
                                       "u_ff",  "h",     "x_opt", "y_opt", "u_opt",
                                       "model", "provenance", "plant_model", "kernel", "preview",
                                       "G_seg", "", "", "", "est_model", "est_gain", "est_period",
                                       "urdf_model"};
bool known_id(std::uint32_t id) {
  return id >= 1 && id < static_cast<std::uint32_t>(kNumSec) && kSecName[id][0] != '\0';
}
bool estimated(Law law) { return law == Law::kLqEstimated || law == Law::kPEstimated; }
// Longest plant_model text (the canonical plant description, docs/table-format.md).
constexpr std::uint64_t kMaxPlantModel = 1024;
// The preview section: tolerance, window needed, decay, always float64 (docs/table-format.md).
constexpr std::uint64_t kPreviewInfoBytes = 3 * 8;
constexpr std::uint8_t kLastLaw = 10;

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
  std::uint64_t L = 0;  // kernel rows (kPreview), from the kernel section's length
  std::uint64_t Ns = 0;  // gain segment rows (compact), from G_seg's length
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
    case kKernel: set({d.L, J, m, p}); break;
    case kPreviewInfo: set({3}); break;
    case kGSeg: set({d.Ns, J, m, nf}); break;
    case kEstModel: set({J, n + p, n + m}); break;
    case kEstGain: set({J, n, p}); break;
    case kEstPeriod: set({1}); break;
    case kUrdfModel: set({static_cast<std::uint64_t>(urdf_model_values(static_cast<int>(d.k) - kUrdfLawParams))}); break;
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
  if ((law == Law::kLqContinuous || law == Law::kLqDiscrete || law == Law::kLqEstimated ||
       law == Law::kConstrained) &&
      d.nf != d.n) {
    return err.set(Status::kTableDimensions,
                   "nf = %u, law %s feeds back the full state: expected n = %u", d.nf,
                   law_name(law), d.n);
  }
  if ((law == Law::kPFeedback || law == Law::kFixedFeedback || law == Law::kPEstimated) &&
      d.nf != d.p) {
    return err.set(Status::kTableDimensions,
                   "nf = %u, law %s feeds back the outputs: expected p = %u", d.nf, law_name(law),
                   d.p);
  }
  if (law == Law::kPreview) {
    if (d.nf != d.n && d.nf != d.p) {
      return err.set(Status::kTableDimensions,
                     "nf = %u, law preview feeds back the state (n = %u) or the outputs (p = %u)",
                     d.nf, d.n, d.p);
    }
    if (d.Ng != 1) {
      return err.set(Status::kTableDimensions, "Ng = %llu, law preview needs constant gains (1)",
                     static_cast<ull>(d.Ng));
    }
  }
  if (law == Law::kUrdfTorque) {
    const std::uint32_t lo = kUrdfLawParams + 1, hi = kUrdfLawParams + kMaxUrdfJoints;
    const struct { const char* key; std::uint32_t v; } want[] = {
        {"n", d.n}, {"nf", d.nf}, {"m", d.m}, {"p", d.p}};
    for (const auto& c : want) {
      if (c.v != (c.key[0] == 'm' || c.key[0] == 'p' ? 1u : 2u)) {
        return err.set(Status::kTableDimensions, "%s = %u, law urdf_torque expects %u", c.key, c.v,
                       c.key[0] == 'm' || c.key[0] == 'p' ? 1u : 2u);
      }
    }
    if (d.k < lo || d.k > hi) {
      return err.set(Status::kTableDimensions,
                     "model_size = %u, law urdf_torque expects %u + joints (1..%d): %u..%u", d.k,
                     static_cast<std::uint32_t>(kUrdfLawParams), kMaxUrdfJoints, lo, hi);
    }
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
    case Law::kPreview: return "preview";
    case Law::kConstrained: return "constrained";
    case Law::kLqEstimated: return "lq_estimated";
    case Law::kPEstimated: return "p_estimated";
    case Law::kUrdfTorque: return "urdf_torque";
  }
  return "unknown";
}

// The fixed header's fields once checks #1-#12 have passed.
struct Table::Header {
  Law law = Law::kPFeedback;
  std::uint8_t dtype = 0;
  std::uint16_t major = 0, minor = 0;
  std::uint32_t compat = 0, incompat = 0, nsec = 0, crc = 0;
  double T = 0.0, t0 = 0.0;
  Dims d{};
  std::size_t item() const { return dtype == 1 ? 8 : 4; }
};

// Where each known section lies, once checks #13-#16 have passed.
struct Table::Directory {
  std::uint64_t off[kNumSec] = {0}, len[kNumSec] = {0};
  bool present[kNumSec] = {false};
  std::uint32_t ids[kMaxSections] = {0};  // in directory (== file) order
  int ntraj = 0;
  std::uint64_t L = 0;   // kernel rows
  std::uint64_t Ns = 0;  // gain segment rows
};

namespace {

// Checks #18: the first non-finite value of a section, with its index, refuses.
Status check_finite(const std::uint8_t* src, bool f32, const Dims& d, int id, Error& err) {
  const std::uint64_t count = section_count(d, id);
  std::uint64_t e = 0;
  double v = 0.0;
  for (; e < count; ++e) {
    v = f32 ? static_cast<double>(load_le_f32(src + e * 4)) : load_le_f64(src + e * 8);
    if (!std::isfinite(v)) break;
  }
  if (e == count) return Status::kOk;
  std::uint64_t shape[4];
  int rank = 0;
  section_shape(d, id, shape, rank);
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
  return err.set(Status::kTableNonFinite, "section %s element [%s] = %s", kSecName[id], where,
                 Num(v).s);
}

Status check_provenance(const std::uint8_t* prov, std::size_t len, Error& err) {
  std::size_t bad_at = 0;
  if (!utf8_valid(prov, len, bad_at)) {
    return err.set(Status::kTableBadProvenance, "provenance is not UTF-8 (byte %zu)", bad_at);
  }
  if (std::memchr(prov, 0, len)) {
    return err.set(Status::kTableBadProvenance, "provenance holds a NUL byte");
  }
  switch (json_check(reinterpret_cast<const char*>(prov), len, &bad_at)) {
    case JsonCheck::kObject: return Status::kOk;
    case JsonCheck::kNotJson:
      return err.set(Status::kTableBadProvenance, "provenance is not valid JSON");
    case JsonCheck::kNotObject:
      return err.set(Status::kTableBadProvenance, "provenance is not a JSON object");
    case JsonCheck::kTooDeep:
      return err.set(Status::kTableBadProvenance, "provenance nests deeper than %d levels",
                     kMaxJsonDepth);
    case JsonCheck::kLoneSurrogate:
      return err.set(Status::kTableBadProvenance,
                     "provenance has a lone UTF-16 surrogate escape at byte %zu", bad_at);
  }
  return Status::kOk;
}

Status check_plant_model(const std::uint8_t* pm, std::uint64_t len, Error& err) {
  if (len > kMaxPlantModel) {
    return err.set(Status::kTableBadHeader,
                   "section plant_model length = %llu bytes, expected <= %llu",
                   static_cast<ull>(len), static_cast<ull>(kMaxPlantModel));
  }
  for (std::uint64_t i = 0; i < len; ++i) {
    if (pm[i] < 0x20 || pm[i] > 0x7e) {
      return err.set(Status::kTableBadHeader,
                     "section plant_model byte %llu = 0x%02x, expected printable ASCII",
                     static_cast<ull>(i), pm[i]);
    }
  }
  return Status::kOk;
}

// Checks #18 for the preview section: tolerance in (0, 1), the window the 1e-9 bound needs in
// [1, L] (a whole number), decay finite and >= 0; always float64.
Status check_preview_info(const std::uint8_t* p, const Dims& d, Error& err) {
  if (check_finite(p, false, d, kPreviewInfo, err) != Status::kOk) return err.status;
  const double tol = load_le_f64(p), window = load_le_f64(p + 8), decay = load_le_f64(p + 16);
  if (!(tol > 0.0 && tol < 1.0)) {
    return err.set(Status::kTableBadHeader, "preview tolerance = %s, expected 0 < tol < 1", Num(tol).s);
  }
  if (!(window >= 1.0 && window <= static_cast<double>(d.L) && window == std::floor(window))) {
    return err.set(Status::kTableBadHeader, "preview window = %s, expected a whole number 1..%llu",
                   Num(window).s, static_cast<ull>(d.L));
  }
  if (!(decay >= 0.0)) {
    return err.set(Status::kTableBadHeader, "preview decay = %s, expected >= 0", Num(decay).s);
  }
  return Status::kOk;
}

}  // namespace

// Checks #1-#12: sizes, identification, CRC (the one pass over the whole buffer, run only once
// the identification is good), then the header's values.
Status Table::parse_header(const std::uint8_t* data, std::size_t size, Header& h, Error& err) {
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
  h.major = le16(data + 8);
  h.minor = le16(data + 10);
  if (h.major != kVersionMajor) {
    return err.set(Status::kTableVersion, "format version = %u.%u, this reader reads %u.x",
                   h.major, h.minor, kVersionMajor);
  }
  const std::uint32_t incompat = le32(data + 12);
  h.incompat = incompat;
  if (incompat & ~kKnownIncompatFlags) {
    return err.set(Status::kTableIncompatibleFlags,
                   "incompatible_flags = 0x%08x, unknown bits 0x%08x", incompat,
                   incompat & ~kKnownIncompatFlags);
  }
  const std::uint64_t declared = le64(data + 80);
  if (size != declared) {
    return err.set(size < declared ? Status::kTableTruncated : Status::kTableSizeMismatch,
                   "file has %zu bytes, header says %llu", size, static_cast<ull>(declared));
  }
  const std::uint32_t stored_crc = le32(data + kCrcOffset);
  h.crc = crc32_update(crc32_update(0, data, kCrcOffset), data + kHeaderSize,
                       size - kHeaderSize);
  if (h.crc != stored_crc) {
    return err.set(Status::kTableCrc, "CRC-32 = 0x%08x, computed 0x%08x", stored_crc, h.crc);
  }
  h.compat = le32(data + 16);
  h.incompat = incompat;
  h.dtype = data[20];
  const std::uint8_t law_code = data[21];
  if (h.dtype != 1 && h.dtype != 2) {
    return err.set(Status::kTableBadDtype, "dtype = %u, expected 1 (float64) or 2 (float32)",
                   h.dtype);
  }
  if (law_code < 1 || law_code > kLastLaw) {
    return err.set(Status::kTableBadLaw, "law = %u, expected 1..%u", law_code, kLastLaw);
  }
  h.law = static_cast<Law>(law_code);
  h.T = load_le_f64(data + 64);
  h.t0 = load_le_f64(data + 72);
  if (!(std::isfinite(h.T) && h.T > 0)) {
    return err.set(Status::kTableBadHeader, "T = %s, expected finite and > 0", Num(h.T).s);
  }
  if (!std::isfinite(h.t0)) {
    return err.set(Status::kTableBadHeader, "t0 = %s, expected finite", Num(h.t0).s);
  }
  h.d = Dims{le32(data + 24), le32(data + 28), le32(data + 32), le32(data + 36),
             le32(data + 40), le32(data + 44), le64(data + 48), le64(data + 56)};
  if (check_dims(h.law, h.d, size, err) != Status::kOk) return err.status;
  h.nsec = le16(data + 22);
  return Status::kOk;
}

// Checks #13-#16: the directory's extent, each entry, and which sections are present.
Status Table::parse_directory(const std::uint8_t* data, std::size_t size, const Header& h,
                              Directory& dir, Error& err) {
  if (h.nsec < 1 || h.nsec > kMaxSections) {
    return err.set(Status::kTableBadHeader, "section_count = %u, expected 1..%u", h.nsec,
                   kMaxSections);
  }
  const std::uint64_t dir_end = kHeaderSize + std::uint64_t{h.nsec} * kDirEntrySize;
  if (dir_end > size) {
    return err.set(Status::kTableTruncated,
                   "section directory ends at byte %llu, file has %zu bytes",
                   static_cast<ull>(dir_end), size);
  }
  std::uint64_t prev_end = dir_end;
  for (std::uint32_t i = 0; i < h.nsec; ++i) {
    const std::uint8_t* e = data + kHeaderSize + i * kDirEntrySize;
    const std::uint32_t id = le32(e), reserved = le32(e + 4);
    const std::uint64_t off = le64(e + 8), len = le64(e + 16);
    char unknown[16];
    std::snprintf(unknown, sizeof unknown, "#%u", id);
    const bool known = known_id(id);
    const char* name = known ? kSecName[id] : unknown;
    if (id == 0 || reserved != 0) {
      return err.set(Status::kTableBadHeader,
                     "directory entry %u: id = %u, reserved = %u, expected id >= 1 and "
                     "reserved = 0",
                     i, id, reserved);
    }
    for (std::uint32_t j = 0; j < i; ++j) {
      if (dir.ids[j] == id) return err.set(Status::kTableBadHeader, "section %s appears twice", name);
    }
    dir.ids[i] = id;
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
    if (id == kKernel) {
      const std::uint64_t row = std::uint64_t{h.d.J} * h.d.m * h.d.p * h.item();
      if (len == 0 || len % row != 0 || len / row > static_cast<std::uint64_t>(kMaxPreview)) {
        return err.set(Status::kTableSizeMismatch,
                       "section kernel length = %llu bytes, expected 1..%lld rows of %llu bytes",
                       static_cast<ull>(len), static_cast<long long>(kMaxPreview),
                       static_cast<ull>(row));
      }
      dir.L = len / row;
    } else if (id == kGSeg) {
      const std::uint64_t row = std::uint64_t{h.d.J} * h.d.m * h.d.nf * h.item();
      if (!(h.incompat & kFlagCompact) || h.d.Ng != 1) {
        return err.set(Status::kTableBadHeader,
                       "section G_seg needs a compact table (incompat bit 0) with Ng = 1");
      }
      if (len == 0 || len % row != 0 || len / row > h.d.N) {
        return err.set(Status::kTableSizeMismatch,
                       "section G_seg length = %llu bytes, expected 1..%llu rows of %llu bytes",
                       static_cast<ull>(len), static_cast<ull>(h.d.N), static_cast<ull>(row));
      }
      dir.Ns = len / row;
    } else if (id == kPreviewInfo) {
      if (len != kPreviewInfoBytes) {
        return err.set(Status::kTableSizeMismatch, "section preview length = %llu bytes, expected %llu",
                       static_cast<ull>(len), static_cast<ull>(kPreviewInfoBytes));
      }
    } else if (id == kUrdfModel) {
      // always float64, whatever the dtype: the arm's geometry and inertias at full precision
      if (h.law != Law::kUrdfTorque) {
        return err.set(Status::kTableBadHeader, "section urdf_model present in a law %s table",
                       law_name(h.law));
      }
      const std::uint64_t want = section_count(h.d, kUrdfModel) * 8;
      if (len != want) {
        return err.set(Status::kTableSizeMismatch,
                       "section urdf_model length = %llu bytes, expected %llu (float64, %u joints "
                       "from model_size = %u)",
                       static_cast<ull>(len), static_cast<ull>(want), h.d.k - kUrdfLawParams, h.d.k);
      }
    } else if (known && id != kProvenance && id != kPlantModel) {
      const std::uint64_t want = section_count(h.d, static_cast<int>(id)) * h.item();
      if (len != want) {
        return err.set(Status::kTableSizeMismatch, "section %s length = %llu bytes, expected %llu",
                       name, static_cast<ull>(len), static_cast<ull>(want));
      }
    }
    if (known) {
      dir.present[id] = true;
      dir.off[id] = off;
      dir.len[id] = len;
    }
    prev_end = off + len;
  }
  if (prev_end != size) {
    return err.set(Status::kTableSizeMismatch, "sections end at byte %llu, file has %zu bytes",
                   static_cast<ull>(prev_end), size);
  }
  const bool preview = h.law == Law::kPreview;
  const bool constrained = h.law == Law::kConstrained;
  for (int id : {kG, kF, kKv, kR, kUff, kH, kX, kU, kProvenance, kKernel, kPreviewInfo}) {
    // a preview table computes u_ff on line: no u_ff or h, but its kernel and parameters;
    // the constrained law runs about x_opt, u_opt and has no h
    const bool compact = (h.incompat & kFlagCompact) != 0;
    const bool needed = id == kH ? !preview && !compact && !constrained
                        : id == kUff ? !preview
                        : (id == kX || id == kU) ? constrained
                        : (id == kKernel || id == kPreviewInfo) ? preview : true;
    if (needed && !dir.present[id]) {
      return err.set(Status::kTableMissingSection, "section %s absent", kSecName[id]);
    }
    if (!needed && dir.present[id] && (id == kKernel || id == kPreviewInfo)) {
      return err.set(Status::kTableBadHeader, "section %s present in a law %s table", kSecName[id],
                     law_name(h.law));
    }
  }
  if (h.law == Law::kUrdfTorque && !dir.present[kUrdfModel]) {
    return err.set(Status::kTableMissingSection, "section urdf_model absent with law urdf_torque");
  }
  if (dir.present[kModel] != (h.d.k > 0)) {
    return err.set(Status::kTableMissingSection, "section model %s with model_size = %u",
                   dir.present[kModel] ? "present" : "absent", h.d.k);
  }
  // The estimator: laws 8 and 9 need all three sections and incompat bit 3; no other law has
  // them (an older reader must refuse such a file, not run it without its filter).
  const bool est_law = estimated(h.law), est_bit = (h.incompat & kIncompatEstimator) != 0;
  for (int id : {kEstModel, kEstGain, kEstPeriod}) {
    if (dir.present[id] != est_law) {
      return err.set(Status::kTableMissingSection, "section %s %s with law %s", kSecName[id],
                     est_law ? "absent" : "present", law_name(h.law));
    }
  }
  if (est_bit != est_law) {
    return err.set(Status::kTableIncompatibleFlags,
                   "incompatible_flags bit 3 (estimator) is %s with law %s", est_bit ? "set" : "clear",
                   law_name(h.law));
  }
  dir.ntraj = dir.present[kX] + dir.present[kY] + dir.present[kU];
  // a compact table may keep only y_opt, what the watchdog reads
  const bool y_alone = (h.incompat & kFlagCompact) && dir.ntraj == 1 && dir.present[kY];
  if (dir.ntraj != 0 && dir.ntraj != 3 && !y_alone) {
    int first = 0, missing = 0;
    for (int id : {kX, kY, kU}) {
      if (dir.present[id] && !first) first = id;
      if (!dir.present[id] && !missing) missing = id;
    }
    return err.set(Status::kTableMissingSection, "section %s present without %s", kSecName[first],
                   kSecName[missing]);
  }
  return Status::kOk;
}

// Checks #17-#18: provenance, plant model, then every value's finiteness in file order. The
// values are read in place; nothing is converted or kept.
Status Table::check_sections(const std::uint8_t* data, const Header& h, const Directory& dir,
                             Error& err) {
  if (check_provenance(data + dir.off[kProvenance],
                       static_cast<std::size_t>(dir.len[kProvenance]), err) != Status::kOk) {
    return err.status;
  }
  if (dir.present[kPlantModel] &&
      check_plant_model(data + dir.off[kPlantModel], dir.len[kPlantModel], err) != Status::kOk) {
    return err.status;
  }
  Dims d = h.d;
  d.L = dir.L;
  d.Ns = dir.Ns;
  for (std::uint32_t i = 0; i < h.nsec; ++i) {
    const std::uint32_t id = dir.ids[i];
    const bool array = (id >= static_cast<std::uint32_t>(kG) && id <= static_cast<std::uint32_t>(kModel)) ||
                       id == static_cast<std::uint32_t>(kKernel) ||
                       id == static_cast<std::uint32_t>(kGSeg) ||
                       (id >= static_cast<std::uint32_t>(kEstModel) && id <= static_cast<std::uint32_t>(kEstPeriod));
    if (!array) continue;
    if (check_finite(data + dir.off[id], h.dtype == 2, d, static_cast<int>(id), err) !=
        Status::kOk) {
      return err.status;
    }
  }
  if (dir.present[kPreviewInfo]) return check_preview_info(data + dir.off[kPreviewInfo], d, err);
  return check_urdf(data, h, dir, err);
}

// After #18, for law 10: the arm (finite, then urdf_model_read's checks) and the law's
// parameters against it.
Status Table::check_urdf(const std::uint8_t* data, const Header& h, const Directory& dir,
                         Error& err) {
  if (!dir.present[kUrdfModel]) return Status::kOk;
  if (check_finite(data + dir.off[kUrdfModel], false, h.d, kUrdfModel, err) != Status::kOk) {
    return err.status;
  }
  UrdfModel arm;
  UrdfLaw law;
  return urdf_from_table(TableRow(data + dir.off[kUrdfModel], false),
                         static_cast<std::int64_t>(section_count(h.d, kUrdfModel)),
                         TableRow(data + dir.off[kModel], h.dtype == 2), static_cast<int>(h.d.k),
                         static_cast<int>(h.d.J), arm, law, err);
}

// After #18, for laws 8 and 9: the card period divides T, and the model has no feedthrough.
Status Table::check_estimator(const std::uint8_t* data, const Header& h, const Directory& dir,
                              int& steps, double& Te, Error& err) {
  steps = 0;
  Te = 0.0;
  if (!dir.present[kEstPeriod]) return Status::kOk;
  const bool f32 = h.dtype == 2;
  const auto at = [&](int id, std::uint64_t e) {
    const std::uint8_t* p = data + dir.off[id];
    return f32 ? static_cast<double>(load_le_f32(p + e * 4)) : load_le_f64(p + e * 8);
  };
  Te = at(kEstPeriod, 0);
  const double ratio = h.T / Te;
  const double whole = std::round(ratio);
  const double tol = f32 ? 1e-6 : 1e-9;  // est_period rounded to float32 in a float32 file
  if (!(Te > 0.0) || !(whole >= 1.0 && whole <= kMaxEstimatorSteps) ||
      std::fabs(ratio - whole) > tol * whole) {
    return err.set(Status::kTableDimensions,
                   "est_period = %s s, expected T / est_period an integer 1..%d (T = %s s)", Num(Te, 17).s,
                   kMaxEstimatorSteps, Num(h.T, 17).s);
  }
  steps = static_cast<int>(whole);
  const std::uint64_t n = h.d.n, m = h.d.m, p = h.d.p;
  for (std::uint64_t j = 0; j < h.d.J; ++j) {
    for (std::uint64_t i = n; i < n + p; ++i) {
      for (std::uint64_t c = n; c < n + m; ++c) {
        const double v = at(kEstModel, (j * (n + p) + i) * (n + m) + c);
        if (v != 0.0) {
          return err.set(Status::kTableDimensions,
                         "section est_model element [%llu, %llu, %llu] = %s, expected 0 (no feedthrough)",
                         static_cast<ull>(j), static_cast<ull>(i), static_cast<ull>(c), Num(v).s);
        }
      }
    }
  }
  return Status::kOk;
}

Status Table::check_expect(const TableExpect& expect, Error& err) const {
  const struct { const char* key; int have; int want; } ex[] = {
      {"axes", axes_, expect.axes}, {"feedback", feedback_, expect.feedback},
      {"inputs", inputs_, expect.inputs}, {"outputs", outputs_, expect.outputs}};
  for (const auto& c : ex) {
    if (c.want != 0 && c.have != c.want) {
      return err.set(Status::kTableExpectMismatch, "%s = %d, controller configured for %d", c.key,
                     c.have, c.want);
    }
  }
  if (expect.period != 0.0 &&
      !(std::fabs(period_ - expect.period) <= 1e-9 * std::fabs(expect.period))) {
    return err.set(Status::kTablePeriodMismatch, "T = %s s, controller period %s s (%s Hz)",
                   Num(period_, 17).s, Num(expect.period, 17).s, Num(1.0 / expect.period).s);
  }
  if (expect.need_trajectory && !has_trajectory_) {
    return err.set(Status::kTableMissingSection,
                   "controller needs the predicted trajectory (y_opt), table has none");
  }
  return Status::kOk;
}

Status Table::load_buffer(const std::uint8_t* data, std::size_t size, const TableExpect& expect,
                          Error& err) {
  *this = Table();
  err = Error();
  Header h;
  Directory dir;
  if (parse_header(data, size, h, err) != Status::kOk ||
      parse_directory(data, size, h, dir, err) != Status::kOk ||
      check_sections(data, h, dir, err) != Status::kOk) {
    return err.status;
  }
  int est_steps = 0;
  double est_period = 0.0;
  if (check_estimator(data, h, dir, est_steps, est_period, err) != Status::kOk) return err.status;
  Table t;
  t.law_ = h.law;
  t.axes_ = static_cast<int>(h.d.J);
  t.states_ = static_cast<int>(h.d.n);
  t.feedback_ = static_cast<int>(h.d.nf);
  t.inputs_ = static_cast<int>(h.d.m);
  t.outputs_ = static_cast<int>(h.d.p);
  t.model_size_ = static_cast<int>(h.d.k);
  t.samples_ = static_cast<std::int64_t>(h.d.N);
  t.period_ = h.T;
  t.t0_ = h.t0;
  t.est_steps_ = est_steps;
  t.est_period_ = est_period;
  t.per_sample_gains_ = h.d.Ng > 1;
  t.has_trajectory_ = dir.present[kY];
  t.compact_ = (h.incompat & kFlagCompact) != 0;
  t.seg_rows_ = static_cast<std::int64_t>(dir.Ns);
  t.float32_ = h.dtype == 2;
  t.crc_ = h.crc;
  t.compat_flags_ = h.compat;
  t.version_major_ = h.major;
  t.version_minor_ = h.minor;
  t.size_ = size;
  const char* text = reinterpret_cast<const char*>(data);
  t.provenance_ = std::string_view(text + dir.off[kProvenance],
                                   static_cast<std::size_t>(dir.len[kProvenance]));
  if (dir.present[kPlantModel]) {
    t.plant_model_ = std::string_view(text + dir.off[kPlantModel],
                                      static_cast<std::size_t>(dir.len[kPlantModel]));
  }
  t.preview_rows_ = static_cast<std::int64_t>(dir.L);
  t.urdf_values_ = dir.present[kUrdfModel] ? static_cast<std::int64_t>(section_count(h.d, kUrdfModel)) : 0;
  if (dir.present[kPreviewInfo]) {
    for (int i = 0; i < 3; ++i) t.preview_[i] = load_le_f64(data + dir.off[kPreviewInfo] + 8 * i);
  }
  t.data_ = data;
  for (int id = 0; id < kNumSec; ++id) t.off_[id] = static_cast<std::size_t>(dir.off[id]);
  if (t.check_expect(expect, err) != Status::kOk) return err.status;
  *this = t;
  return Status::kOk;
}

TableRow Table::G(std::int64_t k) const {
  const std::int64_t width = std::int64_t{axes_} * inputs_ * feedback_;
  if (seg_rows_ > 0 && k >= samples_ - seg_rows_) return row(kGSeg, k - (samples_ - seg_rows_), width);
  return row(kG, per_sample_gains_ ? k : 0, width);
}
TableRow Table::F() const { return row(kF, 0, 0); }
TableRow Table::Kv() const { return row(kKv, 0, 0); }
TableRow Table::r(std::int64_t k) const { return row(kR, k, std::int64_t{axes_} * outputs_); }
TableRow Table::u_ff(std::int64_t k) const { return row(kUff, k, std::int64_t{axes_} * inputs_); }
TableRow Table::h(std::int64_t k) const { return row(kH, k, std::int64_t{axes_} * states_); }
TableRow Table::x_opt(std::int64_t k) const { return row(kX, k, std::int64_t{axes_} * states_); }
TableRow Table::y_opt(std::int64_t k) const { return row(kY, k, std::int64_t{axes_} * outputs_); }
TableRow Table::u_opt(std::int64_t k) const { return row(kU, k, std::int64_t{axes_} * inputs_); }
TableRow Table::model() const { return row(kModel, 0, 0); }
TableRow Table::kernel(std::int64_t i) const {
  return row(kKernel, i, std::int64_t{axes_} * inputs_ * outputs_);
}

}  // namespace lqtrack
