// Seeded pseudo-random numbers for the emulated hardware's measurement noise. Written out here
// (xoshiro256** seeded by splitmix64, normals by the ziggurat method) rather than
// taken from <random>, whose distributions are implementation-defined: a seed gives the same run
// bit for bit.
#pragma once

#include <cstdint>

namespace lqtrack {

struct ZigguratLayers;

class Rng {
 public:
  explicit Rng(std::uint64_t seed = 1) { reseed(seed); }
  // State from four splitmix64 outputs of the seed (any seed, 0 included, is valid).
  void reseed(std::uint64_t seed);
  std::uint64_t next_u64();  // xoshiro256**
  double uniform();          // in [0, 1), 53 random bits

  // Standard normals by the ziggurat method (Marsaglia and Tsang 2000, 256 layers), exact in
  // distribution, with no logarithm, exponential or sine on 98.5 % of draws: one xoshiro
  // output, one table lookup, one multiply. Layer index, sign and value come from disjoint bits
  // of that output (Doornik 2005). normals(out, n) gives what n calls of normal() give.
  double normal();
  void normals(double* out, int n);

 private:
  double ziggurat(const ZigguratLayers& z);
  bool ziggurat_edge(const ZigguratLayers& z, int layer, double u, double& out);  // slow path

  std::uint64_t s_[4] = {0, 0, 0, 0};
};

// The ziggurat's layers (for the tests), f(x) = exp(-x^2 / 2): x[0] = V / f(R) is the base
// layer's width (the rectangle [0, R] x [0, f(R)] plus the tail beyond R, area V), x[1] = R,
// x[i + 1] from f(x[i + 1]) = f(x[i]) + V / x[i], x[256] = 0; every layer has area V.
struct ZigguratLayers {
  static constexpr int kLayers = 256;
  double R, V;
  double x[kLayers + 1];
  double f[kLayers + 1];        // f(x[i])
  double ratio[kLayers];        // x[i + 1] / x[i]: below it a sample is inside the curve
};
const ZigguratLayers& ziggurat_layers();

}  // namespace lqtrack
