#include "wami/raycast/ray_scene.h"

#include <Eigen/Geometry>
#include <fmt/format.h>
#include <tbb/task_arena.h>

#include <cmath>
#include <cstring>
#include <stdexcept>
#include <string>

#include "wami/core/error.h"

namespace wami {

namespace {
void ThrowIfError(RTCDevice device, const char* what) {
  const RTCError e = rtcGetDeviceError(device);
  if (e != RTC_ERROR_NONE) throw Error(fmt::format("Embree failed to {} (error {})", what, int(e)));
}

void PrepareRays(RTCRay16* r) {
  for (int i = 0; i < 16; ++i) {
    r->mask[i] = 0xFFFFFFFFu;
    r->flags[i] = 0;
    r->time[i] = 0.0f;
    r->id[i] = unsigned(i);
  }
}
}  // namespace

bool RayTraceable(const Eigen::Vector3f& origin, const Eigen::Vector3f& dir, float t_near) {
  constexpr float kFar = 1e30f;
  // allFinite first: maxCoeff may pass over a NaN.
  return origin.allFinite() && dir.allFinite() && origin.cwiseAbs().maxCoeff() < kFar && dir.cwiseAbs().maxCoeff() < kFar &&
         dir.squaredNorm() > 0 && t_near >= 0 && t_near < kFar;
}

RayScene::RayScene(const std::vector<Eigen::Vector3f>& vertices,
                   const std::vector<std::array<std::uint32_t, 3>>& triangles, int build_threads, BuildQuality quality) {
  // No "threads=" in the device config: with TBB, Embree turns that into a process-wide limit on TBB's
  // parallelism. The build runs in an arena of `build_threads` instead (Embree's TBB tasks join it).
  device_ = rtcNewDevice("");
  if (!device_) throw Error("Embree could not create a device");
  scene_ = rtcNewScene(device_);
  rtcSetSceneBuildQuality(scene_, quality == BuildQuality::kHigh ? RTC_BUILD_QUALITY_HIGH : RTC_BUILD_QUALITY_MEDIUM);
  triangle_count_ = triangles.size();
  if (!triangles.empty()) {
    for (const auto& t : triangles)
      for (std::uint32_t i : t)
        WAMI_CHECK_MSG(i < vertices.size(), "triangle index out of range");
    RTCGeometry geometry = rtcNewGeometry(device_, RTC_GEOMETRY_TYPE_TRIANGLE);
    // Embree may read 16 bytes past the last vertex with SSE loads: pad the buffer by one vertex.
    auto* v = static_cast<float*>(rtcSetNewGeometryBuffer(geometry, RTC_BUFFER_TYPE_VERTEX, 0, RTC_FORMAT_FLOAT3,
                                                          3 * sizeof(float), vertices.size() + 1));
    ThrowIfError(device_, "allocate the vertex buffer");
    for (std::size_t i = 0; i < vertices.size(); ++i) std::memcpy(v + 3 * i, vertices[i].data(), 3 * sizeof(float));
    std::memset(v + 3 * vertices.size(), 0, 3 * sizeof(float));
    vertex_data_ = v;
    auto* idx = static_cast<unsigned*>(rtcSetNewGeometryBuffer(geometry, RTC_BUFFER_TYPE_INDEX, 0, RTC_FORMAT_UINT3,
                                                               3 * sizeof(unsigned), triangles.size()));
    ThrowIfError(device_, "allocate the index buffer");
    std::memcpy(idx, triangles.data(), triangles.size() * 3 * sizeof(unsigned));
    index_data_ = idx;
    rtcCommitGeometry(geometry);
    rtcAttachGeometryByID(scene_, geometry, 0);
    rtcReleaseGeometry(geometry);
  }
  tbb::task_arena arena(build_threads < 1 ? 1 : build_threads);
  arena.execute([&] { rtcCommitScene(scene_); });
  ThrowIfError(device_, "build the ray-casting BVH");
}

RayScene::~RayScene() {
  if (scene_) rtcReleaseScene(scene_);
  if (device_) rtcReleaseDevice(device_);
}

RayHit RayScene::Intersect(const Eigen::Vector3f& origin, const Eigen::Vector3f& dir, float t_near,
                           float t_far) const {
  RTCIntersectContext context;
  rtcInitIntersectContext(&context);
  RTCRayHit rh;
  rh.ray.org_x = origin.x();
  rh.ray.org_y = origin.y();
  rh.ray.org_z = origin.z();
  rh.ray.dir_x = dir.x();
  rh.ray.dir_y = dir.y();
  rh.ray.dir_z = dir.z();
  rh.ray.tnear = t_near;
  rh.ray.tfar = t_far;
  rh.ray.mask = 0xFFFFFFFFu;
  rh.ray.flags = 0;
  rh.ray.time = 0;
  rh.ray.id = 0;
  rh.hit.geomID = RTC_INVALID_GEOMETRY_ID;
  rh.hit.instID[0] = RTC_INVALID_GEOMETRY_ID;
  RayHit hit;
  if (!RayTraceable(origin, dir, t_near) || !(t_far >= t_near)) return hit;
  rtcIntersect1(scene_, &context, &rh);
  if (rh.hit.geomID == RTC_INVALID_GEOMETRY_ID) return hit;
  hit.t = rh.ray.tfar;
  hit.triangle = rh.hit.primID;
  Eigen::Vector3f n(rh.hit.Ng_x, rh.hit.Ng_y, rh.hit.Ng_z);
  n.normalize();
  if (n.dot(dir) > 0) n = -n;
  hit.normal = n;
  return hit;
}

bool RayScene::Occluded(const Eigen::Vector3f& origin, const Eigen::Vector3f& dir, float t_near, float t_far) const {
  RTCIntersectContext context;
  rtcInitIntersectContext(&context);
  RTCRay ray;
  ray.org_x = origin.x();
  ray.org_y = origin.y();
  ray.org_z = origin.z();
  ray.dir_x = dir.x();
  ray.dir_y = dir.y();
  ray.dir_z = dir.z();
  ray.tnear = t_near;
  ray.tfar = t_far;
  ray.mask = 0xFFFFFFFFu;
  ray.flags = 0;
  ray.time = 0;
  ray.id = 0;
  if (!RayTraceable(origin, dir, t_near) || !(t_far >= t_near)) return false;
  rtcOccluded1(scene_, &context, &ray);
  return ray.tfar < 0;  // Embree sets tfar = -inf when occluded
}

void RayScene::Intersect16(const int* valid, RTCRayHit16* rays) const {
  RTCIntersectContext context;
  rtcInitIntersectContext(&context);
  context.flags = RTC_INTERSECT_CONTEXT_FLAG_COHERENT;
  PrepareRays(&rays->ray);
  for (int i = 0; i < 16; ++i) {
    rays->hit.geomID[i] = RTC_INVALID_GEOMETRY_ID;
    rays->hit.instID[0][i] = RTC_INVALID_GEOMETRY_ID;
  }
  rtcIntersect16(valid, scene_, &context, rays);
}

void RayScene::Occluded16(const int* valid, RTCRay16* rays) const {
  RTCIntersectContext context;
  rtcInitIntersectContext(&context);
  context.flags = RTC_INTERSECT_CONTEXT_FLAG_COHERENT;
  PrepareRays(rays);
  rtcOccluded16(valid, scene_, &context, rays);
}

Eigen::Vector3f ClosestPointOnTriangle(const Eigen::Vector3f& p, const Eigen::Vector3f& a, const Eigen::Vector3f& b,
                                       const Eigen::Vector3f& c) {
  const Eigen::Vector3f ab = b - a, ac = c - a, ap = p - a;
  const float d1 = ab.dot(ap), d2 = ac.dot(ap);
  if (d1 <= 0 && d2 <= 0) return a;
  const Eigen::Vector3f bp = p - b;
  const float d3 = ab.dot(bp), d4 = ac.dot(bp);
  if (d3 >= 0 && d4 <= d3) return b;
  const float vc = d1 * d4 - d3 * d2;
  if (vc <= 0 && d1 >= 0 && d3 <= 0) return a + ab * (d1 / (d1 - d3));
  const Eigen::Vector3f cp = p - c;
  const float d5 = ab.dot(cp), d6 = ac.dot(cp);
  if (d6 >= 0 && d5 <= d6) return c;
  const float vb = d5 * d2 - d1 * d6;
  if (vb <= 0 && d2 >= 0 && d6 <= 0) return a + ac * (d2 / (d2 - d6));
  const float va = d3 * d6 - d5 * d4;
  if (va <= 0 && (d4 - d3) >= 0 && (d5 - d6) >= 0) return b + (c - b) * ((d4 - d3) / ((d4 - d3) + (d5 - d6)));
  const float denom = 1.0f / (va + vb + vc);
  return a + ab * (vb * denom) + ac * (vc * denom);
}

namespace {
struct ClosestQuery {
  const float* vertices;
  const unsigned* indices;
  Eigen::Vector3f point;
  Eigen::Vector3f best;
  unsigned triangle = kNoHit;
};

bool ClosestCallback(RTCPointQueryFunctionArguments* args) {
  auto* q = static_cast<ClosestQuery*>(args->userPtr);
  const unsigned* t = q->indices + 3 * std::size_t(args->primID);
  const Eigen::Map<const Eigen::Vector3f> a(q->vertices + 3 * std::size_t(t[0])), b(q->vertices + 3 * std::size_t(t[1])),
      c(q->vertices + 3 * std::size_t(t[2]));
  const Eigen::Vector3f x = ClosestPointOnTriangle(q->point, a, b, c);
  const float d = (x - q->point).norm();
  if (d < args->query->radius) {
    args->query->radius = d;
    q->best = x;
    q->triangle = args->primID;
    return true;
  }
  return false;
}
}  // namespace

RayHit RayScene::Closest(const Eigen::Vector3f& p, float max_distance, Eigen::Vector3f* closest) const {
  RayHit hit;
  if (!vertex_data_) return hit;
  ClosestQuery q{vertex_data_, index_data_, p, p};
  RTCPointQuery query;
  query.x = p.x();
  query.y = p.y();
  query.z = p.z();
  query.time = 0;
  query.radius = max_distance;
  RTCPointQueryContext context;
  rtcInitPointQueryContext(&context);
  rtcPointQuery(scene_, &query, &context, ClosestCallback, &q);
  if (q.triangle == kNoHit) return hit;
  hit.triangle = q.triangle;
  hit.t = (q.best - p).norm();
  const unsigned* t = index_data_ + 3 * std::size_t(q.triangle);
  const Eigen::Map<const Eigen::Vector3f> a(vertex_data_ + 3 * std::size_t(t[0])), b(vertex_data_ + 3 * std::size_t(t[1])),
      c(vertex_data_ + 3 * std::size_t(t[2]));
  const Eigen::Vector3f n = (b - a).cross(c - a);
  if (n.norm() > 0) hit.normal = n.normalized();
  if (closest) *closest = q.best;
  return hit;
}

}  // namespace wami
