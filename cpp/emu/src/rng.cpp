#include "lqtrack/rng.hpp"

#include <cmath>
#include <cstring>

namespace lqtrack {

namespace {

std::uint64_t splitmix64(std::uint64_t& x) {
  std::uint64_t z = (x += 0x9E3779B97F4A7C15ull);
  z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
  z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
  return z ^ (z >> 31);
}

std::uint64_t rotl(std::uint64_t x, int k) { return (x << k) | (x >> (64 - k)); }

// xoshiro256** (Blackman and Vigna 2018). A local function rather than the member so the
// ziggurat's loop inlines it (a shared library may not inline an exported member).
inline std::uint64_t xoshiro_next(std::uint64_t (&s)[4]) {
  const std::uint64_t result = rotl(s[1] * 5, 7) * 9;
  const std::uint64_t t = s[1] << 17;
  s[2] ^= s[0];
  s[3] ^= s[1];
  s[1] ^= s[2];
  s[0] ^= s[3];
  s[2] ^= t;
  s[3] = rotl(s[3], 45);
  return result;
}

inline double to_uniform(std::uint64_t w) { return static_cast<double>(w >> 11) * 0x1.0p-53; }

// R of 256 equal-area layers under f(x) = exp(-x^2 / 2) (Marsaglia and Tsang 2000): with
// V = R f(R) + int_R^inf f, the recursion f(x[i + 1]) = f(x[i]) + V / x[i] from x[1] = R makes
// the top layer [0, x[255]] x [f(x[255]), 1] of area V too (solved by bisection to 1e-16).
constexpr double kZigguratR = 3.6541528853610088;

ZigguratLayers build_layers() {
  constexpr int C = ZigguratLayers::kLayers;
  ZigguratLayers z{};
  const double R = kZigguratR, fR = std::exp(-0.5 * R * R);
  z.R = R;
  z.V = R * fR + 1.2533141373155002512 * std::erfc(R * 0.70710678118654752440);  // sqrt(pi/2)
  z.x[0] = z.V / fR;
  z.f[0] = std::exp(-0.5 * z.x[0] * z.x[0]);
  z.x[1] = R;
  z.f[1] = fR;
  for (int i = 1; i < C - 1; ++i) {
    z.f[i + 1] = z.f[i] + z.V / z.x[i];
    z.x[i + 1] = std::sqrt(-2.0 * std::log(z.f[i + 1]));
  }
  z.x[C] = 0.0;
  z.f[C] = 1.0;
  for (int i = 0; i < C; ++i) z.ratio[i] = z.x[i + 1] / z.x[i];
  return z;
}

double with_sign(double v, std::uint64_t sign_bit) {
  std::uint64_t b;
  std::memcpy(&b, &v, sizeof b);
  b ^= sign_bit;
  std::memcpy(&v, &b, sizeof v);
  return v;
}

}  // namespace

const ZigguratLayers& ziggurat_layers() {
  static const ZigguratLayers z = build_layers();
  return z;
}

void Rng::reseed(std::uint64_t seed) {
  for (auto& s : s_) s = splitmix64(seed);
}

std::uint64_t Rng::next_u64() { return xoshiro_next(s_); }

double Rng::uniform() { return to_uniform(xoshiro_next(s_)); }

// The ziggurat outside the rectangles (1.5 % of draws), out of line to keep the common path
// short. Layer i >= 1: the point (x, y), y uniform over the layer's height, is kept if under f.
// Layer 0 beyond R: Marsaglia's (1964) exact tail sampler. False: reject, draw again.
bool Rng::ziggurat_edge(const ZigguratLayers& z, int i, double u, double& out) {
  if (i == 0) {
    double x, y;
    do {
      x = -std::log(1.0 - to_uniform(xoshiro_next(s_))) / z.R;  // 1 - uniform in (0, 1]: finite
      y = -std::log(1.0 - to_uniform(xoshiro_next(s_)));
    } while (y + y < x * x);
    out = z.R + x;
    return true;
  }
  const double x = u * z.x[i];
  out = x;
  return z.f[i] + to_uniform(xoshiro_next(s_)) * (z.f[i + 1] - z.f[i]) < std::exp(-0.5 * x * x);
}

inline double Rng::ziggurat(const ZigguratLayers& z) {
  for (;;) {
    // Disjoint bits: 0-7 the layer, 8 the sign, 11-63 the position u in [0, 1) along the layer.
    const std::uint64_t w = xoshiro_next(s_);
    const int i = static_cast<int>(w & 0xFF);
    const std::uint64_t sign = (w & 0x100) << 55;
    const double u = to_uniform(w);
    if (u < z.ratio[i]) return with_sign(u * z.x[i], sign);  // inside the curve: accept
    double x;
    if (ziggurat_edge(z, i, u, x)) return with_sign(x, sign);
  }
}

double Rng::normal() { return ziggurat(ziggurat_layers()); }

void Rng::normals(double* out, int n) {
  const ZigguratLayers& z = ziggurat_layers();
  for (int k = 0; k < n; ++k) out[k] = ziggurat(z);
}

}  // namespace lqtrack
