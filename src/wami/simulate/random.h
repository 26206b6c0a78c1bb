// Procedural noise for the simulator's textures and terrain; the random number generators themselves
// live in core/random.h.
#pragma once

#include <cmath>
#include <cstdint>

#include "wami/core/random.h"

namespace wami::sim {

using wami::Hash;
using wami::Mix64;
using wami::Rng;
using wami::UnitFromBits;

// Lattice values for ValueNoise: a fixed 256 x 256 table of uniform values in [-1, 1), built once.
// Looking values up costs a quarter of hashing them, which matters: texture is half of the render time.
struct NoiseLattice {
  static constexpr int kSize = 256;
  float value[kSize * kSize];
  NoiseLattice() {
    for (int k = 0; k < kSize * kSize; ++k) value[k] = float(2.0 * UnitFromBits(Mix64(0x1a77ULL + std::uint64_t(k))) - 1.0);
  }
  static const NoiseLattice& Get() {
    static const NoiseLattice lattice;
    return lattice;
  }
};

// Value noise in [-1, 1] with cubic (C1) interpolation, lattice spacing 1. `seed` shifts the lattice
// (and flips it), so different seeds give uncorrelated fields; the pattern repeats every 256 cells.
[[gnu::always_inline]] inline float ValueNoise(std::uint32_t seed, float x, float y) {
  const float fx = std::floor(x), fy = std::floor(y);
  const std::int32_t i = std::int32_t(fx) + std::int32_t(seed & 0xffu), j = std::int32_t(fy) + std::int32_t((seed >> 8) & 0xffu);
  const float tx = x - fx, ty = y - fy;
  const float sx = tx * tx * (3 - 2 * tx);
  const float sy = ty * ty * (3 - 2 * ty);
  const float* v = NoiseLattice::Get().value;
  constexpr std::int32_t m = NoiseLattice::kSize - 1;
  const std::int32_t i0 = i & m, i1 = (i + 1) & m, j0 = (j & m) * NoiseLattice::kSize, j1 = ((j + 1) & m) * NoiseLattice::kSize;
  const float sign = (seed >> 16) & 1u ? -1.0f : 1.0f;
  const float a = v[i0 + j0], b = v[i1 + j0], c = v[i0 + j1], d = v[i1 + j1];
  return sign * (a + (b - a) * sx + (c - a) * sy + (a - b - c + d) * sx * sy);
}

// Fractal sum of `octaves` value-noise layers; `x`, `y` in units of the coarsest wavelength. About [-1, 1].
[[gnu::always_inline]] inline float Fbm(std::uint32_t seed, float x, float y, int octaves) {
  float sum = 0, amplitude = 0.5f, norm = 0;
  for (int o = 0; o < octaves; ++o) {
    sum += amplitude * ValueNoise(seed + 1013u * std::uint32_t(o), x, y);
    norm += amplitude;
    x = x * 2.03f + 17.1f;
    y = y * 2.03f - 3.7f;
    amplitude *= 0.5f;
  }
  return sum / norm;
}

}  // namespace wami::sim
