// The C++ tests' one check helper: every failed check prints one line and is counted; main
// returns finish(), non-zero if any check failed.
#pragma once

#include <cmath>
#include <cstdio>
#include <cstring>

#include "lqtrack/status.hpp"

namespace lqtrack::test {

inline int& failures() {
  static int n = 0;
  return n;
}

inline bool check(bool ok, const char* what) {
  if (!ok) {
    ++failures();
    std::fprintf(stderr, "FAIL: %s\n", what);
  }
  return ok;
}

// |got - want| <= tol, printing both at full precision when not.
inline bool check_close(double got, double want, double tol, const char* what) {
  const bool ok = std::fabs(got - want) <= tol;
  if (!ok) {
    ++failures();
    std::fprintf(stderr, "FAIL: %s: got %.17g, expected %.17g (|diff| %.3g > %.3g)\n", what, got,
                 want, std::fabs(got - want), tol);
  }
  return ok;
}

// ok, printing the value behind it and what it was compared with when not.
inline bool check_value(bool ok, const char* what, double got, double want) {
  if (!ok) {
    ++failures();
    std::fprintf(stderr, "FAIL: %s (got %.17g, expected %.17g)\n", what, got, want);
  }
  return ok;
}

// The error's message contains `part`.
inline bool check_msg(const Error& err, const char* part, const char* what) {
  const bool ok = std::strstr(err.message, part) != nullptr;
  if (!ok) {
    ++failures();
    std::fprintf(stderr, "FAIL: %s: message '%s' lacks '%s'\n", what, err.message, part);
  }
  return ok;
}

inline int finish(const char* suite) {
  if (failures()) {
    std::fprintf(stderr, "%s: %d check(s) failed\n", suite, failures());
    return 1;
  }
  std::printf("%s: all checks passed\n", suite);
  return 0;
}

}  // namespace lqtrack::test
