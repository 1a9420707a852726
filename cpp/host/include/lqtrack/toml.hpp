// A reader for the subset of TOML 1.0 that PLANT.toml uses (no external library). Called once
// at start-up, never in the tick, so it may allocate.
//
// Supported: `# comments`; `key = value` with bare keys [A-Za-z0-9_-]+ or dotted bare keys
// (`plant.omega_h = 80`); `[a.b]` table and `[[a.b]]` array-of-tables headers with dotted bare
// keys; inline tables `{a = 1, b.c = 2}` (one line, no trailing comma, complete once closed);
// basic strings "..." (escapes \" \\ \n \t \r), literal strings '...'; booleans; decimal
// integers (sign, `_` between digits); floats (fraction and/or exponent, inf, nan with optional
// sign); arrays, nested and spanning lines, trailing comma allowed. The file must be UTF-8 (a
// leading BOM is skipped).
// Refused with the line number: quoted keys, multi-line strings, dates and times,
// hex/octal/binary integers, a key or table defined twice, a table extended after it was
// complete (an inline table, or a [table] given dotted keys from outside).
#pragma once

#include <cstddef>
#include <cstdint>
#include <string>
#include <vector>

#include "lqtrack/status.hpp"

namespace lqtrack::toml {

enum class Type : std::uint8_t { kString, kInteger, kFloat, kBool, kArray, kTable };

const char* type_name(Type t);  // "string", "integer", ...

struct Value {
  Type type = Type::kTable;
  int line = 0;                // where the value (or table header) starts
  std::string str;             // kString
  std::int64_t integer = 0;    // kInteger
  double number = 0.0;         // kFloat
  bool boolean = false;        // kBool
  std::string text;            // kInteger, kFloat: the token as written, for messages
  std::vector<Value> items;    // kArray elements, kTable members (parallel to keys)
  std::vector<std::string> keys;  // kTable: member names, in file order
  bool array_of_tables = false;   // kArray made by [[...]] headers
  bool defined = false;           // kTable: defined by its own header or inline (not only implied)
  bool dotted = false;            // kTable: made by dotted keys (a.b = 1), which may extend it
  bool frozen = false;            // kTable: an inline table {...}, complete as written

  bool is_number() const { return type == Type::kInteger || type == Type::kFloat; }
  double as_number() const { return type == Type::kInteger ? static_cast<double>(integer) : number; }
  // Member of a table, or nullptr.
  const Value* find(const char* key) const;
};

// Parses text (size bytes, need not be NUL-terminated). `name` (the file name) starts every
// message: "name:LINE: what, expected ...". On failure root is left empty.
Status parse(const char* text, std::size_t size, const char* name, Value& root, Error& err);
// Reads and parses a file of at most 1 MiB.
Status parse_file(const char* path, Value& root, Error& err);

}  // namespace lqtrack::toml
