// The TOML subset of toml.hpp: a hand-written recursive-descent reader.
#include "lqtrack/toml.hpp"

#include <sys/stat.h>

#include <cerrno>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <limits>

#include "lqtrack/json_check.hpp"

namespace lqtrack::toml {

const char* type_name(Type t) {
  switch (t) {
    case Type::kString: return "string";
    case Type::kInteger: return "integer";
    case Type::kFloat: return "float";
    case Type::kBool: return "boolean";
    case Type::kArray: return "array";
    case Type::kTable: return "table";
  }
  return "value";
}

const Value* Value::find(const char* key) const {
  if (type != Type::kTable) return nullptr;
  for (std::size_t i = 0; i < keys.size(); ++i) {
    if (keys[i] == key) return &items[i];
  }
  return nullptr;
}

namespace {

constexpr std::size_t kMaxFileBytes = std::size_t{1} << 20;
constexpr int kMaxNesting = 32;

bool is_bare(char c) {
  return (c >= 'A' && c <= 'Z') || (c >= 'a' && c <= 'z') || (c >= '0' && c <= '9') || c == '_' ||
         c == '-';
}

class Parser {
 public:
  Parser(const char* text, std::size_t size, const char* name, Error& err)
      : s_(text), end_(text + size), name_(name), err_(err) {}

  Status run(Value& root) {
    root = Value();
    root.type = Type::kTable;
    root.line = 1;
    root.defined = true;
    Value* current = &root;
    if (end_ - s_ >= 3 && std::memcmp(s_, "\xEF\xBB\xBF", 3) == 0) s_ += 3;
    while (true) {
      skip_ws();
      if (at_end()) break;
      const char c = *s_;
      if (c == '#') {
        skip_comment();
        continue;
      }
      if (c == '\n' || c == '\r') {
        if (!newline()) return err_.status;
        continue;
      }
      if (c == '[') {
        current = header(root);
        if (current == nullptr) return err_.status;
      } else if (is_bare(c) || c == '"' || c == '\'') {
        if (key_value(*current, 0) != Status::kOk) return err_.status;
      } else {
        return fail_char("expected a key, a [table] header or a comment");
      }
      if (end_of_line() != Status::kOk) return err_.status;
    }
    return Status::kOk;
  }

 private:
  const char* s_;
  const char* end_;
  const char* name_;
  Error& err_;
  int line_ = 1;

  bool at_end() const { return s_ >= end_; }

  Status fail(const char* what) {
    return err_.set(Status::kConfigSyntax, "%s:%d: %s", name_, line_, what);
  }
  Status fail_char(const char* what) {
    const unsigned char c = static_cast<unsigned char>(*s_);
    if (c >= 0x20 && c < 0x7F) {
      return err_.set(Status::kConfigSyntax, "%s:%d: unexpected '%c', %s", name_, line_, c, what);
    }
    return err_.set(Status::kConfigSyntax, "%s:%d: unexpected byte 0x%02x, %s", name_, line_, c,
                    what);
  }

  void skip_ws() {
    while (!at_end() && (*s_ == ' ' || *s_ == '\t')) ++s_;
  }
  void skip_comment() {
    while (!at_end() && *s_ != '\n') ++s_;
  }
  // At '\n' or '\r': consume one line break.
  bool newline() {
    if (*s_ == '\r') {
      if (s_ + 1 < end_ && s_[1] == '\n') {
        ++s_;
      } else {
        fail("a bare carriage return, expected \\n or \\r\\n line breaks");
        return false;
      }
    }
    ++s_;
    ++line_;
    return true;
  }
  // After a key = value or a header: only spaces, a comment and the line break may follow.
  Status end_of_line() {
    skip_ws();
    if (at_end()) return Status::kOk;
    if (*s_ == '#') {
      skip_comment();
      return Status::kOk;
    }
    if (*s_ == '\n' || *s_ == '\r') return newline() ? Status::kOk : err_.status;
    return fail_char("expected the end of the line (one key = value per line)");
  }
  // Spaces, comments and line breaks inside an array.
  bool skip_array_space() {
    while (!at_end()) {
      const char c = *s_;
      if (c == ' ' || c == '\t') {
        ++s_;
      } else if (c == '#') {
        skip_comment();
      } else if (c == '\n' || c == '\r') {
        if (!newline()) return false;
      } else {
        break;
      }
    }
    return true;
  }

