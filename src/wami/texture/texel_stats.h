// Per-texel summary of the statistical texture model, as the renderer and detection read it. One struct
// per texel (20 bytes), so that a render's lookup touches one cache line.
#pragma once

#include <cstdint>
#include <vector>

namespace wami {

enum TexelState : std::uint8_t {
  kTexelNoSurface = 0,  // (render masks only) the ray hit nothing
  kTexelObserved = 1,   // the texel's own observations
  kTexelFilled = 2,     // never seen; value spread from neighbouring texels
  kTexelUnknown = 3,    // never seen and nothing near it was either
  kTexelGuessed = 4,    // on the ground skirt (ground_skirt.h): a surface guessed beyond the mesh, seen or filled
};

struct TexelSummary {
  float median;          // grey level in the model's photometric scale; NaN for kTexelUnknown
  float spread;          // robust 1-sigma: half the 16-84 % interquantile range, grey levels
  float q05, q95;        // 5 % and 95 % quantiles (glinting texels have a long upper tail)
  std::uint16_t count;   // observations (saturates at 65535)
  std::uint8_t state;    // TexelState
};

struct TexelStats {
  std::vector<TexelSummary> texels;
  std::size_t size() const { return texels.size(); }
  const TexelSummary& operator[](std::size_t i) const { return texels[i]; }
};

}  // namespace wami
