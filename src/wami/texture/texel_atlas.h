// Texels of a triangle mesh: each triangle is cut into r x r equal sub-triangles (r per triangle, from
// its longest edge and the texel size), and each sub-triangle is one texel. No UV unwrapping, so any mesh
// (2.5D grid meshes with steep wall facets, or an OBJ from elsewhere) gets texels of about the same size
// on roofs, ground and walls.
//
// Barycentric frame: (b1, b2) are the weights of a face's second and third vertex (Embree's hit u, v).
// Texel k of a triangle of resolution r: row j = floor(b2 r), column i = floor(b1 r); in row j the texels
// alternate lower, upper sub-triangle (2 (r - j) - 1 of them) and rows start at j (2 r - j).
#pragma once

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <algorithm>
#include <array>
#include <cstdint>
#include <vector>

namespace wami {

class TexelAtlas {
 public:
  static constexpr int kMaxResolution = 255;

  TexelAtlas() = default;
  // Resolution per triangle: ceil(max(sqrt(area), longest edge / 4) / texel_size_m), at most
  // `max_resolution`: texels of about texel_size_m^2 (one per image pixel footprint at the GSD), and
  // slivers (the steep wall facets of a 2.5D mesh) cut finely enough along their long side. Throws wami::Error when the texels would not fit in
  // 32-bit indices.
  TexelAtlas(const std::vector<Eigen::Vector3f>& vertices, const std::vector<std::array<std::uint32_t, 3>>& faces,
             double texel_size_m, int max_resolution);

  std::size_t triangle_count() const { return resolution_.size(); }
  std::uint32_t texel_count() const { return first_.empty() ? 0 : first_.back(); }
  double texel_size_m() const { return texel_size_m_; }
  int resolution(std::uint32_t triangle) const { return resolution_[triangle]; }
  std::uint32_t first(std::uint32_t triangle) const { return first_[triangle]; }
  std::uint32_t end(std::uint32_t triangle) const { return first_[triangle + 1]; }  // one past its last texel

  // The index within a triangle of resolution r of the texel holding (b1, b2), clamped onto the triangle:
  // selects, not branches (which half of a texel square a ray hits is a coin toss), so that a loop over
  // lanes vectorises.
  static std::uint32_t LocalTexel(int r, float b1, float b2) {
    const float x = b1 * float(r), y = b2 * float(r);
    const int j = std::min(std::max(int(y), 0), r - 1);
    const int i = std::min(std::max(int(x), 0), r - 1 - j);
    const int upper = int((x - float(i)) + (y - float(j)) > 1.0f) & int(i + j < r - 1);
    return std::uint32_t(j * (2 * r - j) + 2 * i + upper);
  }
  // The texel holding barycentric position (b1, b2) of `triangle` (clamped onto the triangle).
  std::uint32_t TexelAt(std::uint32_t triangle, float b1, float b2) const {
    return first_[triangle] + LocalTexel(resolution_[triangle], b1, b2);
  }
  // TexelAt of 16 lanes at once, the same numbers (lanes with active[i] == 0 give 0): the arithmetic
  // vectorises (3.6 against 5.4 ns a texel here; a renderer casting a ray per pixel spent a fifth of
  // its time in the branchy scalar version).
  void TexelsAt16(const int* active, const unsigned* triangle, const float* b1, const float* b2,
                  std::uint32_t* texel) const;

  // Calls fn(local_index, b1, b2) for the centroid of every texel of a triangle of resolution r, in
  // index order.
  template <class Fn>
  static void ForEachTexel(int r, Fn&& fn) {
    const float inv = 1.0f / float(r);
    int k = 0;
    for (int j = 0; j < r; ++j)
      for (int i = 0; i < r - j; ++i) {
        fn(k++, (float(i) + 1.0f / 3.0f) * inv, (float(j) + 1.0f / 3.0f) * inv);
        if (i + j < r - 1) fn(k++, (float(i) + 2.0f / 3.0f) * inv, (float(j) + 2.0f / 3.0f) * inv);
      }
  }

  const std::vector<std::uint8_t>& resolutions() const { return resolution_; }
  // Rebuilds from stored resolutions (a model file); throws wami::Error on a 0 resolution.
  static TexelAtlas FromResolutions(std::vector<std::uint8_t> resolution, double texel_size_m);

 private:
  void BuildOffsets();
  double texel_size_m_ = 0;
  std::vector<std::uint8_t> resolution_;
  std::vector<std::uint32_t> first_;  // triangle_count + 1 entries
};

// Splits (midpoints, four children, shared midpoints so neighbours stay connected) every triangle that
// would need more than `max_resolution` texels along an edge, until none does (at most 16 rounds).
void SubdivideForTexels(std::vector<Eigen::Vector3f>* vertices, std::vector<std::array<std::uint32_t, 3>>* faces,
                        double texel_size_m, int max_resolution);

}  // namespace wami
