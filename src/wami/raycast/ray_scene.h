// Ray casting against a static triangle mesh with Embree 3 (BVH build, single rays and 16-ray packets).
//
// Coordinates: whatever local frame the caller builds the scene in, as float32 metres; keep it near the
// origin (a dataset's world frame = CRS - origin) so float precision stays well below a millimetre.
// Thread safety: after construction every query is const and safe from many threads at once.
// Determinism: the BVH is built on `build_threads` threads (1 by default, so that the tree, and with it
// which of two coincident triangles a ray reports, never depends on the thread count).
#pragma once

#include <embree3/rtcore.h>

#include <Eigen/Core>
#include <array>
#include <cstdint>
#include <limits>
#include <memory>
#include <vector>

namespace wami {

inline constexpr std::uint32_t kNoHit = RTC_INVALID_GEOMETRY_ID;

struct RayHit {
  float t = std::numeric_limits<float>::infinity();  // distance along the (unit) direction
  std::uint32_t triangle = kNoHit;                    // index into the triangles given to the scene
  Eigen::Vector3f normal = Eigen::Vector3f::Zero();   // unit geometric normal, facing against the ray
  bool valid() const { return triangle != kNoHit; }
};

// Whether Embree can trace the ray: origin and direction finite and within 1e30, the direction not zero,
// 0 <= t_near < 1e30 (a pose read from a broken file gives others).
bool RayTraceable(const Eigen::Vector3f& origin, const Eigen::Vector3f& dir, float t_near = 0.0f);

class RayScene {
 public:
  // How much the BVH build invests: kHigh (spatial splits) pays off over many queries (rendering many
  // frames), kMedium builds about twice as fast for one pass of queries.
  enum class BuildQuality { kMedium, kHigh };
  // Builds the BVH. Triangles index `vertices`; degenerate triangles are never hit.
  RayScene(const std::vector<Eigen::Vector3f>& vertices, const std::vector<std::array<std::uint32_t, 3>>& triangles,
           int build_threads = 1, BuildQuality quality = BuildQuality::kHigh);
  ~RayScene();
  RayScene(const RayScene&) = delete;
  RayScene& operator=(const RayScene&) = delete;

  std::size_t triangle_count() const { return triangle_count_; }
  bool empty() const { return triangle_count_ == 0; }

  // First hit in (t_near, t_far) along unit direction `dir`; a ray that is not RayTraceable misses (and
  // Occluded says it is not blocked).
  RayHit Intersect(const Eigen::Vector3f& origin, const Eigen::Vector3f& dir, float t_near = 0.0f,
                   float t_far = std::numeric_limits<float>::infinity()) const;
  // Whether anything lies in (t_near, t_far) along `dir`.
  bool Occluded(const Eigen::Vector3f& origin, const Eigen::Vector3f& dir, float t_near = 0.0f,
                float t_far = std::numeric_limits<float>::infinity()) const;

  // Packets of up to 16 coherent rays (valid[i] = -1 for active lanes, 0 otherwise). The caller fills
  // the ray fields (org, dir, tnear, tfar; mask/flags/time are set here). After Intersect16, hit.geomID
  // is kNoHit or 0, hit.primID the triangle, hit.Ng the unnormalised normal, ray.tfar the distance.
  // After Occluded16, ray.tfar is -inf where the ray is blocked. The active lanes must be traceable
  // (RayTraceable below; Embree aborts on others): checking every packet here would cost 3 % of a frame's
  // render, so callers check what their rays come from (a camera pose) once.
  void Intersect16(const int* valid, RTCRayHit16* rays) const;
  void Occluded16(const int* valid, RTCRay16* rays) const;

  // The point of the mesh nearest to `p` (Embree point query over the BVH): hit.t is its distance and
  // hit.triangle its triangle; invalid when no triangle lies within `max_distance`.
  RayHit Closest(const Eigen::Vector3f& p, float max_distance = std::numeric_limits<float>::infinity(),
                 Eigen::Vector3f* closest = nullptr) const;

 private:
  RTCDevice device_ = nullptr;
  RTCScene scene_ = nullptr;
  std::size_t triangle_count_ = 0;
  const float* vertex_data_ = nullptr;        // Embree's vertex buffer (x y z per vertex)
  const unsigned* index_data_ = nullptr;      // Embree's index buffer (3 per triangle)
};

// Closest point to `p` on triangle (a, b, c) (Ericson, Real-Time Collision Detection, 5.1.5).
Eigen::Vector3f ClosestPointOnTriangle(const Eigen::Vector3f& p, const Eigen::Vector3f& a, const Eigen::Vector3f& b,
                                       const Eigen::Vector3f& c);

}  // namespace wami
