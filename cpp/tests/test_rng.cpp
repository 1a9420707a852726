// The noise generator's normals against the exact N(0, 1): the ziggurat's layer geometry, then
// 2^21 draws checked for moments, tail probabilities, binned frequencies, the Kolmogorov distance
// and serial independence, the tail sampler alone in 2^24 draws, determinism per seed; Box-Muller
// normals (written out below) pass the same checks. Every bound comes from the sample size (5
// standard errors of the estimator, or a false-alarm probability below 1e-6), every value from
// the normal distribution's closed forms (moments E x^{2k} = (2k - 1)!!, P(|X| > t) =
// erfc(t / sqrt 2)). Plain main(): prints each failure, returns non-zero.
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstring>
#include <vector>

#include "lqtrack/rng.hpp"
#include "check.hpp"

namespace {

using lqtrack::test::check;
using lqtrack::test::check_close;
using lqtrack::test::check_value;

using lqtrack::Rng;
using lqtrack::ZigguratLayers;

// P(X > t) for X ~ N(0, 1), accurate in the tails.
double upper(double t) { return 0.5 * std::erfc(t / std::sqrt(2.0)); }

void test_layers() {
  const ZigguratLayers& z = lqtrack::ziggurat_layers();
  const int C = ZigguratLayers::kLayers;
  // Marsaglia and Tsang (2000) publish r = 3.6541528853610088 and v = 0.00492867323399 for 256
  // layers (v good to about 11 digits).
  check_value(std::fabs(z.R - 3.6541528853610088) < 1e-15, "ziggurat R", z.R, 3.6541528853610088);
  check_value(std::fabs(z.V - 0.00492867323399) < 5e-14, "ziggurat V", z.V, 0.00492867323399);
  // The base layer, width x[0] = V / f(R), has area V: the rectangle [0, R] x [0, f(R)] plus the
  // tail integral of f beyond R (composite Simpson over [R, R + 12], 2^14 intervals).
  const int n = 1 << 14;
  const double h = 12.0 / n;
  double tail = 0.0;
  for (int k = 0; k <= n; ++k) {
    const double t = z.R + k * h;
    tail += (k == 0 || k == n ? 1.0 : (k % 2 ? 4.0 : 2.0)) * std::exp(-0.5 * t * t);
  }
  tail *= h / 3.0;
  const double fR = std::exp(-0.5 * z.R * z.R);
  check_value(std::fabs(z.x[0] * fR - (z.R * fR + tail)) < 1e-15, "base layer area = V",
        z.x[0] * fR, z.R * fR + tail);
  bool decreasing = true, heights = true, areas = true;
  for (int i = 1; i < C; ++i) {
    decreasing = decreasing && z.x[i + 1] < z.x[i];
    heights = heights && std::fabs(z.f[i] - std::exp(-0.5 * z.x[i] * z.x[i])) < 1e-15;
    // Layer i = [0, x[i]] x [f(x[i]), f(x[i + 1])]; the top one (i = C - 1) ends at f(0) = 1, so
    // its area is the check that R closes the recursion.
    const double area = z.x[i] * (z.f[i + 1] - z.f[i]);
    if (!(std::fabs(area - z.V) < 1e-12 * z.V)) {
      areas = false;
      std::printf("layer %d: area %.17g, V %.17g\n", i, area, z.V);
    }
  }
  check(decreasing && z.x[C] == 0.0 && z.f[C] == 1.0, "layers x[1] = R > x[2] > ... > x[256] = 0");
  check(heights, "f[i] = exp(-x[i]^2 / 2)");
  check(areas, "every layer has area V (top layer included)");
  for (int i = 0; i < C; ++i) {
    if (z.ratio[i] != z.x[i + 1] / z.x[i]) {
      check_value(false, "ratio[i] = x[i + 1] / x[i]", i, 0);
      break;
    }
  }
}

// Mean, variance and higher moments within 5 standard errors: the estimator of E X^k from N draws
// has standard error sqrt((E X^{2k} - (E X^k)^2) / N).
void check_moments(const std::vector<double>& x) {
  const double N = static_cast<double>(x.size());
  double m[9] = {};
  for (double v : x) {
    double p = 1.0;
    for (int k = 1; k <= 8; ++k) m[k] += (p *= v);
  }
  const double exact[17] = {1, 0, 1, 0, 3, 0, 15, 0, 105, 0, 945, 0, 10395, 0, 135135, 0, 2027025};
  for (int k = 1; k <= 8; ++k) {
    const double est = m[k] / N;
    const double se = std::sqrt((exact[2 * k] - exact[k] * exact[k]) / N);
    char what[64];
    std::snprintf(what, sizeof what, "moment E X^%d = %g within 5 standard errors", k, exact[k]);
    check_value(std::fabs(est - exact[k]) < 5.0 * se, what, est, exact[k] + 5.0 * se);
  }
}

// Counts beyond t within 5 binomial standard deviations; the tail beyond R is the ziggurat's tail
// sampler, the rest its layers.
void check_tails(const std::vector<double>& x, double R) {
  const double N = static_cast<double>(x.size());
  const double ts[] = {0.0, 0.5, 1.0, 2.0, 3.0, R - 0.05, R, R + 0.05, 4.0, 4.5};
  for (double t : ts) {
    for (int side = 0; side < 2; ++side) {
      double count = 0;
      for (double v : x) count += side == 0 ? (v > t) : (v < -t);
      const double p = upper(t);
      const double sd = std::sqrt(N * p * (1.0 - p));
      char what[80];
      std::snprintf(what, sizeof what, "P(%sX > %g) = %.6g within 5 sd", side ? "-" : "", t, p);
      check_value(std::fabs(count - N * p) < 5.0 * sd + 1.0, what, count, N * p);
    }
  }
}

// Pearson's chi-square over 80 bins of width 0.1 on [-4, 4] plus the two tails (every expected
// count above 30 at N = 2^21), its Wilson-Hilferty normal score below 5.
void check_bins(const std::vector<double>& x) {
  const int bins = 82;
  std::vector<double> count(bins, 0.0);
  for (double v : x) {
    int b = 0;
    if (v >= 4.0) b = bins - 1;
    else if (v >= -4.0) b = std::min(bins - 2, 1 + static_cast<int>(std::floor((v + 4.0) * 10.0)));
    ++count[b];
  }
  const double N = static_cast<double>(x.size());
  double chi2 = 0.0, min_expected = N;
  for (int b = 0; b < bins; ++b) {
    const double lo = b == 0 ? -INFINITY : -4.0 + 0.1 * (b - 1);
    const double hi = b == bins - 1 ? INFINITY : -4.0 + 0.1 * b;
    const double p = upper(lo) - upper(hi);
    const double e = N * p;
    min_expected = std::min(min_expected, e);
    chi2 += (count[b] - e) * (count[b] - e) / e;
  }
  const double df = bins - 1;
  const double z = (std::cbrt(chi2 / df) - (1.0 - 2.0 / (9.0 * df))) / std::sqrt(2.0 / (9.0 * df));
  check_value(min_expected > 30.0, "chi-square bins all expect > 30 counts", min_expected, 30.0);
  check_value(z < 5.0, "chi-square (81 df) Wilson-Hilferty score < 5", z, 5.0);
}

// Kolmogorov distance to the normal CDF: by the Dvoretzky-Kiefer-Wolfowitz inequality (Massart's
// constant) P(D > eps) <= 2 exp(-2 N eps^2), so eps for a false-alarm probability of 1e-6.
void check_ks(std::vector<double> x) {
  std::sort(x.begin(), x.end());
  const double N = static_cast<double>(x.size());
  double D = 0.0;
  for (std::size_t i = 0; i < x.size(); ++i) {
    const double F = x[i] < 0.0 ? upper(-x[i]) : 1.0 - upper(x[i]);
    D = std::max(D, std::max(F - static_cast<double>(i) / N, static_cast<double>(i + 1) / N - F));
  }
  const double eps = std::sqrt(std::log(2.0 / 1e-6) / (2.0 * N));
  check_value(D < eps, "Kolmogorov distance below the DKW bound (false alarm 1e-6)", D, eps);
}

// Successive draws uncorrelated, and their squares too (the layer index and the value come
// from one xoshiro output; a leak between draws would show here), within 5 standard errors:
// E[X Y] = 0 with variance 1, E[X^2 Y^2] = 1 with variance E X^4 E Y^4 - 1 = 8.
void check_serial(const std::vector<double>& x) {
  const double N = static_cast<double>(x.size() - 1);
  double xy = 0.0, x2y2 = 0.0;
  for (std::size_t i = 0; i + 1 < x.size(); ++i) {
    xy += x[i] * x[i + 1];
    x2y2 += x[i] * x[i] * x[i + 1] * x[i + 1];
  }
  check_value(std::fabs(xy / N) < 5.0 / std::sqrt(N), "lag-1 E[X Y] = 0", xy / N, 5.0 / std::sqrt(N));
  check_value(std::fabs(x2y2 / N - 1.0) < 5.0 * std::sqrt(8.0 / N), "lag-1 E[X^2 Y^2] = 1", x2y2 / N,
        1.0 + 5.0 * std::sqrt(8.0 / N));
}

void check_normal_sample(const std::vector<double>& x, double R) {
  check_moments(x);
  check_tails(x, R);
  check_bins(x);
  check_ks(x);
  check_serial(x);
}

void test_ziggurat_distribution() {
  const int N = 1 << 21;
  std::vector<double> x(N);
  Rng rng(20261213);
  rng.normals(x.data(), N);
  check_normal_sample(x, lqtrack::ziggurat_layers().R);
}

// The tail beyond R comes from its own sampler, about 1 draw in 3,900: 2^24 draws give some 4,300
// there. Given |X| > R, X is a normal truncated to (R, inf): mean lambda = phi(R) / Q(R), variance
// 1 + R lambda - lambda^2 (Mills' ratio). The count within 5 binomial sd, mean and variance
// within 5 standard errors, the conditional CDF 1 - Q(x) / Q(R) within the DKW bound at 1e-6.
void test_ziggurat_tail() {
  const double R = lqtrack::ziggurat_layers().R;
  const int N = 1 << 24, chunk = 4096;
  std::vector<double> tail, buf(chunk);
  Rng rng(4242);
  for (int done = 0; done < N; done += chunk) {
    rng.normals(buf.data(), chunk);
    for (double v : buf) {
      if (std::fabs(v) > R) tail.push_back(std::fabs(v));
    }
  }
  const double Q = upper(R), n = static_cast<double>(tail.size());
  const double p = 2.0 * Q, sd = std::sqrt(N * p * (1.0 - p));
  check_value(std::fabs(n - N * p) < 5.0 * sd, "P(|X| > R) = 2 Q(R) within 5 sd", n, N * p);
  const double lambda = std::exp(-0.5 * R * R) / std::sqrt(2.0 * std::acos(-1.0)) / Q;
  const double var = 1.0 + R * lambda - lambda * lambda;
  double sum = 0.0, sum2 = 0.0;
  for (double v : tail) sum += v;
  const double mean = sum / n;
  for (double v : tail) sum2 += (v - lambda) * (v - lambda);
  check_value(std::fabs(mean - lambda) < 5.0 * std::sqrt(var / n), "E[X | X > R] (Mills' ratio)", mean,
        lambda);
  // Its raw moments m_k = R^{k-1} lambda + (k - 1) m_{k-2} (integration by parts) give the fourth
  // central moment, and so the standard error of the variance estimate.
  double m[5] = {1.0, lambda, 0, 0, 0};
  for (int k = 2; k <= 4; ++k) m[k] = std::pow(R, k - 1) * lambda + (k - 1) * m[k - 2];
  const double l = lambda;
  const double mu4 = m[4] - 4 * l * m[3] + 6 * l * l * m[2] - 3 * l * l * l * l;
  check(std::fabs(m[2] - lambda * lambda - var) < 1e-12, "truncated normal moments agree");
  check_value(std::fabs(sum2 / n - var) < 5.0 * std::sqrt((mu4 - var * var) / n), "Var[X | X > R]",
        sum2 / n, var);
  std::sort(tail.begin(), tail.end());
  double D = 0.0;
  for (std::size_t i = 0; i < tail.size(); ++i) {
    const double F = 1.0 - upper(tail[i]) / Q;
    D = std::max(D, std::max(F - static_cast<double>(i) / n, static_cast<double>(i + 1) / n - F));
  }
  const double eps = std::sqrt(std::log(2.0 / 1e-6) / (2.0 * n));
  check_value(D < eps, "tail Kolmogorov distance below the DKW bound (false alarm 1e-6)", D, eps);
}

void test_determinism() {
  Rng a(7), b(7), c(8);
  double batch[1000];
  a.normals(batch, 1000);
  bool same = true, differs = false;
  for (double v : batch) {
    const double w = b.normal();
    same = same && std::memcmp(&v, &w, sizeof v) == 0;
    differs = differs || c.normal() != v;
  }
  check(same, "normals(out, n) = n calls of normal(), bit for bit");
  check(differs, "another seed gives another stream");
  a.reseed(7);
  double again[1000];
  a.normals(again, 1000);
  check(std::memcmp(batch, again, sizeof batch) == 0, "reseed repeats the stream");

}

// Box-Muller normals pass the same checks (the test is fair to an exact generator).
void test_box_muller_distribution() {
  const int N = 1 << 21;
  std::vector<double> x(N);
  Rng rng(99);
  for (int k = 0; k < N; k += 2) {
    const double radius = std::sqrt(-2.0 * std::log(1.0 - rng.uniform()));  // log of (0, 1]
    const double angle = 6.283185307179586476925286766559 * rng.uniform();
    x[k] = radius * std::cos(angle);
    x[k + 1] = radius * std::sin(angle);
  }
  check_normal_sample(x, lqtrack::ziggurat_layers().R);
}

}  // namespace

int main() {
  test_layers();
  test_ziggurat_distribution();
  test_ziggurat_tail();
  test_determinism();
  test_box_muller_distribution();
  return lqtrack::test::finish("test_rng");
}
