// main() for the PLANT.toml fuzz target without libFuzzer (gcc): runs the seeds, then N
// deterministic text mutations of them through LLVMFuzzerTestOneInput, and prints how many inputs
// ended in each Status, so a test can see that the checks after parsing were reached.
//   toml_fuzz [--runs N] [--seed S] SEED...
// A crash or sanitizer report aborts the process (non-zero exit); otherwise exit 0.
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <map>
#include <string>
#include <vector>

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size);
namespace lqtrack::fuzz {
extern int g_last_status;
}  // namespace lqtrack::fuzz

namespace {

struct Rng {  // splitmix64: deterministic for a given --seed
  std::uint64_t s;
  std::uint64_t next() {
    std::uint64_t z = (s += 0x9E3779B97F4A7C15ull);
    z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
    z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
    return z ^ (z >> 31);
  }
  std::size_t below(std::size_t n) { return n ? static_cast<std::size_t>(next() % n) : 0; }
};

// Tokens of the grammar and values at the edges of the checks.
const char* const kTokens[] = {
    "{", "}", "[", "]", "[[", "]]", "=", ".", ",", "\"", "'", "#", "\n", "\r\n", "\r", " ", "\t",
    "inf", "-inf", "nan", "+nan", "true", "false", "0", "-0", "1", "-1", "24", "25", "1e308",
    "-1e308", "1e-310", "4.9e-324", "1.7976931348623157e308", "1e309", "0x10", "0o7", "0b1",
    "1_000", "1__0", "9223372036854775807", "9223372036854775808", "1979-05-27", "12:00:00",
    "\"\"\"", "'''", "\\u00e9", "\\x", "\xEF\xBB\xBF", "\xC3\xA9", "\xC3", "\xFF", "\xED\xA0\x80",
    "" /* a NUL byte */, "a.b.c = 1", "x = {a = 1, b.c = 2}", "{a = {b = {c = 1}}}",
    "[[card.fault]]\nkind = \"nan\"\ntick = 1\n", "[card.fault]", "[plant]", "[plant.x]",
    "plant.kind = \"lti\"", "model_mismatch = true", "fault = [{kind = \"stale\", tick = 0}]",
    "[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[1]]]]]]]]]]]]]]]]]]]]]]]]]]]]]]]]]]]]",
    "{a={a={a={a={a={a={a={a={a={a={a={a={a={a={a={a={a={a={a={a={a={a={a={a={a={a={a={a={a={a={a={a={a=1}}}}}}}}}}}}}}}}}}}}}}}}}}}}}}}}}",
    "A = [[1e300, 1], [0, 1e300]]", "omega_h = 1e300", "rate_hz = 1e-300", "sub_rate = 1e6",
    "axes = 8", "sense = \"state\"", "dac_bits = 24", "adc_quantum = 1e-300",
};
constexpr std::size_t kTokenCount = sizeof kTokens / sizeof kTokens[0];

std::string token(Rng& rng) {
  const std::size_t i = rng.below(kTokenCount);
  // "" stands for a NUL byte, which a C string cannot hold
  return kTokens[i][0] == '\0' ? std::string(1, '\0') : std::string(kTokens[i]);
}

std::vector<std::string> lines_of(const std::string& s) {
  std::vector<std::string> out;
  std::size_t a = 0;
  while (a <= s.size()) {
    const std::size_t b = s.find('\n', a);
    if (b == std::string::npos) {
      out.push_back(s.substr(a));
      break;
    }
    out.push_back(s.substr(a, b - a + 1));
    a = b + 1;
  }
  return out;
}

std::string join(const std::vector<std::string>& lines) {
  std::string s;
  for (const std::string& l : lines) s += l;
  return s;
}

void mutate(std::string& s, const std::vector<std::string>& seeds, Rng& rng) {
  const int count = 1 + static_cast<int>(rng.below(3));
  for (int c = 0; c < count; ++c) {
    switch (rng.below(8)) {
      case 0:  // a token inserted anywhere
        s.insert(rng.below(s.size() + 1), token(rng));
        break;
      case 1:  // a byte replaced by a token
        if (!s.empty()) s.replace(rng.below(s.size()), 1, token(rng));
        break;
      case 2:  // a bit flipped
        if (!s.empty()) s[rng.below(s.size())] ^= static_cast<char>(1u << rng.below(8));
        break;
      case 3: {  // a span deleted
        if (s.empty()) break;
        const std::size_t at = rng.below(s.size());
        s.erase(at, 1 + rng.below(16));
        break;
      }
      case 4: {  // a line duplicated or moved
        std::vector<std::string> l = lines_of(s);
        const std::size_t a = rng.below(l.size()), b = rng.below(l.size());
        if (rng.below(2)) {
          l.insert(l.begin() + static_cast<std::ptrdiff_t>(b), l[a]);
        } else {
          std::swap(l[a], l[b]);
        }
        s = join(l);
        break;
      }
      case 5: {  // a value replaced: the text after an '=' up to the line's end
        const std::size_t eq = s.find('=', rng.below(s.size() + 1));
        if (eq == std::string::npos) break;
        std::size_t end = s.find('\n', eq);
        if (end == std::string::npos) end = s.size();
        s.replace(eq + 1, end - eq - 1, " " + token(rng));
        break;
      }
      case 6: {  // a line from another seed spliced in
        const std::vector<std::string> other = lines_of(seeds[rng.below(seeds.size())]);
        std::vector<std::string> l = lines_of(s);
        l.insert(l.begin() + static_cast<std::ptrdiff_t>(rng.below(l.size() + 1)),
                 other[rng.below(other.size())]);
        s = join(l);
        break;
      }
      default:  // truncated
        s.resize(rng.below(s.size() + 1));
        break;
    }
  }
}

bool read_file(const char* path, std::string& out) {
  std::FILE* f = std::fopen(path, "rb");
  if (!f) return false;
  char buf[4096];
  std::size_t n;
  while ((n = std::fread(buf, 1, sizeof buf, f)) > 0) out.append(buf, n);
  const bool ok = !std::ferror(f);
  std::fclose(f);
  return ok;
}

int run_one(const std::string& s) {
  LLVMFuzzerTestOneInput(reinterpret_cast<const std::uint8_t*>(s.data()), s.size());
  return lqtrack::fuzz::g_last_status;
}

}  // namespace

