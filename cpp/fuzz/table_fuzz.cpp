// libFuzzer entry point for the table reader: whatever the bytes, load_buffer must return a
// status without reading outside the buffer, and a loaded table -- a view into those bytes --
// must be readable end to end.
#include <cstddef>
#include <cstdint>
#include <cstdlib>
#include <cstring>

#include "lqtrack/table.hpp"

namespace lqtrack::fuzz {
// The status of the last load with no expectations, for the standalone driver's statistics.
int g_last_status = 0;
}  // namespace lqtrack::fuzz

namespace {

// Reads every value through the public accessors (ASan checks each access).
double touch(const lqtrack::Table& t) {
  const std::int64_t J = t.axes(), n = t.states(), nf = t.feedback(), m = t.inputs(),
                     p = t.outputs();
  double sum = 0.0;
  for (std::int64_t k = 0; k < t.samples(); ++k) {
    for (std::int64_t i = 0; i < J * m * nf; ++i) sum += t.G(k)[i];
    for (std::int64_t i = 0; i < J * p; ++i) sum += t.r(k)[i];
    using T = lqtrack::Table;
    if (t.has_section(T::kUff)) for (std::int64_t i = 0; i < J * m; ++i) sum += t.u_ff(k)[i];
    if (t.has_section(T::kH)) for (std::int64_t i = 0; i < J * n; ++i) sum += t.h(k)[i];
    if (t.has_section(T::kX)) for (std::int64_t i = 0; i < J * n; ++i) sum += t.x_opt(k)[i];
    if (t.has_section(T::kY)) for (std::int64_t i = 0; i < J * p; ++i) sum += t.y_opt(k)[i];
    if (t.has_section(T::kU)) for (std::int64_t i = 0; i < J * m; ++i) sum += t.u_opt(k)[i];
  }
  for (std::int64_t i = 0; i < t.preview_rows(); ++i) {
    for (std::int64_t c = 0; c < J * m * p; ++c) sum += t.kernel(i)[c];
  }
  for (std::int64_t i = 0; i < J * m * p; ++i) sum += t.F()[i] + t.Kv()[i];
  for (int i = 0; i < t.model_size(); ++i) sum += t.model()[i];
  // The text sections are views into the input too: read every byte.
  for (char c : t.provenance()) sum += static_cast<unsigned char>(c);
  for (char c : t.plant_model()) sum += static_cast<unsigned char>(c);
  return sum;
}

void check(const lqtrack::Table& t, lqtrack::Status s, const lqtrack::Error& err) {
  const bool ok = s == lqtrack::Status::kOk;
  // A refusal leaves the table empty and explains itself; a success is complete.
  if (ok != t.loaded() || ok != err.ok() || s != err.status) std::abort();
  if (!ok && err.message[0] == '\0') std::abort();
  if (!ok && std::memchr(err.message, '\0', sizeof err.message) == nullptr) std::abort();
  if (ok) {
    volatile double sink = touch(t);
    (void)sink;
  }
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  lqtrack::Table table;
  lqtrack::Error err;
  const lqtrack::Status s = table.load_buffer(data, size, lqtrack::TableExpect{}, err);
  lqtrack::fuzz::g_last_status = static_cast<int>(s);
  check(table, s, err);

  if (s != lqtrack::Status::kOk) return 0;
  // Again into the same object, with a controller's expectations.
  lqtrack::TableExpect expect;
  expect.axes = 2;
  expect.period = 0.01;
  expect.need_trajectory = true;
  const lqtrack::Status s2 = table.load_buffer(data, size, expect, err);
  check(table, s2, err);
  return 0;
}
