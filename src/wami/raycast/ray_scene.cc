#include "wami/raycast/ray_scene.h"

#include <fmt/format.h>
#include <tbb/task_arena.h>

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

RayScene::RayScene(const std::vector<Eigen::Vector3f>& vertices,
                   const std::vector<std::array<std::uint32_t, 3>>& triangles, int build_threads) {
  // No "threads=" in the device config: with TBB, Embree turns that into a process-wide limit on TBB's
  // parallelism. The build runs in an arena of `build_threads` instead (Embree's TBB tasks join it).
  device_ = rtcNewDevice("");
  if (!device_) throw Error("Embree could not create a device");
  scene_ = rtcNewScene(device_);
  rtcSetSceneBuildQuality(scene_, RTC_BUILD_QUALITY_HIGH);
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
    auto* idx = static_cast<unsigned*>(rtcSetNewGeometryBuffer(geometry, RTC_BUFFER_TYPE_INDEX, 0, RTC_FORMAT_UINT3,
                                                               3 * sizeof(unsigned), triangles.size()));
    ThrowIfError(device_, "allocate the index buffer");
    std::memcpy(idx, triangles.data(), triangles.size() * 3 * sizeof(unsigned));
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
  rtcIntersect1(scene_, &context, &rh);
  RayHit hit;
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

}  // namespace wami
