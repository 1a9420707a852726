// Validation of the table file's provenance record without building it: strict UTF-8 and
// JSON syntax (RFC 8259) with I-JSON's (RFC 7493) rule that \u escapes form whole code points,
// so every reader (Python's json.loads, a text terminal) can decode what this accepts.
#pragma once

#include <cstddef>
#include <cstdint>

namespace lqtrack {

// Deepest nesting of arrays/objects the provenance may use (bounds the validator's recursion).
constexpr int kMaxJsonDepth = 64;

// True if data is well-formed UTF-8 (no overlong forms, surrogates or code points above
// U+10FFFF); otherwise bad_at is the offset of the first byte of the first bad sequence.
bool utf8_valid(const std::uint8_t* data, std::size_t size, std::size_t& bad_at);

enum class JsonCheck { kObject, kNotJson, kNotObject, kTooDeep, kLoneSurrogate };

// Classifies text as one JSON value: an object, another value, too deep, not JSON, or a
// string escape \uD800-\uDFFF that is not a high-low surrogate pair (then *where, if given,
// is the offset of its backslash).
JsonCheck json_check(const char* text, std::size_t size, std::size_t* where = nullptr);

}  // namespace lqtrack