int main(int argc, char** argv) {
  long long runs = 100000;
  std::uint64_t seed = 1;
  std::vector<std::string> seeds;
  for (int i = 1; i < argc; ++i) {
    if (std::strcmp(argv[i], "--runs") == 0 && i + 1 < argc) {
      runs = std::atoll(argv[++i]);
    } else if (std::strcmp(argv[i], "--seed") == 0 && i + 1 < argc) {
      seed = std::strtoull(argv[++i], nullptr, 10);
    } else {
      std::string b;
      if (!read_file(argv[i], b)) {
        std::fprintf(stderr, "toml_fuzz: cannot read seed %s\n", argv[i]);
        return 2;
      }
      seeds.push_back(std::move(b));
    }
  }
  if (seeds.empty() || runs < 0) {
    std::fprintf(stderr, "usage: toml_fuzz [--runs N] [--seed S] SEED...\n");
    return 2;
  }
  for (const std::string& s : seeds) std::printf("seed status %d\n", run_one(s));
  std::map<int, long long> by_status;
  Rng rng{seed};
  std::string input;
  for (long long r = 0; r < runs; ++r) {
    input = seeds[rng.below(seeds.size())];
    mutate(input, seeds, rng);
    ++by_status[run_one(input)];
  }
  std::printf("runs %lld\n", runs);
  for (const auto& kv : by_status) std::printf("status %d %lld\n", kv.first, kv.second);
  return 0;
}
