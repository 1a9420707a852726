// The table reader from C++: CRC-32 check value, the view's accessor layout in both element
// types, the host loader's refusals, check_table_file's verdicts and the provenance validator
// (run under ASan+UBSan by tests/test_cpp_unit.py). The tables are written at test time by the
// Python writer (lqtrack.tables.write_tables) into $LQTRACK_TABLE_FIXTURES; the values they
// hold are given in tests/test_cpp_unit.py.
#include <sys/stat.h>
#include <unistd.h>

#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <string>
#include <vector>

#include "check.hpp"
#include "lqtrack/crc32.hpp"
#include "lqtrack/json_check.hpp"
#include "lqtrack/table.hpp"
#include "lqtrack/table_check.hpp"
#include "lqtrack/table_file.hpp"

namespace {

using lqtrack::test::check;
using lqtrack::test::check_msg;

std::string fixture(const char* name) {
  const char* dir = std::getenv("LQTRACK_TABLE_FIXTURES");
  return std::string(dir ? dir : ".") + "/" + name;
}

std::vector<std::uint8_t> read_all(const std::string& path) {
  std::vector<std::uint8_t> b;
  std::FILE* f = std::fopen(path.c_str(), "rb");
  if (!f) return b;
  std::uint8_t buf[4096];
  std::size_t n;
  while ((n = std::fread(buf, 1, sizeof buf, f)) > 0) b.insert(b.end(), buf, buf + n);
  std::fclose(f);
  return b;
}

std::string slurp(std::FILE* f) {
  std::rewind(f);
  std::string s;
  char buf[512];
  std::size_t n;
  while ((n = std::fread(buf, 1, sizeof buf, f)) > 0) s.append(buf, n);
  return s;
}

void test_crc_check_value() {
  // The CRC-32 catalogue's check value of "123456789" (zlib.crc32(b"123456789")).
  const char* s = "123456789";
  check(lqtrack::crc32_update(0, reinterpret_cast<const std::uint8_t*>(s), 9) == 0xCBF43926u,
        "crc32 check value");
  const auto* p = reinterpret_cast<const std::uint8_t*>(s);
  check(lqtrack::crc32_update(lqtrack::crc32_update(0, p, 4), p + 4, 5) == 0xCBF43926u,
        "crc32 chaining");
}

// layout.lqt / layout32.lqt: fixed_feedback, J = 2, n = 3, N = 4, per-sample gains; values
// encode (array, k, j, i): G = 100k + 10j, r = 1000 + .., u_ff = 2000 + .., h = 3000 + .. + i.
void check_layout(const lqtrack::Table& t, bool float32, const char* what) {
  check(t.loaded() && t.per_sample_gains() && !t.has_trajectory() && t.samples() == 4, what);
  check(t.stored_as_float32() == float32 && t.G(0).float32() == float32, "element type kept");
  check(t.G(2)[1] == 210 && t.r(3)[0] == 1300 && t.u_ff(1)[1] == 2110, "row accessors");
  check(t.h(2)[1 * 3 + 2] == 3212 && t.F()[1] == 8 && t.Kv()[0] == 9, "axis-major rows");
  check((t.G(3) + 1)[0] == 310 && (t.r(0) + 1)[0] == 1010, "row offsets");
  check(t.provenance() == "{\"tool\": \"cpp test\"}", "provenance text");
  check(t.plant_model().empty(), "no plant model");
}

void test_view_over_a_buffer() {
  for (const char* name : {"layout.lqt", "layout32.lqt"}) {
    const bool f32 = std::strcmp(name, "layout32.lqt") == 0;
    auto bytes = read_all(fixture(name));
    check(!bytes.empty(), name);
    lqtrack::Table t;
    lqtrack::Error err;
    check(t.load_buffer(bytes.data(), bytes.size(), {}, err) == lqtrack::Status::kOk, err.message);
    check_layout(t, f32, name);
    // The view reads the buffer, it does not copy it: a G value patched in place shows (the
    // patch is made after validation, as no file would be).
    const std::size_t g_at = static_cast<std::size_t>(t.G(0).bytes() - bytes.data());
    bytes[g_at + (f32 ? 3 : 7)] ^= 0x80;  // sign bit of G[0][0][0][0] = 0 -> -0
    check(std::signbit(t.G(0)[0]), "the view reads the caller's buffer");
    bytes[g_at + (f32 ? 3 : 7)] ^= 0x80;

    // A refused load empties the table.
    bytes[bytes.size() - 1] ^= 1;
    check(t.load_buffer(bytes.data(), bytes.size(), {}, err) == lqtrack::Status::kTableCrc,
          "bit flip refused by the CRC");
    check(!t.loaded() && t.samples() == 0 && t.axes() == 0, "refused table is empty");
    check_msg(err, "CRC-32 = 0x", "CRC message");
  }
}

void test_table_file_maps_and_refuses() {
  lqtrack::TableFile f;
  lqtrack::Error err;
  check(f.load(fixture("layout32.lqt").c_str(), {}, err) == lqtrack::Status::kOk, err.message);
  check_layout(f.table(), true, "mapped layout32.lqt");
  lqtrack::TableExpect want3;
  want3.axes = 3;
  check(f.check_expect("x.lqt", want3, err) == lqtrack::Status::kTableExpectMismatch &&
            std::strcmp(err.message, "x.lqt: axes = 2, controller configured for 3") == 0,
        err.message);

  const struct { const char* path; const char* part; } refused[] = {
      {"/dev/zero", "/dev/zero: is a character device, expected a regular table file"},
      {"/", "/: is a directory, expected a regular table file"},
      {"/nonexistent/table.lqt", "/nonexistent/table.lqt: cannot open: "},
  };
  for (const auto& r : refused) {
    check(f.load(r.path, {}, err) == lqtrack::Status::kTableIo, r.path);
    check(!f.table().loaded(), "refused: nothing loaded");
    check_msg(err, r.part, r.path);
  }
  // A FIFO with no writer: refused at once instead of blocking in open().
  const std::string fifo = fixture("fifo.lqt");
  std::remove(fifo.c_str());
  check(mkfifo(fifo.c_str(), 0600) == 0, "mkfifo");
  check(f.load(fifo.c_str(), {}, err) == lqtrack::Status::kTableIo, "FIFO refused");
  check_msg(err, "is a FIFO, expected a regular table file", "FIFO message");
  std::remove(fifo.c_str());
}

void test_check_table_file() {
  const std::string good = fixture("p.lqt");
  std::FILE* out = std::tmpfile();
  lqtrack::Error err;
  check(lqtrack::check_table_file(good.c_str(), nullptr, out, err) == lqtrack::Status::kOk,
        "accepts a good table");
  const std::string summary = slurp(out);
  check(summary.find(": OK\n") != std::string::npos, "summary says OK");
  check(summary.find("p_feedback") != std::string::npos, "summary names the law");
  check(summary.find("samples N    5") != std::string::npos, "summary gives N");
  check(summary.find("plant model  double_integrator") != std::string::npos,
        "summary gives the plant model");
  std::fclose(out);

  // Truncated: one line naming the file, nothing on out.
  const auto bytes = read_all(good);
  const std::string cut = fixture("truncated.lqt");
  std::FILE* tf = std::fopen(cut.c_str(), "wb");
  std::fwrite(bytes.data(), 1, bytes.size() / 2, tf);
  std::fclose(tf);
  out = std::tmpfile();
  check(lqtrack::check_table_file(cut.c_str(), nullptr, out, err) == lqtrack::Status::kTableTruncated,
        "refuses a truncated table");
  const std::string line = err.message;
  check(slurp(out).empty(), "nothing on out for a refused table");
  check(line.rfind(cut + ": file has ", 0) == 0, line.c_str());
  check(line.find('\n') == std::string::npos, "exactly one line");
  std::fclose(out);
  std::remove(cut.c_str());
}

void test_json_check() {
  using lqtrack::JsonCheck;
  const struct { const char* text; JsonCheck want; } cases[] = {
      {"{}", JsonCheck::kObject},
      {" {\"a\": [1, -2.5e+3, true, false, null, \"\\u00e9\\n\"]} ", JsonCheck::kObject},
      {"{\"a\": \"\\ud83d\\ude00\"}", JsonCheck::kObject},  // a surrogate pair
      {"[]", JsonCheck::kNotObject},
      {"1", JsonCheck::kNotObject},
      {"{\"a\": 1,}", JsonCheck::kNotJson},
      {"{\"a\" 1}", JsonCheck::kNotJson},
      {"{\"a\": .5}", JsonCheck::kNotJson},
      {"{\"a\": 1.}", JsonCheck::kNotJson},
      {"{\"a\": \"\\x\"}", JsonCheck::kNotJson},
      {"{\"a\": \"tab\there\"}", JsonCheck::kNotJson},
      {"{\"a\": tru}", JsonCheck::kNotJson},
      {"", JsonCheck::kNotJson},
      {"{\"a\": \"\\ud800\"}", JsonCheck::kLoneSurrogate},
      {"{\"a\": \"\\udc00\\ud800\"}", JsonCheck::kLoneSurrogate},
      {"{\"a\": \"\\ud800\\u0041\"}", JsonCheck::kLoneSurrogate},
  };
  for (const auto& c : cases) {
    check(lqtrack::json_check(c.text, std::strlen(c.text)) == c.want, c.text);
  }
  std::size_t where = 0;
  const char* lone = "{\"ab\": \"x\\ud800\"}";
  check(lqtrack::json_check(lone, std::strlen(lone), &where) == JsonCheck::kLoneSurrogate &&
            where == 9,
        "lone surrogate offset");
  std::string deep(65, '[');
  deep += std::string(65, ']');
  check(lqtrack::json_check(deep.data(), deep.size()) == JsonCheck::kTooDeep, "depth 65");
  std::string ok = "{\"a\":" + std::string(63, '[') + std::string(63, ']') + "}";
  check(lqtrack::json_check(ok.data(), ok.size()) == JsonCheck::kObject, "depth 64");

  std::size_t at = 0;
  const std::uint8_t good[] = {'a', 0xC3, 0xA9, 0xF0, 0x9F, 0x98, 0x80};
  check(lqtrack::utf8_valid(good, sizeof good, at), "utf8 valid");
  const std::uint8_t bad[] = {'a', 'b', 0xF4, 0x90, 0x80, 0x80};  // above U+10FFFF
  check(!lqtrack::utf8_valid(bad, sizeof bad, at) && at == 2, "utf8 above U+10FFFF");
}

}  // namespace

int main() {
  test_crc_check_value();
  test_view_over_a_buffer();
  test_table_file_maps_and_refuses();
  test_check_table_file();
  test_json_check();
  return lqtrack::test::finish("test_table");
}
