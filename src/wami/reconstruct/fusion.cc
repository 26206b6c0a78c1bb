#include "wami/reconstruct/fusion.h"

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

#include <cmath>

#include "spdlog/fmt/fmt.h"
#include "wami/core/error.h"

namespace wami {

void FusionOptions::Check() const {
  auto fail = [](const std::string& what) { throw InvalidOption("reconstruct: fusion." + what); };
  if (min_consistent_views < 0) fail("min_consistent_views must be >= 0");
  if (!(consistency_m > 0)) fail("consistency_m must be > 0");
  if (!(consistency_sigmas >= 0)) fail("consistency_sigmas must be >= 0");
  if (!(max_le90_m > 0)) fail("max_le90_m must be > 0");
  if (min_evidence_frames < 0) fail("min_evidence_frames must be >= 0");
  if (pixel_stride < 1) fail("pixel_stride must be >= 1");
  if (!(pixel_sigma_px >= 0)) fail("pixel_sigma_px must be >= 0");
}

namespace {
struct FusedPoint {
  Eigen::Vector3d xyz;
  Eigen::Vector3d mean_offset;
  Eigen::Matrix3d cov;
  float le90, ce90, depth_std, intensity;
  int views, evidence;
  std::int64_t reference;
};
}  // namespace

PointCloud FuseDepthMaps(const FusionOptions& o, const std::vector<DepthMap>& maps,
                         const std::vector<cv::Mat>& images, FusionStats* stats) {
  o.Check();
  WAMI_CHECK(images.size() == maps.size());
  std::vector<std::vector<FusedPoint>> per_map(maps.size());
  std::vector<FusionStats> per_stats(maps.size());
  for (std::size_t r = 0; r < maps.size(); ++r) {
    const DepthMap& m = maps[r];
    const Eigen::Matrix3d k_inv = m.K.inverse();
    const Rigid3d world_from_cam = m.cam_from_world.Inverse();
    std::vector<std::vector<FusedPoint>> rows_out(m.height);
    std::vector<FusionStats> rows_stats(m.height);
    tbb::parallel_for(tbb::blocked_range<int>(0, m.height), [&](const tbb::blocked_range<int>& range) {
      for (int v = range.begin(); v < range.end(); ++v) {
        if (v % o.pixel_stride) continue;
        FusionStats& st = rows_stats[v];
        for (int u = 0; u < m.width; u += o.pixel_stride) {
          const std::size_t pix = std::size_t(v) * m.width + u;
          const float z = m.depth[pix];
          if (!(z > 0)) continue;
          ++st.candidates;
          if (!(m.le90[pix] <= o.max_le90_m) || m.evidence[pix] < o.min_evidence_frames) {
            ++st.uncertain;
            continue;
          }
          const Eigen::Vector3d x = world_from_cam * (double(z) * (k_inv * Eigen::Vector3d(u, v, 1)));
          int agree = 0, violate = 0;
          for (std::size_t s = 0; s < maps.size(); ++s) {
            if (s == r) continue;
            const DepthMap& other = maps[s];
            const Eigen::Vector3d xc = other.cam_from_world * x;
            if (xc.z() <= 0) continue;
            const Eigen::Vector3d hp = other.K * xc;
            const int su = int(std::lround(hp.x() / hp.z())), sv = int(std::lround(hp.y() / hp.z()));
            if (su < 0 || sv < 0 || su >= other.width || sv >= other.height) continue;
            const std::size_t spix = std::size_t(sv) * other.width + su;
            const float zs = other.depth[spix];
            if (!(zs > 0)) continue;
            const double tol = std::max(o.consistency_m, o.consistency_sigmas * std::hypot(m.depth_std[pix], other.depth_std[spix]));
            if (std::abs(xc.z() - zs) <= tol) ++agree;
            // The point floats in front of a surface another view sees confidently: that view looks
            // through it (free-space violation; what edge fattening and occluded pixels produce).
            else if (o.free_space_check && xc.z() < zs - tol && other.le90[spix] <= o.max_le90_m) ++violate;
          }
          if (agree < o.min_consistent_views || violate > agree) {
            ++st.inconsistent;
            continue;
          }
          FusedPoint p;
          p.xyz = x;
          p.mean_offset = world_from_cam * (double(m.depth_mean[pix]) * (k_inv * Eigen::Vector3d(u, v, 1))) - x;
          p.cov = m.WorldCovariance(u, v, o.pixel_sigma_px);
          p.le90 = m.le90[pix];
          p.ce90 = m.ce90[pix];
          p.depth_std = m.depth_std[pix];
          p.intensity = images[r].empty() ? 0.0f : images[r].at<float>(v, u);
          p.views = agree;
          p.evidence = m.evidence[pix];
          p.reference = m.frame_id;
          rows_out[v].push_back(p);
        }
      }
    });
    for (int v = 0; v < m.height; ++v) {
      per_stats[r].candidates += rows_stats[v].candidates;
      per_stats[r].uncertain += rows_stats[v].uncertain;
      per_stats[r].inconsistent += rows_stats[v].inconsistent;
      per_map[r].insert(per_map[r].end(), rows_out[v].begin(), rows_out[v].end());
    }
  }
  std::size_t total = 0;
  for (const auto& pts : per_map) total += pts.size();
  PointCloud cloud;
  cloud.xyz.reserve(total);
  cloud.intensity.reserve(total);
  cloud.point_source_id.reserve(total);
  const char* names[] = {"le90", "ce90", "depth_std", "mean_dx", "mean_dy", "mean_dz", "cov_xx", "cov_xy",
                         "cov_xz", "cov_yy", "cov_yz", "cov_zz", "views", "evidence"};
  for (const char* name : names) cloud.scalars.push_back({name, {}});
  for (auto& s : cloud.scalars) s.values.reserve(total);
  for (const auto& pts : per_map)
    for (const FusedPoint& p : pts) {
      cloud.xyz.push_back(p.xyz);
      cloud.intensity.push_back(std::uint16_t(std::clamp(p.intensity * 256.0f, 0.0f, 65535.0f)));
      cloud.point_source_id.push_back(std::uint16_t(p.reference & 0xffff));
      const float values[] = {p.le90, p.ce90, p.depth_std, float(p.mean_offset.x()), float(p.mean_offset.y()),
                              float(p.mean_offset.z()), float(p.cov(0, 0)), float(p.cov(0, 1)), float(p.cov(0, 2)),
                              float(p.cov(1, 1)), float(p.cov(1, 2)), float(p.cov(2, 2)), float(p.views),
                              float(p.evidence)};
      for (std::size_t k = 0; k < std::size(values); ++k) cloud.scalars[k].values.push_back(values[k]);
    }
  if (stats) {
    *stats = {};
    for (const auto& s : per_stats) {
      stats->candidates += s.candidates;
      stats->uncertain += s.uncertain;
      stats->inconsistent += s.inconsistent;
    }
    stats->kept = total;
  }
  return cloud;
}

}  // namespace wami
