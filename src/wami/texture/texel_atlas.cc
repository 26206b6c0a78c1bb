#include "wami/texture/texel_atlas.h"

#include <fmt/format.h>

#include <algorithm>
#include <cmath>
#include <unordered_map>

#include "wami/core/error.h"

namespace wami {

namespace {

double NeededResolution(const Eigen::Vector3f& a, const Eigen::Vector3f& b, const Eigen::Vector3f& c, double texel_size_m) {
  const double longest = std::max({(b - a).norm(), (c - b).norm(), (a - c).norm()});
  const double area = 0.5 * double((b - a).cross(c - a).norm());
  return std::max(std::sqrt(area) / texel_size_m, longest / (4 * texel_size_m));
}

}  // namespace

void SubdivideForTexels(std::vector<Eigen::Vector3f>* vertices, std::vector<std::array<std::uint32_t, 3>>* faces,
                        double texel_size_m, int max_resolution) {
  WAMI_CHECK(texel_size_m > 0 && max_resolution >= 1);
  for (int round = 0; round < 16; ++round) {
    std::unordered_map<std::uint64_t, std::uint32_t> midpoint;  // edge (lo << 32 | hi) -> new vertex
    auto mid = [&](std::uint32_t i, std::uint32_t j) {
      const std::uint64_t key = (std::uint64_t(std::min(i, j)) << 32) | std::max(i, j);
      const auto [it, inserted] = midpoint.emplace(key, std::uint32_t(vertices->size()));
      if (inserted) vertices->push_back(0.5f * ((*vertices)[i] + (*vertices)[j]));
      return it->second;
    };
    std::vector<std::array<std::uint32_t, 3>> out;
    out.reserve(faces->size());
    bool split = false;
    for (const auto& f : *faces) {
      if (NeededResolution((*vertices)[f[0]], (*vertices)[f[1]], (*vertices)[f[2]], texel_size_m) <= max_resolution) {
        out.push_back(f);
        continue;
      }
      split = true;
      const std::uint32_t ab = mid(f[0], f[1]), bc = mid(f[1], f[2]), ca = mid(f[2], f[0]);
      out.push_back({f[0], ab, ca}), out.push_back({ab, f[1], bc}), out.push_back({ca, bc, f[2]}), out.push_back({ab, bc, ca});
    }
    *faces = std::move(out);
    if (!split) return;
  }
}

TexelAtlas::TexelAtlas(const std::vector<Eigen::Vector3f>& vertices,
                       const std::vector<std::array<std::uint32_t, 3>>& faces, double texel_size_m, int max_resolution)
    : texel_size_m_(texel_size_m) {
  WAMI_CHECK(texel_size_m > 0 && max_resolution >= 1 && max_resolution <= kMaxResolution);
  resolution_.resize(faces.size());
  for (std::size_t t = 0; t < faces.size(); ++t) {
    const auto& f = faces[t];
    const Eigen::Vector3f &a = vertices[f[0]], &b = vertices[f[1]], &c = vertices[f[2]];
    const double r = NeededResolution(a, b, c, texel_size_m);
    resolution_[t] = std::uint8_t(std::clamp(int(std::ceil(r - 1e-6)), 1, max_resolution));
  }
  BuildOffsets();
}

TexelAtlas TexelAtlas::FromResolutions(std::vector<std::uint8_t> resolution, double texel_size_m) {
  TexelAtlas atlas;
  atlas.texel_size_m_ = texel_size_m;
  for (std::uint8_t r : resolution)
    if (r == 0) throw Error("texel atlas: a triangle with resolution 0");
  atlas.resolution_ = std::move(resolution);
  atlas.BuildOffsets();
  return atlas;
}

void TexelAtlas::TexelsAt16(const int* active, const unsigned* triangle, const float* b1, const float* b2,
                            std::uint32_t* texel) const {
  // Gathers first (scalar loads), then branch-free arithmetic over the lanes, which the compiler
  // vectorises; inactive lanes compute on triangle 0 at (0, 0) and are masked at the end.
  alignas(16) std::uint32_t first[16];
  alignas(16) std::int32_t res[16];
  alignas(16) float u[16], v[16];
  for (int k = 0; k < 16; ++k) {
    const std::uint32_t t = active[k] ? triangle[k] : 0;
    first[k] = first_[t], res[k] = resolution_[t];
    u[k] = active[k] ? b1[k] : 0.0f, v[k] = active[k] ? b2[k] : 0.0f;
  }
  for (int k = 0; k < 16; ++k) texel[k] = active[k] ? first[k] + LocalTexel(res[k], u[k], v[k]) : 0u;
}

void TexelAtlas::BuildOffsets() {
  first_.resize(resolution_.size() + 1);
  std::uint64_t total = 0;
  for (std::size_t t = 0; t < resolution_.size(); ++t) {
    first_[t] = std::uint32_t(total);
    total += std::uint64_t(resolution_[t]) * resolution_[t];
    if (total > 0xFFFFFFF0ULL)
      throw Error(fmt::format("texture: more than 4 billion texels at {} m; use a larger texel size", texel_size_m_));
  }
  first_.back() = std::uint32_t(total);
}

}  // namespace wami
