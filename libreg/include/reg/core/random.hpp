#pragma once
// Fully specified pseudo-random numbers (splitmix64, Steele et al. 2014), so that phantoms,
// noise and sampling are bit-identical on every platform and for any thread count
// (std::normal_distribution is not specified bit-for-bit across standard libraries).
#include <cmath>
#include <cstdint>

namespace reg {

inline std::uint64_t splitmix64(std::uint64_t x) {
  x += 0x9E3779B97F4A7C15ull;
  x = (x ^ (x >> 30)) * 0xBF58476D1CE4E5B9ull;
  x = (x ^ (x >> 27)) * 0x94D049BB133111EBull;
  return x ^ (x >> 31);
}

// The top 53 bits of a 64-bit value as a double in [0, 1).
inline double unit_interval(std::uint64_t bits) { return static_cast<double>(bits >> 11) * (1.0 / 9007199254740992.0); }

// A sequential stream: uniform in [0, 1) and standard normal (Box–Muller, cosine branch).
struct SplitMixRng {
  std::uint64_t state;
  explicit SplitMixRng(std::uint64_t seed) : state(splitmix64(seed)) {}
  std::uint64_t next() { return state = splitmix64(state); }
  double uniform() { return unit_interval(next()); }
  double normal() {
    const double u1 = 1.0 - uniform(), u2 = uniform();
    return std::sqrt(-2.0 * std::log(u1)) * std::cos(2 * 3.14159265358979323846 * u2);
  }
};

// Two independent standard normal numbers from a (seed, index) pair, e.g. per voxel: the
// value depends on the index only, never on which thread draws it.
inline void hashed_normals(std::uint64_t seed, std::uint64_t index, double& n1, double& n2) {
  const std::uint64_t a = splitmix64(seed ^ splitmix64(index * 2 + 1));
  const std::uint64_t b = splitmix64(a ^ 0x5851F42D4C957F2Dull);
  const double u1 = 1.0 - unit_interval(a), u2 = unit_interval(b);
  const double r = std::sqrt(-2.0 * std::log(u1));
  n1 = r * std::cos(2 * 3.14159265358979323846 * u2);
  n2 = r * std::sin(2 * 3.14159265358979323846 * u2);
}

}  // namespace reg
