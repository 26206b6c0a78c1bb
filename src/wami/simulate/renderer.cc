#include "wami/simulate/renderer.h"

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

#include <algorithm>
#include <cmath>

#include "wami/core/error.h"
#include "wami/simulate/random.h"

namespace wami::sim {

Light Light::FromSun(double azimuth_deg, double elevation_deg, double ambient, double glint_gain, double glint_exponent) {
  const double az = azimuth_deg * M_PI / 180, el = elevation_deg * M_PI / 180;
  Light l;
  l.sun = Eigen::Vector3f(float(std::sin(az) * std::cos(el)), float(std::cos(az) * std::cos(el)), float(std::sin(el)));
  l.ambient = float(ambient);
  l.glint_gain = float(glint_gain);
  l.glint_exponent = float(glint_exponent);
  return l;
}

Footprint::Footprint(const SceneMesh& mesh, double dilation_m, double cell_m) {
  if (mesh.vertices.empty()) return;
  Eigen::AlignedBox2f box;
  for (const auto& v : mesh.vertices) box.extend(v.head<2>());
  const float d = float(dilation_m) + float(cell_m);
  x0_ = box.min().x() - d;
  y0_ = box.min().y() - d;
  inv_cell_ = float(1.0 / cell_m);
  width_ = int(std::ceil((box.sizes().x() + 2 * d) * inv_cell_)) + 1;
  height_ = int(std::ceil((box.sizes().y() + 2 * d) * inv_cell_)) + 1;
  cells_.assign(std::size_t(width_) * height_, 0);
  for (const auto& t : mesh.triangles) {
    Eigen::AlignedBox2f tb;
    for (std::uint32_t v : t) tb.extend(mesh.vertices[v].head<2>());
    const int c0 = std::max(0, int(std::floor((tb.min().x() - float(dilation_m) - x0_) * inv_cell_)));
    const int c1 = std::min(width_ - 1, int(std::floor((tb.max().x() + float(dilation_m) - x0_) * inv_cell_)));
    const int r0 = std::max(0, int(std::floor((tb.min().y() - float(dilation_m) - y0_) * inv_cell_)));
    const int r1 = std::min(height_ - 1, int(std::floor((tb.max().y() + float(dilation_m) - y0_) * inv_cell_)));
    for (int r = r0; r <= r1; ++r)
      for (int c = c0; c <= c1; ++c) cells_[std::size_t(r) * width_ + c] = 1;
  }
}

ShadowCasters SelectShadowCasters(const SceneMesh& mesh, double sun_elevation_deg) {
  ShadowCasters out;
  out.includes_terrain = sun_elevation_deg < 15.0;
  std::vector<std::uint32_t> remap(mesh.vertices.size(), kNoHit);
  for (std::size_t t = 0; t < mesh.triangles.size(); ++t) {
    if (mesh.material[t] == kTerrain && !out.includes_terrain) continue;
    std::array<std::uint32_t, 3> tri;
    for (int k = 0; k < 3; ++k) {
      std::uint32_t& m = remap[mesh.triangles[t][k]];
      if (m == kNoHit) {
        m = std::uint32_t(out.vertices.size());
        out.vertices.push_back(mesh.vertices[mesh.triangles[t][k]]);
      }
      tri[k] = m;
    }
    out.triangles.push_back(tri);
  }
  return out;
}

Renderer::Renderer(const City& city, Layer statics, const RayScene* shadow_casters)
    : city_(city), statics_(statics), shadow_casters_(shadow_casters ? shadow_casters : statics.rays) {
  float top = 0;
  for (const auto& v : statics.mesh->vertices) top = std::max(top, v.z());
  top_ = top + 50.0f;
}

double ReachOnTheGround(const RayGrid& grid, const Rigid3d& cam_from_world, const Light& light, double height_m) {
  const Camera& cam = grid.camera();
  const Eigen::Matrix3d world_from_cam = cam_from_world.RotationMatrix().transpose();
  double cot = 0;
  for (float u : {-0.5f, float(cam.width) - 0.5f})
    for (float v : {-0.5f, float(cam.height) - 0.5f}) {
      const Eigen::Vector3d d = world_from_cam * grid.Direction(u, v).cast<double>();
      cot = std::max(cot, d.head<2>().norm() / std::max(1e-3, -d.z()));
    }
  cot = std::max(cot, double(light.sun.head<2>().norm() / std::max(1e-3f, light.sun.z())));
  return height_m * cot + 1.0;
}

namespace {

void FillRays(int count, const Eigen::Vector3f* origin, const Eigen::Vector3f* dir, float t_near, int* valid,
              RTCRayHit16* rh) {
  for (int i = 0; i < 16; ++i) {
    const int k = i < count ? i : 0;
    valid[i] = i < count ? -1 : 0;
    rh->ray.org_x[i] = origin[k].x();
    rh->ray.org_y[i] = origin[k].y();
    rh->ray.org_z[i] = origin[k].z();
    rh->ray.dir_x[i] = dir[k].x();
    rh->ray.dir_y[i] = dir[k].y();
    rh->ray.dir_z[i] = dir[k].z();
    rh->ray.tnear[i] = t_near;
    rh->ray.tfar[i] = std::numeric_limits<float>::infinity();
  }
}

}  // namespace

void Renderer::TraceBatch(int count, const Eigen::Vector3f* origin, const Eigen::Vector3f* dir, const Layer* movers,
                          const Light& light, Sample* out) const {
  alignas(64) int valid[16];
  alignas(64) RTCRayHit16 primary;
  FillRays(count, origin, dir, 0.0f, valid, &primary);
  statics_.rays->Intersect16(valid, &primary);
  alignas(64) RTCRayHit16 moving;
  bool with_movers = movers && movers->rays && !movers->rays->empty();
  if (with_movers && movers->footprint) {
    bool near = false;
    for (int i = 0; i < count && !near; ++i) {
      if (primary.hit.geomID[i] == kNoHit) near = true;
      const Eigen::Vector3f p = origin[i] + primary.ray.tfar[i] * dir[i];
      near |= movers->footprint->Near(p.x(), p.y());
    }
    with_movers = near;
  }
  if (with_movers) {
    FillRays(count, origin, dir, 0.0f, valid, &moving);
    for (int i = 0; i < count; ++i) moving.ray.tfar[i] = primary.ray.tfar[i];
    movers->rays->Intersect16(valid, &moving);
  }
  // Shade, and set up the shadow rays.
  alignas(64) int shadow_valid[16];
  alignas(64) RTCRay16 shadow;
  float direct[16], sky[16], albedo[16], glint[16];
  bool any_shadow = false;
  for (int i = 0; i < 16; ++i) {
    shadow_valid[i] = 0;
    shadow.org_x[i] = shadow.org_y[i] = shadow.org_z[i] = 0;
    shadow.dir_x[i] = light.sun.x();
    shadow.dir_y[i] = light.sun.y();
    shadow.dir_z[i] = light.sun.z();
    shadow.tnear[i] = 0.0f;
    shadow.tfar[i] = std::numeric_limits<float>::infinity();
    if (i >= count) continue;
    Sample& s = out[i];
    s = Sample{};
    const bool hit_mover = with_movers && moving.hit.geomID[i] != kNoHit;
    const bool hit_static = primary.hit.geomID[i] != kNoHit;
    if (!hit_mover && !hit_static) {
      s.radiance = 0.5f;  // haze above the horizon; never seen in nadir-looking views
      direct[i] = sky[i] = albedo[i] = glint[i] = 0;
      continue;
    }
    const RTCRayHit16& h = hit_mover ? moving : primary;
    const Layer& layer = hit_mover ? *movers : statics_;
    const std::uint32_t tri = h.hit.primID[i];
    s.t = h.ray.tfar[i];
    Eigen::Vector3f n(h.hit.Ng_x[i], h.hit.Ng_y[i], h.hit.Ng_z[i]);
    n.normalize();
    if (n.dot(dir[i]) > 0) n = -n;
    s.normal_z = n.z();
    const Eigen::Vector3f p = origin[i] + s.t * dir[i];
    const SurfaceLook look = SurfaceAt(city_, *layer.mesh, tri, p, n);
    s.cls = look.cls;
    if (hit_mover) s.mover = std::int32_t(layer.mesh->object[tri]);
    float a = look.albedo;
    if (look.vegetation && light.vegetation_inversion > 0)
      a = (1 - light.vegetation_inversion) * a + light.vegetation_inversion * std::max(0.02f, 0.42f - 1.3f * a);
    albedo[i] = a;
    const float cos_sun = n.dot(light.sun);
    direct[i] = std::max(0.0f, cos_sun);
    sky[i] = 0.5f * (1.0f + n.z());
    glint[i] = 0;
    if (look.specular > 0 && cos_sun > 0) {
      const Eigen::Vector3f mirror = 2.0f * cos_sun * n - light.sun;  // reflected sun direction
      const float c = std::max(0.0f, -mirror.dot(dir[i]) / dir[i].norm());
      glint[i] = look.specular * light.glint_gain * std::pow(c, light.glint_exponent);
    }
    if (cos_sun > 0) {
      const Eigen::Vector3f q = p + 0.02f * n;
      shadow.org_x[i] = q.x();
      shadow.org_y[i] = q.y();
      shadow.org_z[i] = q.z();
      shadow_valid[i] = -1;
      any_shadow = true;
    }
  }
  if (any_shadow) {
    shadow_casters_->Occluded16(shadow_valid, &shadow);
    if (with_movers) {
      alignas(64) int still[16];
      bool any = false;
      for (int i = 0; i < 16; ++i) {
        still[i] = shadow_valid[i] && shadow.tfar[i] >= 0 ? -1 : 0;
        any |= still[i] != 0;
      }
      if (any) movers->rays->Occluded16(still, &shadow);
    }
  }
  for (int i = 0; i < count; ++i) {
    if (out[i].t < 0) continue;
    const float lit = shadow_valid[i] && shadow.tfar[i] >= 0 ? 1.0f : 0.0f;
    out[i].radiance = albedo[i] * (light.sun_irradiance * direct[i] * lit + light.ambient * sky[i]) + glint[i] * lit;
  }
}

cv::Mat Renderer::RenderPerspective(const RayGrid& grid, const Rigid3d& cam_from_world, const Layer* movers,
                                    const Light& light, int n, std::uint64_t seed, tbb::task_arena& arena) const {
  const Camera& cam = grid.camera();
  cv::Mat out(cam.height, cam.width, CV_32F);
  const Eigen::Matrix3f world_from_cam = cam_from_world.RotationMatrix().transpose().cast<float>();
  const Eigen::Vector3f centre = (-(cam_from_world.RotationMatrix().transpose() * cam_from_world.translation)).cast<float>();
  const float inv = 1.0f / float(n * n);
  arena.execute([&] {
    tbb::parallel_for(tbb::blocked_range<int>(0, cam.height, 2), [&](const tbb::blocked_range<int>& rows) {
      Eigen::Vector3f origin[16], dir[16];
      int pixel[16];
      Sample samples[16];
      for (int v = rows.begin(); v < rows.end(); ++v) {
        float* row = out.ptr<float>(v);
        std::fill(row, row + cam.width, 0.0f);
        int count = 0;
        auto flush = [&] {
          TraceBatch(count, origin, dir, movers, light, samples);
          for (int k = 0; k < count; ++k) row[pixel[k]] += samples[k].radiance * inv;
          count = 0;
        };
        for (int u = 0; u < cam.width; ++u) {
          // Stratified jitter: 8 bits per coordinate, four samples per 64-bit hash.
          std::uint64_t h = Hash(seed, std::uint64_t(v) * std::uint64_t(cam.width) + std::uint64_t(u));
          for (int sy = 0; sy < n; ++sy)
            for (int sx = 0; sx < n; ++sx) {
              const int k = sy * n + sx;
              if (k > 0 && k % 4 == 0) h = Mix64(h);
              const std::uint64_t bits = h >> (16 * (k % 4));
              const float jx = (float(bits & 0xff) + 0.5f) / 256.0f, jy = (float((bits >> 8) & 0xff) + 0.5f) / 256.0f;
              const float pu = float(u) - 0.5f + (float(sx) + jx) / float(n);
              const float pv = float(v) - 0.5f + (float(sy) + jy) / float(n);
              origin[count] = centre;
              dir[count] = world_from_cam * grid.Direction(pu, pv);  // not unit: t is then in units of |dir|
              pixel[count] = u;
              if (++count == 16) flush();
            }
        }
        if (count) flush();
      }
    });
  });
  return out;
}

Renderer::Ortho Renderer::RenderOrtho(double x0, double y0, double gsd, int width, int height, const Light& light,
                                      int n, std::uint64_t seed, tbb::task_arena& arena) const {
  Ortho o;
  o.radiance = cv::Mat(height, width, CV_32F);
  o.height = cv::Mat(height, width, CV_32F);
  o.cls = cv::Mat(height, width, CV_8U);
  const float top = top_;  // rays start above everything
  const Eigen::Vector3f down(0, 0, -1);
  const float inv = 1.0f / float(n * n);
  arena.execute([&] {
    tbb::parallel_for(tbb::blocked_range<int>(0, height, 2), [&](const tbb::blocked_range<int>& rows) {
      Eigen::Vector3f origin[16], dir[16];
      int pixel[16];
      Sample samples[16];
      for (int r = rows.begin(); r < rows.end(); ++r) {
        float* rad = o.radiance.ptr<float>(r);
        float* hgt = o.height.ptr<float>(r);
        std::uint8_t* cls = o.cls.ptr<std::uint8_t>(r);
        std::fill(rad, rad + width, 0.0f);
        for (int c = 0; c < width; ++c) dir[c % 16] = down;
        // Centre samples: height and class.
        for (int c0 = 0; c0 < width; c0 += 16) {
          const int count = std::min(16, width - c0);
          for (int k = 0; k < count; ++k) {
            origin[k] = Eigen::Vector3f(float(x0 + (c0 + k + 0.5) * gsd), float(y0 - (r + 0.5) * gsd), top);
            dir[k] = down;
          }
          TraceBatch(count, origin, dir, nullptr, light, samples);
          for (int k = 0; k < count; ++k) {
            hgt[c0 + k] = samples[k].t < 0 ? std::numeric_limits<float>::quiet_NaN() : top - samples[k].t;
            cls[c0 + k] = samples[k].cls;
          }
        }
        int count = 0;
        auto flush = [&] {
          TraceBatch(count, origin, dir, nullptr, light, samples);
          for (int k = 0; k < count; ++k) rad[pixel[k]] += samples[k].radiance * inv;
          count = 0;
        };
        for (int c = 0; c < width; ++c) {
          const std::uint64_t h = Hash(seed, std::uint64_t(r) * std::uint64_t(width) + std::uint64_t(c));
          for (int sy = 0; sy < n; ++sy)
            for (int sx = 0; sx < n; ++sx) {
              const std::uint64_t hs = Mix64(h + std::uint64_t(sy * n + sx));
              const double jx = double(hs & 0xffff) / 65536.0, jy = double((hs >> 16) & 0xffff) / 65536.0;
              origin[count] = Eigen::Vector3f(float(x0 + (c + (sx + jx) / n) * gsd), float(y0 - (r + (sy + jy) / n) * gsd), top);
              dir[count] = down;
              pixel[count] = c;
              if (++count == 16) flush();
            }
        }
        if (count) flush();
      }
    });
  });
  return o;
}

}  // namespace wami::sim
