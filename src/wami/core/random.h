// Counter-based and sequential random numbers that give the same values on every machine, compiler and
// thread count (std:: distributions are implementation-defined, so they are not used for anything that
// reaches a file). Seeds are passed in; nothing here holds global state.
#pragma once

#include <cmath>
#include <cstdint>

namespace wami {


// splitmix64 finaliser: a strong 64-bit mix.
inline std::uint64_t Mix64(std::uint64_t x) {
  x ^= x >> 30;
  x *= 0xbf58476d1ce4e5b9ULL;
  x ^= x >> 27;
  x *= 0x94d049bb133111ebULL;
  x ^= x >> 31;
  return x;
}
inline std::uint64_t Hash(std::uint64_t a, std::uint64_t b) { return Mix64(a * 0x9E3779B97F4A7C15ULL + Mix64(b)); }
inline std::uint64_t Hash(std::uint64_t a, std::uint64_t b, std::uint64_t c) { return Hash(Hash(a, b), c); }
// Uniform in [0, 1) from the top 53 bits.
inline double UnitFromBits(std::uint64_t h) { return double(h >> 11) * 0x1.0p-53; }

// A sequential stream (splitmix64), for scene layout and trajectories.
class Rng {
 public:
  explicit Rng(std::uint64_t seed) : state_(Mix64(seed + 0x51ED2701ULL)) {}
  // An independent stream named by `stream` (different names never overlap in practice).
  Rng Fork(std::uint64_t stream) const { return Rng(Hash(state_, stream)); }
  std::uint64_t Bits() {
    state_ += 0x9E3779B97F4A7C15ULL;
    return Mix64(state_);
  }
  double Uniform() { return UnitFromBits(Bits()); }
  double Uniform(double lo, double hi) { return lo + (hi - lo) * Uniform(); }
  int UniformInt(int lo, int hi_inclusive) {
    return lo + int(Bits() % std::uint64_t(hi_inclusive - lo + 1));
  }
  bool Bernoulli(double p) { return Uniform() < p; }
  double Normal() {  // Box-Muller, one value per call
    const double u1 = 1.0 - Uniform();
    const double u2 = Uniform();
    return std::sqrt(-2.0 * std::log(u1)) * std::cos(6.283185307179586 * u2);
  }
  double Normal(double sigma) { return sigma * Normal(); }

 private:
  std::uint64_t state_;
};

}  // namespace wami