  bool bare_key(std::string& key) {
    const char* start = s_;
    while (!at_end() && is_bare(*s_)) ++s_;
    if (s_ == start) {
      if (at_end()) {
        fail("expected a key, found the end of the file");
      } else {
        fail_char("expected a bare key [A-Za-z0-9_-]+");
      }
      return false;
    }
    key.assign(start, s_);
    return true;
  }

  // [a.b] or [[a.b]]; returns the table that following key = value lines go into.
  Value* header(Value& root) {
    const int line = line_;
    ++s_;
    const bool array = !at_end() && *s_ == '[';
    if (array) ++s_;
    std::vector<std::string> path;
    while (true) {
      skip_ws();
      std::string key;
      if (!bare_key(key)) return nullptr;
      path.push_back(key);
      skip_ws();
      if (!at_end() && *s_ == '.') {
        ++s_;
        continue;
      }
      break;
    }
    if (at_end() || *s_ != ']' || (array && (s_ + 1 >= end_ || s_[1] != ']'))) {
      if (at_end()) {
        fail(array ? "expected ']]' to close the [[table]] header" : "expected ']' to close the [table] header");
      } else {
        fail_char(array ? "expected ']]' to close the [[table]] header" : "expected ']' to close the [table] header");
      }
      return nullptr;
    }
    s_ += array ? 2 : 1;
    Value* t = &root;
    std::string dotted;
    for (std::size_t i = 0; i < path.size(); ++i) {
      dotted += (i ? "." : "") + path[i];
      const bool last = i + 1 == path.size();
      Value* child = member(*t, path[i]);
      if (child == nullptr) {
        t->keys.push_back(path[i]);
        t->items.emplace_back();
        child = &t->items.back();
        child->line = line;
        if (last && array) {
          child->type = Type::kArray;
          child->array_of_tables = true;
        } else {
          child->type = Type::kTable;
        }
      }
      if (last && array) {
        if (child->type != Type::kArray || !child->array_of_tables) {
          err_.set(Status::kConfigSyntax, "%s:%d: [[%s]] but %s is already a %s (line %d)", name_,
                   line, dotted.c_str(), dotted.c_str(), type_name(child->type), child->line);
          return nullptr;
        }
        child->items.emplace_back();
        Value& elem = child->items.back();
        elem.type = Type::kTable;
        elem.line = line;
        elem.defined = true;
        return &elem;
      }
      if (child->type == Type::kArray && child->array_of_tables) {
        child = &child->items.back();  // a path through [[x]] continues in its last element
      } else if (child->type == Type::kTable && child->frozen) {
        std::string full;
        for (const std::string& k : path) full += (full.empty() ? "" : ".") + k;
        err_.set(Status::kConfigSyntax, "%s:%d: [%s] but %s is an inline table (line %d), complete where it is written",
                 name_, line, full.c_str(), dotted.c_str(), child->line);
        return nullptr;
      } else if (child->type != Type::kTable) {
        err_.set(Status::kConfigSyntax, "%s:%d: [%s] but %s is already a %s (line %d)", name_, line,
                 dotted.c_str(), dotted.c_str(), type_name(child->type), child->line);
        return nullptr;
      }
      if (last) {
        if (child->defined || child->dotted) {
          err_.set(Status::kConfigSyntax, "%s:%d: table [%s] defined twice (first at line %d)",
                   name_, line, dotted.c_str(), child->line);
          return nullptr;
        }
        child->defined = true;
        child->line = line;
      }
      t = child;
    }
    return t;
  }

  static Value* member(Value& t, const std::string& key) {
    for (std::size_t i = 0; i < t.keys.size(); ++i) {
      if (t.keys[i] == key) return &t.items[i];
    }
    return nullptr;
  }

