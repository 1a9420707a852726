// The table reader from C++ alone: CRC-32 check value, accessor layout, check_table_file's
// verdicts and the provenance validator (run under ASan+UBSan by tests/test_cpp_unit.py).
#include <cstdio>
#include <cstring>
#include <string>
#include <vector>

#include "lqtrack/crc32.hpp"
#include "lqtrack/json_check.hpp"
#include "lqtrack/table.hpp"
#include "lqtrack/table_check.hpp"
#include "table_writer.hpp"

namespace {

int failures = 0;

void check(bool ok, const char* what) {
  if (!ok) {
    std::fprintf(stderr, "FAIL: %s\n", what);
    ++failures;
  }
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
  // chaining equals one pass
  const auto* p = reinterpret_cast<const std::uint8_t*>(s);
  check(lqtrack::crc32_update(lqtrack::crc32_update(0, p, 4), p + 4, 5) == 0xCBF43926u,
        "crc32 chaining");
}

void test_accessor_layout() {
  // J = 2 axes, n = 3 states, per-sample gains, values encode (array, k, j, i).
  lqtrack::testing::TableSpec s;
  s.law = 4;
  s.J = 2, s.n = 3, s.nf = 1, s.m = 1, s.p = 1, s.N = 4, s.Ng = 4;
  for (int k = 0; k < 4; ++k) {
    for (int j = 0; j < 2; ++j) {
      s.G.push_back(100 * k + 10 * j);
      s.r.push_back(1000 + 100 * k + 10 * j);
      s.u_ff.push_back(2000 + 100 * k + 10 * j);
      for (int i = 0; i < 3; ++i) s.h.push_back(3000 + 100 * k + 10 * j + i);
    }
  }
  s.F = {7, 8};
  s.Kv = {9, 10};
  const auto bytes = lqtrack::testing::encode_table(s);
  lqtrack::Table t;
  lqtrack::Error err;
  check(t.load_buffer(bytes.data(), bytes.size(), {}, err) == lqtrack::Status::kOk, err.message);
  check(t.per_sample_gains() && !t.has_trajectory() && t.samples() == 4, "header facts");
  check(t.G(2)[1] == 210 && t.r(3)[0] == 1300 && t.u_ff(1)[1] == 2110, "row accessors");
  check(t.h(2)[1 * 3 + 2] == 3212 && t.F()[1] == 8 && t.Kv()[0] == 9, "axis-major rows");
  check(std::strcmp(t.provenance(), "{\"tool\": \"cpp test\"}") == 0, "provenance text");

  // A refused load empties the table.
  auto bad = bytes;
  bad[500] ^= 1;
  check(t.load_buffer(bad.data(), bad.size(), {}, err) == lqtrack::Status::kTableCrc,
        "bit flip refused by the CRC");
  check(!t.loaded() && t.samples() == 0 && t.axes() == 0, "refused table is empty");
  check(std::strncmp(err.message, "CRC-32 = 0x", 11) == 0, err.message);
}

void test_check_table_file() {
  const auto spec = lqtrack::testing::p_table(2, 5, 0.01, 20.0, 0.0,
                                              {0, 0, 1, 1, 2, 2, 3, 3, 4, 4});
  const auto bytes = lqtrack::testing::encode_table(spec);
  char good[] = "/tmp/lqtrack_test_table_XXXXXX";
  const int fd = mkstemp(good);
  check(fd >= 0, "mkstemp");
  std::FILE* gf = fdopen(fd, "wb");
  std::fwrite(bytes.data(), 1, bytes.size(), gf);
  std::fclose(gf);

  std::FILE* out = std::tmpfile();
  lqtrack::Error err;
  check(lqtrack::check_table_file(good, out, err) == lqtrack::Status::kOk, "accepts a good table");
  const std::string summary = slurp(out);
  check(summary.find(": OK\n") != std::string::npos, "summary says OK");
  check(summary.find("p_feedback") != std::string::npos, "summary names the law");
  check(summary.find("samples N    5") != std::string::npos, "summary gives N");
  std::fclose(out);

  // Truncated: exit 2, one line naming the file, nothing on out.
  std::FILE* tf = std::fopen(good, "wb");
  std::fwrite(bytes.data(), 1, bytes.size() / 2, tf);
  std::fclose(tf);
  out = std::tmpfile();
  check(lqtrack::check_table_file(good, out, err) != lqtrack::Status::kOk, "refuses a truncated table");
  const std::string line = err.message;
  check(slurp(out).empty(), "nothing on out for a refused table");
  check(line.rfind(std::string(good) + ": file has ", 0) == 0, line.c_str());
  check(line.find('\n') == std::string::npos, "exactly one line");
  std::fclose(out);
  std::remove(good);

  out = std::tmpfile();
  check(lqtrack::check_table_file("/nonexistent/table.lqt", out, err) != lqtrack::Status::kOk,
        "missing file");
  check(std::string(err.message).find("cannot open") != std::string::npos,
        "missing file reason");
  std::fclose(out);
}

void test_json_check() {
  using lqtrack::JsonCheck;
  const struct { const char* text; JsonCheck want; } cases[] = {
      {"{}", JsonCheck::kObject},
      {" {\"a\": [1, -2.5e+3, true, false, null, \"\\u00e9\\n\"]} ", JsonCheck::kObject},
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
  };
  for (const auto& c : cases) {
    check(lqtrack::json_check(c.text, std::strlen(c.text)) == c.want, c.text);
  }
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
  test_accessor_layout();
  test_check_table_file();
  test_json_check();
  if (failures) std::fprintf(stderr, "%d failure(s)\n", failures);
  return failures ? 1 : 0;
}
