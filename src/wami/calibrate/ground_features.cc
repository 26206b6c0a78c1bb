#include "wami/calibrate/ground_features.h"

#include <fmt/format.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <opencv2/features2d.hpp>
#include <opencv2/imgproc.hpp>
#include <optional>
#include <unordered_map>

#include "wami/core/error.h"

namespace wami {

void GroundFeatureOptions::Check() const {
  if (!(gsd_m >= 0 && gsd_m < 1000)) throw InvalidOption(fmt::format("features: gsd_m must be in [0, 1000), got {}", gsd_m));
  if (!(gsd_scale >= 0.25 && gsd_scale <= 4)) throw InvalidOption(fmt::format("features: gsd_scale must be in [0.25, 4], got {}", gsd_scale));
  if (!std::isfinite(ground_z)) throw InvalidOption("features: ground_z must be finite");
  if (max_features < 10 || max_features > 1000000)
    throw InvalidOption(fmt::format("features: max_features must be in [10, 1e6], got {}", max_features));
  if (!(contrast_threshold > 0 && contrast_threshold < 1))
    throw InvalidOption(fmt::format("features: contrast_threshold must be in (0, 1), got {}", contrast_threshold));
  if (max_side < 64 || max_side > 20000)
    throw InvalidOption(fmt::format("features: max_side must be in [64, 20000], got {}", max_side));
}

void MatchOptions::Check() const {
  if (!(search_radius_m > 0)) throw InvalidOption(fmt::format("match: search_radius_m must be > 0, got {}", search_radius_m));
  if (!(ratio > 0 && ratio <= 1)) throw InvalidOption(fmt::format("match: ratio must be in (0, 1], got {}", ratio));
  if (!(inlier_m >= 0)) throw InvalidOption(fmt::format("match: inlier_m must be >= 0, got {}", inlier_m));
  if (!(max_rotation_deg > 0 && max_rotation_deg <= 180) || !(max_scale_change > 0 && max_scale_change < 1))
    throw InvalidOption("match: max_rotation_deg must be in (0, 180] and max_scale_change in (0, 1)");
  if (min_inliers < 3) throw InvalidOption(fmt::format("match: min_inliers must be >= 3, got {}", min_inliers));
}

namespace {

// Where the ray through `pixel` meets the plane z = ground_z; nullopt when it does not (looks up).
std::optional<Eigen::Vector2d> OnPlane(const Camera& camera, const Rigid3d& cam_from_world, const Eigen::Vector2d& pixel,
                                       double ground_z) {
  const Eigen::Vector3d d = cam_from_world.RotationMatrix().transpose() * camera.Unproject(pixel);
  const Eigen::Vector3d c = cam_from_world.Inverse().translation;
  if (d.z() > -1e-6) return std::nullopt;
  return (c + d * ((ground_z - c.z()) / d.z())).head<2>();
}

}  // namespace

double TerrainModel::HeightAt(double x, double y) const {
  WAMI_CHECK(!empty());
  // Continuous cell coordinates of the centres, clamped to the grid: the edge values extend beyond it.
  const double fc = std::clamp((x - x0) / cell - 0.5, 0.0, double(cols - 1));
  const double fr = std::clamp((y0 - y) / cell - 0.5, 0.0, double(rows - 1));
  const int c0 = std::min(int(fc), cols - 1), r0 = std::min(int(fr), rows - 1);
  const int c1 = std::min(c0 + 1, cols - 1), r1 = std::min(r0 + 1, rows - 1);
  const double a = fc - c0, b = fr - r0;
  auto at = [&](int c, int r) { return double(z[Index(c, r)]); };
  return (1 - b) * ((1 - a) * at(c0, r0) + a * at(c1, r0)) + b * ((1 - a) * at(c0, r1) + a * at(c1, r1));
}

double TerrainModel::Min() const { return empty() ? 0.0 : double(*std::min_element(z.begin(), z.end())); }
double TerrainModel::Max() const { return empty() ? 0.0 : double(*std::max_element(z.begin(), z.end())); }

namespace {

// Fills the NaN cells of t->z: ring after ring, each empty cell next to filled ones takes their mean;
// the cells still empty after `rings` rings are far from any measurement, where the median of the
// measured cells is as good a guess.
void FillTerrain(TerrainModel* terrain, int rings) {
  TerrainModel& t = *terrain;
  const std::size_t n = t.z.size();
  std::vector<float> measured;
  for (float v : t.z)
    if (!std::isnan(v)) measured.push_back(v);
  WAMI_CHECK(!measured.empty());
  std::nth_element(measured.begin(), measured.begin() + std::ptrdiff_t(measured.size() / 2), measured.end());
  const float typical = measured[measured.size() / 2];
  std::size_t filled = measured.size();
  for (int ring = 0; ring < rings && filled < n; ++ring) {
    std::vector<float> next = t.z;
    for (int r = 0; r < t.rows; ++r)
      for (int c = 0; c < t.cols; ++c) {
        const std::size_t i = t.Index(c, r);
        if (!std::isnan(t.z[i])) continue;
        double sum = 0;
        int count = 0;
        for (int dr = -1; dr <= 1; ++dr)
          for (int dc = -1; dc <= 1; ++dc) {
            const int rr = r + dr, cc = c + dc;
            if (rr < 0 || cc < 0 || rr >= t.rows || cc >= t.cols) continue;
            const float v = t.z[t.Index(cc, rr)];
            if (!std::isnan(v)) sum += v, ++count;
          }
        if (count > 0) next[i] = float(sum / count), ++filled;
      }
    t.z = std::move(next);
  }
  for (float& v : t.z)
    if (std::isnan(v)) v = typical;
}

// t->z from the heights bucketed per cell (Index order): the median of each cell holding at least
// `min_points`, NaN elsewhere; t->measured counts the former.
void SetCellMedians(std::vector<std::vector<float>>& heights, int min_points, TerrainModel* t) {
  t->z.assign(heights.size(), std::numeric_limits<float>::quiet_NaN());
  t->measured = 0;
  for (std::size_t i = 0; i < heights.size(); ++i) {
    std::vector<float>& h = heights[i];
    if (int(h.size()) < min_points) continue;
    std::nth_element(h.begin(), h.begin() + std::ptrdiff_t(h.size() / 2), h.end());
    t->z[i] = h[h.size() / 2];
    ++t->measured;
  }
}

}  // namespace

TerrainModel TerrainFromPoints(const std::vector<Eigen::Vector3d>& points, double cell_m, int min_points, int fill_rings) {
  WAMI_CHECK(cell_m > 0 && min_points >= 1 && fill_rings >= 0);
  TerrainModel t;
  Eigen::AlignedBox2d box;
  for (const Eigen::Vector3d& p : points)
    if (p.allFinite()) box.extend(p.head<2>());
  if (box.isEmpty()) return t;
  t.cell = cell_m;
  t.x0 = std::floor(box.min().x() / cell_m) * cell_m;
  t.y0 = std::ceil(box.max().y() / cell_m) * cell_m;
  const double cols = std::floor((box.max().x() - t.x0) / cell_m) + 1, rows = std::floor((t.y0 - box.min().y()) / cell_m) + 1;
  if (cols * rows > 1e7)
    throw Error(fmt::format("calibrate: the tie points span {:.0f} x {:.0f} m, too wide for a terrain model of {} m cells",
                            box.sizes().x(), box.sizes().y(), cell_m));
  t.cols = int(cols), t.rows = int(rows);
  const std::size_t n = std::size_t(t.cols) * std::size_t(t.rows);
  std::vector<std::vector<float>> heights(n);
  for (const Eigen::Vector3d& p : points) {
    if (!p.allFinite()) continue;
    const int c = std::clamp(int((p.x() - t.x0) / cell_m), 0, t.cols - 1), r = std::clamp(int((t.y0 - p.y()) / cell_m), 0, t.rows - 1);
    heights[t.Index(c, r)].push_back(float(p.z()));
  }
  SetCellMedians(heights, min_points, &t);
  if (t.measured < 4) return TerrainModel{};
  FillTerrain(&t, fill_rings);
  return t;
}

TerrainModel TerrainFromRaster(const Raster& dem, const Eigen::Vector3d& origin, const std::string& what) {
  if (dem.bands.empty() || dem.width() < 2 || dem.height() < 2) throw InvalidOption(what + ": not a DEM (no band of 2 x 2 cells or more)");
  if (!dem.geo_transform) throw InvalidOption(what + ": the DEM is not georeferenced");
  const auto& gt = dem.geo_transform->gt;
  if (gt[2] != 0 || gt[4] != 0 || !(gt[1] > 0) || !(gt[5] < 0) || std::abs(gt[1] + gt[5]) > 1e-6 * gt[1])
    throw InvalidOption(what + ": the DEM must be north-up with square pixels");
  if (double(dem.width()) * dem.height() > 1e8) throw InvalidOption(what + ": the DEM has more than 100 million cells");
  TerrainModel t;
  t.cell = gt[1];
  t.x0 = gt[0] - origin.x();
  t.y0 = gt[3] - origin.y();
  t.cols = dem.width(), t.rows = dem.height();
  // Straight into the model's heights (one float copy of the DEM, not two); nodata compared as the
  // same conversion makes it.
  t.z.resize(std::size_t(t.cols) * std::size_t(t.rows));
  cv::Mat heights(t.rows, t.cols, CV_32F, t.z.data());
  dem.bands[0].convertTo(heights, CV_32F);
  WAMI_CHECK(heights.data == reinterpret_cast<uchar*>(t.z.data()));
  const bool has_nodata = !dem.nodata.empty() && dem.nodata[0].has_value();
  const float nodata = has_nodata ? float(*dem.nodata[0]) : 0.0f;
  for (float& v : t.z) {
    if (!std::isfinite(v) || (has_nodata && v == nodata)) {
      v = std::numeric_limits<float>::quiet_NaN();
      continue;
    }
    v = float(double(v) - origin.z());
    ++t.measured;
  }
  if (t.measured < 4) throw InvalidOption(what + ": the DEM has fewer than 4 cells with a height");
  FillTerrain(&t, 8);
  return t;
}

TerrainModel CoarsenTerrain(const TerrainModel& fine, double cell_m) {
  WAMI_CHECK(!fine.empty() && cell_m > fine.cell);
  TerrainModel t;
  t.cell = cell_m;
  t.x0 = std::floor(fine.x0 / cell_m) * cell_m;
  t.y0 = std::ceil(fine.y0 / cell_m) * cell_m;
  const double right = fine.x0 + fine.cols * fine.cell, bottom = fine.y0 - fine.rows * fine.cell;
  t.cols = std::max(1, int(std::ceil((right - t.x0) / cell_m)));
  t.rows = std::max(1, int(std::ceil((t.y0 - bottom) / cell_m)));
  std::vector<std::vector<float>> heights(std::size_t(t.cols) * std::size_t(t.rows));
  for (int r = 0; r < fine.rows; ++r)
    for (int c = 0; c < fine.cols; ++c) {
      const double x = fine.x0 + (c + 0.5) * fine.cell, y = fine.y0 - (r + 0.5) * fine.cell;
      const int cc = std::clamp(int((x - t.x0) / cell_m), 0, t.cols - 1), rr = std::clamp(int((t.y0 - y) / cell_m), 0, t.rows - 1);
      heights[t.Index(cc, rr)].push_back(fine.z[fine.Index(c, r)]);
    }
  SetCellMedians(heights, 1, &t);
  FillTerrain(&t, 1);  // a coarse cell at the edge may hold no fine centre
  return t;
}

GroundView WarpToGround(const cv::Mat& image, const Camera& camera, const Rigid3d& cam_from_world,
                        const GroundFeatureOptions& options, const TerrainModel* terrain) {
  if (terrain && terrain->empty()) terrain = nullptr;
  options.Check();
  if (image.empty() || image.type() != CV_8U) throw InvalidOption("features: frames must be 8-bit grey");
  GroundView view;
  view.ground_z = options.ground_z;
  // The frame's footprint on the plane, from points along its border.
  Eigen::AlignedBox2d box;
  const int steps = 16;
  for (int k = 0; k <= steps; ++k) {
    const double u = -0.5 + k * camera.width / double(steps), v = -0.5 + k * camera.height / double(steps);
    for (const Eigen::Vector2d& px : {Eigen::Vector2d(u, -0.5), Eigen::Vector2d(u, camera.height - 0.5),
                                      Eigen::Vector2d(-0.5, v), Eigen::Vector2d(camera.width - 0.5, v)}) {
      const auto g = OnPlane(camera, cam_from_world, px, options.ground_z);
      if (!g) throw InvalidOption("features: the frame sees above the horizon; it cannot be warped to the ground");
      box.extend(*g);
    }
  }
  double gsd = options.gsd_m;
  if (gsd <= 0) {
    const auto aim = OnPlane(camera, cam_from_world, Eigen::Vector2d(camera.cx(), camera.cy()), options.ground_z);
    const Eigen::Vector3d c = cam_from_world.Inverse().translation;
    gsd = options.gsd_scale * (Eigen::Vector3d(aim->x(), aim->y(), options.ground_z) - c).norm() / camera.fx();
  }
  gsd = std::max(gsd, std::max(box.sizes().x(), box.sizes().y()) / options.max_side);
  view.gsd = gsd;
  view.x0 = box.min().x();
  view.y0 = box.max().y();
  const int w = int(std::ceil(box.sizes().x() / gsd)), h = int(std::ceil(box.sizes().y() / gsd));
  cv::Mat map_x(h, w, CV_32F), map_y(h, w, CV_32F);
  const Eigen::Matrix3d R = cam_from_world.RotationMatrix();
  const Eigen::Vector3d t = cam_from_world.translation;
  for (int r = 0; r < h; ++r)
    for (int c = 0; c < w; ++c) {
      const Eigen::Vector2d xy = view.WorldXY(c, r);
      const double z = terrain ? terrain->HeightAt(xy.x(), xy.y()) : options.ground_z;
      const Eigen::Vector3d p = R * Eigen::Vector3d(xy.x(), xy.y(), z) + t;
      float mx = -1e6f, my = -1e6f;
      if (p.z() > 0) {
        double px[2];
        ProjectToPixel(camera.params.data(), p.data(), px);
        mx = float(px[0]);
        my = float(px[1]);
      }
      map_x.at<float>(r, c) = mx;
      map_y.at<float>(r, c) = my;
    }
  cv::remap(image, view.image, map_x, map_y, cv::INTER_LINEAR, cv::BORDER_CONSTANT, 0);
  cv::Mat ones(image.size(), CV_8U, cv::Scalar(255));
  cv::remap(ones, view.valid, map_x, map_y, cv::INTER_NEAREST, cv::BORDER_CONSTANT, 0);
  return view;
}

std::vector<cv::KeyPoint> DetectSift(const cv::Mat& image, const cv::Mat& mask, const GroundFeatureOptions& options,
                                     cv::Mat* descriptors) {
  const cv::Ptr<cv::SIFT> sift = cv::SIFT::create(options.max_features, 3, options.contrast_threshold);
  std::vector<cv::KeyPoint> keypoints;
  sift->detectAndCompute(image, mask.empty() ? cv::noArray() : cv::InputArray(mask), keypoints, *descriptors);
  // The descriptors were computed about the biased positions, as OpenCV's are everywhere; only the
  // positions, which the bundle adjustment uses, are corrected.
  for (cv::KeyPoint& k : keypoints) k.pt -= cv::Point2f(0.25f, 0.25f);
  return keypoints;
}

GroundFeatures DetectGroundFeatures(const cv::Mat& image, const Camera& camera, const Rigid3d& cam_from_world,
                                    const GroundFeatureOptions& options, const TerrainModel* terrain) {
  if (terrain && terrain->empty()) terrain = nullptr;
  const GroundView view = WarpToGround(image, camera, cam_from_world, options, terrain);
  cv::Mat mask;
  cv::erode(view.valid, mask, cv::Mat(), cv::Point(-1, -1), 4);  // no features on the frame's edge
  cv::Mat detect_on = view.image;
  if (options.equalize) cv::createCLAHE(3.0, cv::Size(8, 8))->apply(view.image, detect_on);
  cv::Mat descriptors;
  const std::vector<cv::KeyPoint> keypoints = DetectSift(detect_on, mask, options, &descriptors);
  GroundFeatures f;
  f.gsd = view.gsd;
  std::vector<int> keep;
  const Eigen::Matrix3d R = cam_from_world.RotationMatrix();
  for (std::size_t k = 0; k < keypoints.size(); ++k) {
    const Eigen::Vector2d xy = view.WorldXY(keypoints[k].pt.x, keypoints[k].pt.y);
    const double z = terrain ? terrain->HeightAt(xy.x(), xy.y()) : options.ground_z;
    const Eigen::Vector3d p = R * Eigen::Vector3d(xy.x(), xy.y(), z) + cam_from_world.translation;
    const auto px = camera.Project(p);
    if (!px || !camera.InImage(*px)) continue;
    f.pixel.push_back(*px);
    f.ground.push_back(xy);
    keep.push_back(int(k));
  }
  f.descriptors = cv::Mat(int(keep.size()), descriptors.cols, CV_32F);
  for (std::size_t k = 0; k < keep.size(); ++k) descriptors.row(keep[k]).copyTo(f.descriptors.row(int(k)));
  return f;
}

namespace {

// Least-squares 2D similarity b ~ s R a + t over the given pairs (Umeyama in 2D, closed form).
Eigen::Matrix<double, 2, 3> FitSimilarity(const std::vector<Eigen::Vector2d>& a, const std::vector<Eigen::Vector2d>& b) {
  Eigen::Vector2d ma = Eigen::Vector2d::Zero(), mb = Eigen::Vector2d::Zero();
  for (std::size_t k = 0; k < a.size(); ++k) ma += a[k], mb += b[k];
  ma /= double(a.size());
  mb /= double(b.size());
  double sxx = 0, sxy = 0, saa = 0;  // complex-number form: b - mb = z (a - ma), z = s e^{i theta}
  for (std::size_t k = 0; k < a.size(); ++k) {
    const Eigen::Vector2d p = a[k] - ma, q = b[k] - mb;
    sxx += p.x() * q.x() + p.y() * q.y();
    sxy += p.x() * q.y() - p.y() * q.x();
    saa += p.squaredNorm();
  }
  const double re = saa > 0 ? sxx / saa : 1, im = saa > 0 ? sxy / saa : 0;
  Eigen::Matrix<double, 2, 3> m;
  m << re, -im, 0, im, re, 0;
  m.col(2) = mb - m.leftCols<2>() * ma;
  return m;
}

// Both views are ground projections through cameras that are right to a few degrees: a similarity that
// turns or scales one against the other more than that explains matches the cameras cannot.
bool Plausible(const Eigen::Matrix<double, 2, 3>& m, const MatchOptions& options) {
  const double scale = std::hypot(m(0, 0), m(1, 0));
  const double angle = std::abs(std::atan2(m(1, 0), m(0, 0))) * 180.0 / M_PI;
  return angle <= options.max_rotation_deg && std::abs(scale - 1.0) <= options.max_scale_change;
}

}  // namespace

PairMatches MatchGroundFeatures(const GroundFeatures& a, const GroundFeatures& b, const MatchOptions& options) {
  options.Check();
  PairMatches out;
  if (a.size() < 3 || b.size() < 3) return out;
  // Buckets of b's features by ground position, one search radius a cell.
  const double cell = options.search_radius_m;
  auto key = [&](const Eigen::Vector2d& p, int dx, int dy) {
    return (std::int64_t(std::floor(p.x() / cell)) + dx) * 1000003LL + (std::int64_t(std::floor(p.y() / cell)) + dy);
  };
  std::unordered_map<std::int64_t, std::vector<int>> buckets;
  for (int k = 0; k < int(b.size()); ++k) buckets[key(b.ground[k], 0, 0)].push_back(k);
  const double r2 = options.search_radius_m * options.search_radius_m;
  const double ratio2 = options.ratio * options.ratio;
  std::vector<std::pair<int, int>> tentative;
  std::vector<float> tentative_dist;
  const int dims = a.descriptors.cols;
  for (int i = 0; i < int(a.size()); ++i) {
    const float* da = a.descriptors.ptr<float>(i);
    float best = std::numeric_limits<float>::max(), second = best;
    int best_j = -1;
    for (int dx = -1; dx <= 1; ++dx)
      for (int dy = -1; dy <= 1; ++dy) {
        auto it = buckets.find(key(a.ground[i], dx, dy));
        if (it == buckets.end()) continue;
        for (int j : it->second) {
          if ((b.ground[j] - a.ground[i]).squaredNorm() > r2) continue;
          const float* db = b.descriptors.ptr<float>(j);
          float d = 0;
          for (int k = 0; k < dims; ++k) d += (da[k] - db[k]) * (da[k] - db[k]);
          if (d < best) second = best, best = d, best_j = j;
          else if (d < second) second = d;
        }
      }
    if (best_j >= 0 && best < ratio2 * second) {
      tentative.emplace_back(i, best_j);
      tentative_dist.push_back(best);
    }
  }
  // One match per feature of b: the closest descriptor wins.
  std::unordered_map<int, int> by_b;
  for (int k = 0; k < int(tentative.size()); ++k) {
    auto [it, fresh] = by_b.emplace(tentative[k].second, k);
    if (!fresh && tentative_dist[k] < tentative_dist[it->second]) it->second = k;
  }
  std::vector<std::pair<int, int>> unique;
  for (int k = 0; k < int(tentative.size()); ++k)
    if (by_b[tentative[k].second] == k) unique.push_back(tentative[k]);
  out.candidates = int(unique.size());
  if (int(unique.size()) < options.min_inliers) return out;

  // RANSAC on a 2D similarity (2-point samples), deterministic: pairs drawn by a fixed sequence.
  const double tol = options.inlier_m > 0 ? options.inlier_m : 3.0 * std::max(a.gsd, b.gsd);
  const double tol2 = tol * tol;
  std::vector<int> best_inliers;
  std::uint64_t state = 0x9E3779B97F4A7C15ULL ^ unique.size();
  auto next = [&]() {
    state ^= state << 13;
    state ^= state >> 7;
    state ^= state << 17;
    return state;
  };
  const int n = int(unique.size());
  for (int iter = 0; iter < 500; ++iter) {
    const int p = int(next() % n), q = int(next() % n);
    if (p == q) continue;
    const Eigen::Vector2d a0 = a.ground[unique[p].first], a1 = a.ground[unique[q].first];
    if ((a1 - a0).norm() < 5 * tol) continue;
    const auto m = FitSimilarity({a0, a1}, {b.ground[unique[p].second], b.ground[unique[q].second]});
    if (!Plausible(m, options)) continue;
    std::vector<int> inliers;
    for (int k = 0; k < n; ++k) {
      const Eigen::Vector2d pred = m.leftCols<2>() * a.ground[unique[k].first] + m.col(2);
      if ((pred - b.ground[unique[k].second]).squaredNorm() < tol2) inliers.push_back(k);
    }
    if (inliers.size() > best_inliers.size()) best_inliers = inliers;
  }
  if (int(best_inliers.size()) < options.min_inliers) return out;
  // Refit on the inliers, and take the final inlier set from that fit.
  std::vector<Eigen::Vector2d> pa, pb;
  for (int k : best_inliers) pa.push_back(a.ground[unique[k].first]), pb.push_back(b.ground[unique[k].second]);
  out.b_from_a = FitSimilarity(pa, pb);
  if (!Plausible(out.b_from_a, options)) return out;
  for (int k = 0; k < n; ++k) {
    const Eigen::Vector2d pred = out.b_from_a.leftCols<2>() * a.ground[unique[k].first] + out.b_from_a.col(2);
    if ((pred - b.ground[unique[k].second]).squaredNorm() < tol2) out.matches.push_back(unique[k]);
  }
  if (int(out.matches.size()) < options.min_inliers) out.matches.clear();
  return out;
}

}  // namespace wami