  // A key, bare or dotted (a.b.c, blanks around the dots allowed).
  bool key_path(std::vector<std::string>& path) {
    while (true) {
      skip_ws();
      if (!at_end() && (*s_ == '"' || *s_ == '\'')) {
        fail("quoted keys are not supported (use a bare key [A-Za-z0-9_-]+)");
        return false;
      }
      std::string key;
      if (!bare_key(key)) return false;
      path.push_back(key);
      skip_ws();
      if (at_end() || *s_ != '.') return true;
      ++s_;
    }
  }

  // key = value into `table`. A dotted key a.b = v defines the tables on the way (TOML 1.0): it
  // may extend tables made by other dotted keys, never one defined by a header or inline.
  Status key_value(Value& table, int depth) {
    const int line = line_;
    std::vector<std::string> path;
    if (!key_path(path)) return err_.status;
    if (at_end() || *s_ != '=') {
      if (at_end()) return fail("expected '=' after the key, found the end of the file");
      return fail_char("expected '=' after the key");
    }
    ++s_;
    skip_ws();
    Value* t = &table;
    std::string dotted;
    for (std::size_t i = 0; i + 1 < path.size(); ++i) {
      dotted += (i ? "." : "") + path[i];
      Value* child = member(*t, path[i]);
      if (child == nullptr) {
        t->keys.push_back(path[i]);
        t->items.emplace_back();
        child = &t->items.back();
        child->type = Type::kTable;
        child->line = line;
        child->dotted = true;
      } else if (child->type != Type::kTable || child->frozen || !child->dotted) {
        return err_.set(Status::kConfigSyntax,
                        "%s:%d: key %s: %s is already defined as %s (line %d), it cannot take dotted keys",
                        name_, line, dotted.c_str(), dotted.c_str(),
                        child->type != Type::kTable ? type_name(child->type)
                        : child->frozen             ? "an inline table"
                                                    : "a [table]",
                        child->line);
      }
      t = child;
    }
    const std::string& key = path.back();
    if (Value* old = member(*t, key)) {
      return err_.set(Status::kConfigSyntax, "%s:%d: key %s defined twice (first at line %d)",
                      name_, line, key.c_str(), old->line);
    }
    Value v;
    if (value(v, depth) != Status::kOk) return err_.status;
    t->keys.push_back(key);
    t->items.push_back(std::move(v));
    return Status::kOk;
  }

  // { k = v, a.b = w } on one line, no trailing comma (TOML 1.0); complete once closed.
  Status inline_table(Value& v, int depth) {
    if (depth >= kMaxNesting) return fail("arrays or inline tables nested too deeply");
    v.type = Type::kTable;
    v.defined = true;
    ++s_;
    skip_ws();
    if (!at_end() && *s_ == '}') {
      ++s_;
      v.frozen = true;
      return Status::kOk;
    }
    while (true) {
      if (at_end()) return fail("unterminated inline table, expected '}'");
      if (*s_ == '\n' || *s_ == '\r') return fail("an inline table must be on one line, expected '}'");
      if (key_value(v, depth + 1) != Status::kOk) return err_.status;
      skip_ws();
      if (at_end()) return fail("unterminated inline table, expected '}'");
      if (*s_ == '\n' || *s_ == '\r') return fail("an inline table must be on one line, expected '}'");
      if (*s_ == '}') {
        ++s_;
        break;
      }
      if (*s_ != ',') return fail_char("expected ',' or '}' in the inline table");
      ++s_;
      skip_ws();
      if (!at_end() && *s_ == '}') return fail("trailing comma in an inline table, expected a key");
    }
    freeze(v);
    return Status::kOk;
  }

  static void freeze(Value& v) {
    if (v.type != Type::kTable) return;
    v.frozen = true;
    for (Value& c : v.items) freeze(c);
  }

  Status value(Value& v, int depth) {
    v.line = line_;
    if (at_end()) return fail("expected a value, found the end of the file");
    const char c = *s_;
    if (c == '"') return basic_string(v);
    if (c == '\'') return literal_string(v);
    if (c == '[') return array(v, depth);
    if (c == '{') return inline_table(v, depth);
    if (c == '\n' || c == '\r' || c == '#') return fail("expected a value after '='");
    return scalar(v);
  }

