#include "lqtrack/json_check.hpp"

namespace lqtrack {

bool utf8_valid(const std::uint8_t* s, std::size_t n, std::size_t& bad_at) {
  std::size_t i = 0;
  while (i < n) {
    const std::uint8_t c = s[i];
    int extra = 0;
    std::uint8_t lo = 0x80, hi = 0xBF;  // allowed range of the first continuation byte
    if (c < 0x80) {
      ++i;
      continue;
    } else if (c >= 0xC2 && c <= 0xDF) {
      extra = 1;
    } else if (c >= 0xE0 && c <= 0xEF) {
      extra = 2;
      if (c == 0xE0) lo = 0xA0;  // overlong
      if (c == 0xED) hi = 0x9F;  // UTF-16 surrogates
    } else if (c >= 0xF0 && c <= 0xF4) {
      extra = 3;
      if (c == 0xF0) lo = 0x90;  // overlong
      if (c == 0xF4) hi = 0x8F;  // above U+10FFFF
    } else {
      bad_at = i;
      return false;
    }
    for (int k = 1; k <= extra; ++k) {
      const std::size_t j = i + static_cast<std::size_t>(k);
      const std::uint8_t lo_k = k == 1 ? lo : 0x80, hi_k = k == 1 ? hi : 0xBF;
      if (j >= n || s[j] < lo_k || s[j] > hi_k) {
        bad_at = i;
        return false;
      }
    }
    i += static_cast<std::size_t>(extra) + 1;
  }
  return true;
}

namespace {

// Recursive descent over one value; recursion is bounded by kMaxJsonDepth.
class Scanner {
 public:
  Scanner(const char* s, std::size_t n) : s_(s), n_(n) {}

  JsonCheck run() {
    skip_ws();
    if (i_ < n_ && s_[i_] != '{') object_ = false;
    if (!value(0)) {
      if (lone_at_ != kNone) return JsonCheck::kLoneSurrogate;
      return too_deep_ ? JsonCheck::kTooDeep : JsonCheck::kNotJson;
    }
    skip_ws();
    if (i_ != n_) return JsonCheck::kNotJson;
    return object_ ? JsonCheck::kObject : JsonCheck::kNotObject;
  }

 private:
  bool at(char c) const { return i_ < n_ && s_[i_] == c; }
  static bool digit(char c) { return c >= '0' && c <= '9'; }
  static bool hex(char c) {
    return digit(c) || (c >= 'a' && c <= 'f') || (c >= 'A' && c <= 'F');
  }
  void skip_ws() {
    while (i_ < n_ && (s_[i_] == ' ' || s_[i_] == '\t' || s_[i_] == '\n' || s_[i_] == '\r')) ++i_;
  }
  bool literal(const char* word) {
    for (; *word; ++word, ++i_) {
      if (!at(*word)) return false;
    }
    return true;
  }
  bool digits() {
    if (i_ >= n_ || !digit(s_[i_])) return false;
    while (i_ < n_ && digit(s_[i_])) ++i_;
    return true;
  }
  bool number() {
    if (at('-')) ++i_;
    if (at('0')) {
      ++i_;
    } else if (!digits()) {
      return false;
    }
    if (at('.')) {
      ++i_;
      if (!digits()) return false;
    }
    if (at('e') || at('E')) {
      ++i_;
      if (at('+') || at('-')) ++i_;
      if (!digits()) return false;
    }
    return true;
  }
  // The code unit of the escape \uXXXX starting at i_ (the backslash), or -1.
  long escape_at(std::size_t i) const {
    if (i + 6 > n_ || s_[i] != '\\' || s_[i + 1] != 'u') return -1;
    long v = 0;
    for (std::size_t k = i + 2; k < i + 6; ++k) {
      const char c = s_[k];
      if (!hex(c)) return -1;
      v = v * 16 + (digit(c) ? c - '0' : (c | 0x20) - 'a' + 10);
    }
    return v;
  }
  bool string() {
    if (!at('"')) return false;
    ++i_;
    while (i_ < n_) {
      const unsigned char c = static_cast<unsigned char>(s_[i_]);
      if (c == '"') {
        ++i_;
        return true;
      }
      if (c < 0x20) return false;  // control characters must be escaped
      if (c == '\\') {
        ++i_;
        if (i_ >= n_) return false;
        const char e = s_[i_];
        if (e == 'u') {
          const long unit = escape_at(i_ - 1);
          if (unit >= 0xD800 && unit <= 0xDFFF) {
            const long low = unit <= 0xDBFF ? escape_at(i_ + 5) : -1;
            if (!(low >= 0xDC00 && low <= 0xDFFF)) {
              lone_at_ = i_ - 1;
              return false;
            }
            i_ += 6;  // the low half; its four digits are checked below like any escape
          }
          for (int k = 0; k < 4; ++k) {
            ++i_;
            if (i_ >= n_ || !hex(s_[i_])) return false;
          }
        } else if (e != '"' && e != '\\' && e != '/' && e != 'b' && e != 'f' && e != 'n' &&
                   e != 'r' && e != 't') {
          return false;
        }
      }
      ++i_;
    }
    return false;
  }
  bool value(int depth) {
    skip_ws();
    if (i_ >= n_) return false;
    const char c = s_[i_];
    if (c == '{' || c == '[') {
      if (depth >= kMaxJsonDepth) {
        too_deep_ = true;
        return false;
      }
      const char close = c == '{' ? '}' : ']';
      ++i_;
      skip_ws();
      if (at(close)) {
        ++i_;
        return true;
      }
      for (;;) {
        if (c == '{') {
          skip_ws();
          if (!string()) return false;
          skip_ws();
          if (!at(':')) return false;
          ++i_;
        }
        if (!value(depth + 1)) return false;
        skip_ws();
        if (at(close)) {
          ++i_;
          return true;
        }
        if (!at(',')) return false;
        ++i_;
      }
    }
    if (c == '"') return string();
    if (c == 't') return literal("true");
    if (c == 'f') return literal("false");
    if (c == 'n') return literal("null");
    return number();
  }

  const char* s_;
  std::size_t n_;
  std::size_t i_ = 0;
  bool too_deep_ = false;
  bool object_ = true;

 public:
  static constexpr std::size_t kNone = ~std::size_t{0};
  std::size_t lone_at_ = kNone;
};

}  // namespace

JsonCheck json_check(const char* text, std::size_t size, std::size_t* where) {
  Scanner scan(text, size);
  const JsonCheck c = scan.run();
  if (where && c == JsonCheck::kLoneSurrogate) *where = scan.lone_at_;
  return c;
}

}  // namespace lqtrack
