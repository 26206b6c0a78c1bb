#include "wami/texture/render.h"

#include <tbb/parallel_for.h>

#include <cmath>
#include <limits>

#include "wami/core/error.h"

namespace wami {
namespace {

constexpr float kNaN = std::numeric_limits<float>::quiet_NaN();

// Traces width x height rays in 4 x 4 blocks; ray(col, row, &origin, &dir) makes each (unit dir).
template <class MakeRay>
RenderedView Trace(const RayScene& scene, const TexturedSurface& surface, int width, int height, bool perspective,
                   const RenderLayers& layers, tbb::task_arena& arena, bool traceable, MakeRay&& ray) {
  const bool texture = layers.texture && surface.atlas && surface.stats;
  WAMI_CHECK(!texture || surface.stats->size() == surface.atlas->texel_count());
  WAMI_CHECK_MSG(!texture || scene.triangle_count() == surface.atlas->triangle_count(),
                 "the ray scene is not the texture model's mesh");
  RenderedView view;
  cv::Mat& depth = perspective ? view.range : view.height;
  depth.create(height, width, CV_32F);
  view.mask.create(height, width, CV_8U);
  if (texture) view.expected.create(height, width, CV_32F), view.spread.create(height, width, CV_32F);
  const bool quantiles = texture && layers.quantiles;
  const bool skip_skirt = !layers.guessed && surface.skirt && !surface.skirt->empty();
  if (quantiles) view.q05.create(height, width, CV_32F), view.q95.create(height, width, CV_32F);
  if (layers.normal) view.normal.create(height, width, CV_32FC3);
  if (!traceable) {  // no surface anywhere
    depth.setTo(kNaN), view.mask.setTo(kTexelNoSurface);
    for (cv::Mat* m : {&view.expected, &view.spread, &view.q05, &view.q95})
      if (!m->empty()) m->setTo(kNaN);
    if (layers.normal) view.normal.setTo(cv::Vec3f(0, 0, 0));
    return view;
  }
  const int block_rows = (height + 3) / 4, block_cols = (width + 3) / 4;
  // One 4 x 4 block of rays: traced, then its texel summaries looked up.
  struct Block {
    alignas(64) RTCRayHit16 rh;
    alignas(64) int valid[16];
    int cols[16], rows[16];
    std::uint32_t texel[16];
  };
  // Writes a traced block's pixels.
  auto finish = [&](const Block& b) {
    const RTCRayHit16& rh = b.rh;
    for (int i = 0; i < 16; ++i) {
      if (!b.valid[i]) continue;
      const int row = b.rows[i], col = b.cols[i];
      bool hit = rh.hit.geomID[i] != kNoHit;
      if (hit && skip_skirt && (*surface.skirt)[rh.hit.primID[i]]) hit = false;
      const float t = rh.ray.tfar[i];
      depth.at<float>(row, col) = !hit ? kNaN : perspective ? t : rh.ray.org_z[i] + t * rh.ray.dir_z[i];
      std::uint8_t state = hit ? kTexelObserved : kTexelNoSurface;
      if (texture) {
        float e = kNaN, s = kNaN, lo = kNaN, hi = kNaN;
        if (hit) {
          const TexelSummary& t = surface.stats->texels[b.texel[i]];
          e = t.median, s = t.spread, lo = t.q05, hi = t.q95, state = t.state;
        }
        view.expected.at<float>(row, col) = e;
        view.spread.at<float>(row, col) = s;
        if (quantiles) view.q05.at<float>(row, col) = lo, view.q95.at<float>(row, col) = hi;
      }
      view.mask.at<std::uint8_t>(row, col) = state;
      if (layers.normal) {
        cv::Vec3f nrm(0, 0, 0);
        if (hit) {
          Eigen::Vector3f ng(rh.hit.Ng_x[i], rh.hit.Ng_y[i], rh.hit.Ng_z[i]);
          const Eigen::Vector3f d(rh.ray.dir_x[i], rh.ray.dir_y[i], rh.ray.dir_z[i]);
          ng.normalize();
          if (ng.dot(d) > 0) ng = -ng;
          nrm = cv::Vec3f(ng.x(), ng.y(), ng.z());
        }
        view.normal.at<cv::Vec3f>(row, col) = nrm;
      }
    }
  };
  arena.execute([&] {
    tbb::parallel_for(tbb::blocked_range<int>(0, block_rows), [&](const tbb::blocked_range<int>& range) {
      // Texel lookups miss the cache (the texels of a frame's pixels are scattered over the mesh): a
      // block's summaries are prefetched when it has been traced and read once the next one has been,
      // so the tracing hides the loads' latency.
      Block blocks[2];
      int current = 0;
      bool pending = false;
      for (int br = range.begin(); br != range.end(); ++br)
        for (int bc = 0; bc < block_cols; ++bc) {
          Block& b = blocks[current];
          RTCRayHit16& rh = b.rh;
          int n = 0;
          for (int dr = 0; dr < 4; ++dr)
            for (int dc = 0; dc < 4; ++dc) {
              const int row = br * 4 + dr, col = bc * 4 + dc;
              const bool inside = row < height && col < width;
              b.valid[n] = inside ? -1 : 0;
              b.cols[n] = inside ? col : 0, b.rows[n] = inside ? row : 0;
              Eigen::Vector3f o, d;
              ray(b.cols[n], b.rows[n], &o, &d);
              rh.ray.org_x[n] = o.x(), rh.ray.org_y[n] = o.y(), rh.ray.org_z[n] = o.z();
              rh.ray.dir_x[n] = d.x(), rh.ray.dir_y[n] = d.y(), rh.ray.dir_z[n] = d.z();
              rh.ray.tnear[n] = 0.0f;
              rh.ray.tfar[n] = std::numeric_limits<float>::infinity();
              ++n;
            }
          scene.Intersect16(b.valid, &rh);
          if (texture) {
            int hit[16];
            for (int i = 0; i < 16; ++i) hit[i] = b.valid[i] && rh.hit.geomID[i] != kNoHit;
            surface.atlas->TexelsAt16(hit, rh.hit.primID, rh.hit.u, rh.hit.v, b.texel);
            for (int i = 0; i < 16; ++i) __builtin_prefetch(&surface.stats->texels[b.texel[i]]);
          }
          if (pending) finish(blocks[1 - current]);
          pending = true;
          current = 1 - current;
        }
      if (pending) finish(blocks[1 - current]);
    });
  });
  return view;
}

}  // namespace

RenderedView RenderPerspective(const RayScene& scene, const TexturedSurface& surface, const RayGrid& rays,
                               const Rigid3d& cam_from_world, const RenderLayers& layers, tbb::task_arena& arena) {
  const Camera& cam = rays.camera();
  const Eigen::Matrix3f world_from_cam = cam_from_world.RotationMatrix().transpose().cast<float>();
  const Eigen::Vector3f centre = cam_from_world.Inverse().translation.cast<float>();
  // One check for the whole frame (the rays share the centre; their directions are unit vectors turned
  // by the pose): a broken pose renders no surface rather than reaching Embree, which aborts on it.
  const bool traceable = world_from_cam.allFinite() && RayTraceable(centre, world_from_cam.col(2));
  return Trace(scene, surface, cam.width, cam.height, true, layers, arena, traceable,
               [&](int col, int row, Eigen::Vector3f* o, Eigen::Vector3f* d) {
                 *o = centre;
                 const Eigen::Vector3f w = world_from_cam * rays.PixelCentreDirection(col, row);
                 *d = w * (1.0f / std::sqrt(w.squaredNorm()));
               });
}

RenderedView RenderOrtho(const RayScene& scene, const TexturedSurface& surface, const OrthoGrid& grid,
                         const RenderLayers& layers, tbb::task_arena& arena) {
  WAMI_CHECK(grid.width > 0 && grid.height > 0 && grid.gsd > 0);
  const Eigen::Vector3f down(0, 0, -1);
  const bool traceable = RayTraceable(Eigen::Vector3f(float(grid.x0), float(grid.y0), float(grid.z_top)), down);
  return Trace(scene, surface, grid.width, grid.height, false, layers, arena, traceable,
               [&](int col, int row, Eigen::Vector3f* o, Eigen::Vector3f* d) {
                 *o = Eigen::Vector3f(float(grid.x0 + (col + 0.5) * grid.gsd), float(grid.y0 - (row + 0.5) * grid.gsd),
                                      float(grid.z_top));
                 *d = down;
               });
}

}  // namespace wami