  Status basic_string(Value& v) {
    v.type = Type::kString;
    if (end_ - s_ >= 3 && std::memcmp(s_, "\"\"\"", 3) == 0) {
      return fail("multi-line strings are not supported");
    }
    ++s_;
    while (true) {
      if (at_end() || *s_ == '\n' || *s_ == '\r') return fail("unterminated string, expected '\"'");
      const char c = *s_++;
      if (c == '"') return Status::kOk;
      if (c == '\\') {
        if (at_end()) return fail("unterminated string, expected '\"'");
        const char e = *s_++;
        switch (e) {
          case '"': v.str += '"'; break;
          case '\\': v.str += '\\'; break;
          case 'n': v.str += '\n'; break;
          case 't': v.str += '\t'; break;
          case 'r': v.str += '\r'; break;
          default: return fail("unsupported escape in string, expected one of \\\" \\\\ \\n \\t \\r");
        }
      } else if (static_cast<unsigned char>(c) < 0x20 && c != '\t') {
        return fail("control character in string");
      } else {
        v.str += c;
      }
    }
  }

  Status literal_string(Value& v) {
    v.type = Type::kString;
    if (end_ - s_ >= 3 && std::memcmp(s_, "'''", 3) == 0) {
      return fail("multi-line strings are not supported");
    }
    ++s_;
    while (true) {
      if (at_end() || *s_ == '\n' || *s_ == '\r') return fail("unterminated string, expected \"'\"");
      const char c = *s_++;
      if (c == '\'') return Status::kOk;
      if (static_cast<unsigned char>(c) < 0x20 && c != '\t') return fail("control character in string");
      v.str += c;
    }
  }

  Status array(Value& v, int depth) {
    if (depth >= kMaxNesting) return fail("arrays or inline tables nested too deeply");
    v.type = Type::kArray;
    ++s_;
    while (true) {
      if (!skip_array_space()) return err_.status;
      if (at_end()) return fail("unterminated array, expected ']'");
      if (*s_ == ']') {
        ++s_;
        return Status::kOk;
      }
      Value item;
      if (value(item, depth + 1) != Status::kOk) return err_.status;
      v.items.push_back(std::move(item));
      if (!skip_array_space()) return err_.status;
      if (at_end()) return fail("unterminated array, expected ']'");
      if (*s_ == ',') {
        ++s_;
      } else if (*s_ != ']') {
        return fail_char("expected ',' or ']' in the array");
      }
    }
  }

  // Booleans, integers and floats: one token of [A-Za-z0-9_.+-].
  Status scalar(Value& v) {
    const char* start = s_;
    while (!at_end() && (is_bare(*s_) || *s_ == '.' || *s_ == '+' || *s_ == ':')) ++s_;
    std::string tok(start, s_);
    if (tok.empty()) {
      s_ = start;
      return fail_char("expected a value (string, number, boolean or array)");
    }
    if (tok == "true" || tok == "false") {
      v.type = Type::kBool;
      v.boolean = tok == "true";
      return Status::kOk;
    }
    const char* t = tok.c_str();
    const bool sign = *t == '+' || *t == '-';
    const char* body = t + (sign ? 1 : 0);
    if (std::strcmp(body, "inf") == 0 || std::strcmp(body, "nan") == 0) {
      v.type = Type::kFloat;
      const double x = body[0] == 'i' ? std::numeric_limits<double>::infinity()
                                      : std::numeric_limits<double>::quiet_NaN();
      v.number = *t == '-' ? -x : x;
      v.text = tok;
      return Status::kOk;
    }
    if (body[0] == '0' && (body[1] == 'x' || body[1] == 'o' || body[1] == 'b')) {
      return bad_number(tok, "hexadecimal, octal and binary integers are not supported");
    }
    if (tok.find(':') != std::string::npos || (tok.size() >= 10 && tok[4] == '-' && tok[7] == '-')) {
      return bad_number(tok, "dates and times are not supported");
    }
    // Decimal: digits with single '_' between digits, optional .digits, optional e[+-]digits.
    std::string clean;
    const char* p = body;
    auto digits = [&](bool allow_leading_zero) -> bool {
      const char* d0 = p;
      bool prev_digit = false;
      while (*p) {
        if (*p >= '0' && *p <= '9') {
          clean += *p++;
          prev_digit = true;
        } else if (*p == '_' && prev_digit && p[1] >= '0' && p[1] <= '9') {
          ++p;
          prev_digit = false;
        } else {
          break;
        }
      }
      if (p == d0) return false;
      if (!allow_leading_zero && *d0 == '0' && p - d0 > 1) return false;
      return true;
    };
    if (sign) clean += *t;
    if (!digits(false)) return bad_number(tok, "expected a number (or true, false, a string or an array)");
    bool is_float = false;
    if (*p == '.') {
      clean += *p++;
      if (!digits(true)) return bad_number(tok, "expected digits after the decimal point");
      is_float = true;
    }
    if (*p == 'e' || *p == 'E') {
      clean += *p++;
      if (*p == '+' || *p == '-') clean += *p++;
      if (!digits(true)) return bad_number(tok, "expected digits in the exponent");
      is_float = true;
    }
    if (*p != '\0') return bad_number(tok, "expected a number (or true, false, a string or an array)");
    v.text = tok;
    errno = 0;
    char* endp = nullptr;
    if (is_float) {
      v.type = Type::kFloat;
      v.number = std::strtod(clean.c_str(), &endp);
      if (errno == ERANGE && std::isinf(v.number)) return bad_number(tok, "float out of range");
    } else {
      v.type = Type::kInteger;
      v.integer = std::strtoll(clean.c_str(), &endp, 10);
      if (errno == ERANGE) return bad_number(tok, "integer out of the 64-bit range");
    }
    return Status::kOk;
  }

  Status bad_number(const std::string& tok, const char* why) {
    return err_.set(Status::kConfigSyntax, "%s:%d: '%.60s': %s", name_, line_, tok.c_str(), why);
  }
};

}  // namespace

Status parse(const char* text, std::size_t size, const char* name, Value& root, Error& err) {
  root = Value();
  const auto* u = reinterpret_cast<const unsigned char*>(text);
  std::size_t bad = 0;
  if (!utf8_valid(u, size, bad)) {  // core's one strict UTF-8 validator (json_check.hpp)
    int line = 1;
    for (std::size_t i = 0; i < bad; ++i) line += u[i] == '\n';
    return err.set(Status::kConfigSyntax, "%s:%d: not valid UTF-8 (byte 0x%02x at offset %zu)", name,
                   line, u[bad], bad);
  }
  for (std::size_t i = 0; i < size; ++i) {
    if (u[i] == 0) {
      int line = 1;
      for (std::size_t j = 0; j < i; ++j) line += u[j] == '\n';
      return err.set(Status::kConfigSyntax, "%s:%d: NUL byte in a text file", name, line);
    }
  }
  Value parsed;
  Parser parser(text, size, name, err);
  if (parser.run(parsed) != Status::kOk) return err.status;
  root = std::move(parsed);
  return Status::kOk;
}

Status parse_file(const char* path, Value& root, Error& err) {
  std::FILE* f = std::fopen(path, "rb");
  if (f == nullptr) {
    return err.set(Status::kConfigIo, "%s: cannot open: %s", path, std::strerror(errno));
  }
  struct stat st {};
  if (::fstat(::fileno(f), &st) == 0 && S_ISDIR(st.st_mode)) {
    std::fclose(f);
    return err.set(Status::kConfigIo, "%s: is a directory, expected a TOML file", path);
  }
  std::string text;
  char buf[65536];
  std::size_t got;
  while ((got = std::fread(buf, 1, sizeof buf, f)) > 0) {
    text.append(buf, got);
    if (text.size() > kMaxFileBytes) {
      std::fclose(f);
      return err.set(Status::kConfigIo, "%s: larger than %zu bytes, expected a small TOML file",
                     path, kMaxFileBytes);
    }
  }
  const int read_errno = errno;
  const bool failed = std::ferror(f) != 0;
  std::fclose(f);
  if (failed) return err.set(Status::kConfigIo, "%s: cannot read: %s", path, std::strerror(read_errno));
  return parse(text.data(), text.size(), path, root, err);
}

}  // namespace lqtrack::toml
