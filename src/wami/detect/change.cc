#include "wami/detect/change.h"

#include <fmt/format.h>
#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>
#include <tbb/parallel_invoke.h>

#include <algorithm>
#include <cmath>
#include <cstring>
#include <iterator>
#include <limits>
#include <memory>
#include <optional>
#include <opencv2/imgproc.hpp>

#include "wami/core/error.h"
#include "wami/core/robust_fit.h"
#include "wami/texture/texel_stats.h"

namespace wami {
namespace {
constexpr float kNaN = std::numeric_limits<float>::quiet_NaN();
constexpr float kFar = 1e30f;  // a prediction that is never the closest: where there is none

// One row of z from its deviations: over the texel's own tail on the deviation's side, at least its
// spread and the floor (NaNs ignored); times the gain (and the filled or guessed texels' factor). A plain function
// with every operand loaded unconditionally, so that the loop has no branch and vectorises.
void ZRow(int cols, const float* dev, const float* expected, const float* spread, const float* q05, const float* q95,
          const std::uint8_t* mask, const float* predicted, float floor, float gain, float filled_gain, float guessed_gain,
          float* z) {
  const float inv_z = 1.0f / 1.645f;
  for (int c = 0; c < cols; ++c) {
    const float upper = (q95[c] - expected[c]) * inv_z, lower = (expected[c] - q05[c]) * inv_z;
    const float tail = dev[c] > 0 ? upper : lower;
    float sigma = floor;
    sigma = spread[c] > sigma ? spread[c] : sigma;
    sigma = tail > sigma ? tail : sigma;
    sigma *= mask[c] == kTexelFilled ? filled_gain : mask[c] == kTexelGuessed ? guessed_gain : gain;
    const float zc = dev[c] / sigma;
    z[c] = predicted[c] == kFar ? kNaN : zc;
  }
}

// Places a detection at pixel (d->u, d->v): where its ray meets the model range_m from the camera centre or,
// the range unknown (NaN), the plane z = ground_z. Sets d->world, d->eye and d->ground_z, and returns the
// ray's unit direction and range (world frame, metres); nullopt where the ray meets neither.
std::optional<std::pair<Eigen::Vector3d, double>> PlaceOnRay(const RayGrid& rays, const Rigid3d& cam_from_world, double range_m,
                                                             double ground_z, Detection* d) {
  const Eigen::Vector3d centre = cam_from_world.Inverse().translation;
  const Eigen::Vector3d dir =
      (cam_from_world.RotationMatrix().transpose() * rays.Direction(float(d->u), float(d->v)).cast<double>()).normalized();
  double t = range_m;
  if (!std::isfinite(t)) t = dir.z() < -1e-6 ? (ground_z - centre.z()) / dir.z() : std::numeric_limits<double>::quiet_NaN();
  if (!std::isfinite(t) || t <= 0) return std::nullopt;
  d->world = centre + t * dir, d->eye = centre, d->ground_z = ground_z;
  return std::make_pair(dir, t);
}

// The sum of src (CV_32F) over the side x side box about each pixel, zero beyond the image: running sums down
// the columns, then each row's box as side shifted adds of its padded column sums (vectorised; a running sum
// along a row is one long dependency chain, and OpenCV's boxFilter took 3x as long on these frames).
cv::Mat BoxSum(const cv::Mat& src, int side) {
  WAMI_CHECK(src.type() == CV_32F && side % 2 == 1);
  const int rows = src.rows, cols = src.cols, h = side / 2;
  cv::Mat out(src.size(), CV_32F);
  std::vector<float> column(std::size_t(cols + 2 * h), 0.f);  // h zeros either side
  float* col = column.data() + h;
  for (int r = 0; r < std::min(h, rows); ++r) {
    const float* s = src.ptr<float>(r);
    for (int c = 0; c < cols; ++c) col[c] += s[c];
  }
  for (int r = 0; r < rows; ++r) {
    if (r + h < rows) {
      const float* add = src.ptr<float>(r + h);
      for (int c = 0; c < cols; ++c) col[c] += add[c];
    }
    if (r - h - 1 >= 0) {
      const float* sub = src.ptr<float>(r - h - 1);
      for (int c = 0; c < cols; ++c) col[c] -= sub[c];
    }
    float* o = out.ptr<float>(r);
    const float* first = column.data();
    for (int c = 0; c < cols; ++c) o[c] = first[c];
    for (int j = 1; j < side; ++j)
      for (int c = 0; c < cols; ++c) o[c] += first[c + j];
  }
  return out;
}

// A split blob's parts: each at least this share of the blob's energy (sum z^2) ...
constexpr double kSplitMinShare = 0.25;
// ... their energy-weighted spreads along the blob's length summing to at most this share of the whole's
// (a uniform blob cut in half gives 0.25: the cut need not find a gap) ...
constexpr double kSplitMaxSpread = 0.35;
// ... their centres at least this far apart on the ground (m) ...
constexpr double kSplitMinSeparationM = 3.5;
// ... and one of them where a confirmed moving track expects a car within this (m), at most half as far from
// it as the whole blob's centre.
constexpr double kSplitReachM = 3.0;

// Two cars whose blobs merged (a queue, a car passing a stopped one): the blob's pixels (label k within
// `box`, |z| over grow) projected on its major axis (of the pixels' second moments cuu, cvv, cuv, whose
// larger eigenvalue is l1) and cut where the two parts' energy-weighted spread along
// it is least. Both parts, placed and sized as ExtractBlobs does, each scored by its own energy (and at
// least blobs.threshold), when a confirmed moving track expects one of them (`predicted`, work frame); none
// when none is expected or the cut fails the bounds above. (Keeping only the expected part lost the other
// car, often a mover whose track is not yet confirmed: seed 7's truth mesh 30 -> 51 false alarms.)
std::vector<Detection> SplitAlongLength(const cv::Mat& z, const cv::Mat& labels, int k, const cv::Rect& box, float grow,
                                        const Eigen::Vector2d& mean_px, double cuu, double cvv, double cuv, double l1, const Detection& whole,
                                        const BlobOptions& o, const RayGrid& rays, const Rigid3d& cam_from_world, double range_m,
                                        double ground_z, double gsd, double tilt, double stretch,
                                        const std::vector<Eigen::Vector2d>& predicted) {
  const Eigen::Vector2d axis = std::abs(cuv) > 1e-12 ? Eigen::Vector2d(l1 - cvv, cuv).normalized()
                                                     : (cuu >= cvv ? Eigen::Vector2d(1, 0) : Eigen::Vector2d(0, 1));
  struct Px {
    double along, energy;
    int c, r;
  };
  std::vector<Px> px;
  for (int r = box.y; r < box.y + box.height; ++r) {
    const int* lr = labels.ptr<int>(r);
    const float* zr = z.ptr<float>(r);
    for (int c = box.x; c < box.x + box.width; ++c)
      if (lr[c] == k && std::abs(zr[c]) > grow) px.push_back({axis.dot(Eigen::Vector2d(c, r) - mean_px), double(zr[c]) * zr[c], c, r});
  }
  if (px.size() < 4) return {};
  std::sort(px.begin(), px.end(), [](const Px& a, const Px& b) { return a.along < b.along; });
  double w = 0, s = 0, ss = 0;
  for (const Px& p : px) w += p.energy, s += p.energy * p.along, ss += p.energy * p.along * p.along;
  const double spread = ss - s * s / w;
  double w1 = 0, s1 = 0, ss1 = 0, best = spread;
  std::size_t cut = 0;
  for (std::size_t i = 0; i + 1 < px.size(); ++i) {
    w1 += px[i].energy, s1 += px[i].energy * px[i].along, ss1 += px[i].energy * px[i].along * px[i].along;
    const double w2 = w - w1, s2 = s - s1, ss2 = ss - ss1;
    if (w1 < kSplitMinShare * w || w2 < kSplitMinShare * w) continue;
    const double within = (ss1 - s1 * s1 / w1) + (ss2 - s2 * s2 / w2);
    if (within < best) best = within, cut = i + 1;
  }
  if (cut == 0 || best > kSplitMaxSpread * spread) return {};
  std::vector<Detection> parts;
  for (int part = 0; part < 2; ++part) {
    const std::size_t b = part == 0 ? 0 : cut, e = part == 0 ? cut : px.size();
    double pw = 0, pu = 0, pv = 0, energy = 0;
    for (std::size_t i = b; i < e; ++i) {
      const double wt = std::sqrt(px[i].energy);  // |z|, as for the whole blob's centroid
      pw += wt, pu += wt * px[i].c, pv += wt * px[i].r, energy += px[i].energy;
    }
    Detection q = whole;
    q.u = pu / pw, q.v = pv / pw, q.score = std::sqrt(energy), q.pixels = int(e - b);
    if (q.score < o.threshold || !PlaceOnRay(rays, cam_from_world, range_m, ground_z, &q)) return {};
    q.area_m2 = double(e - b) * gsd * gsd / tilt;
    q.length_m = (px[e - 1].along - px[b].along + 1) * gsd * stretch;
    parts.push_back(q);
  }
  if ((parts[0].world - parts[1].world).head<2>().norm() < kSplitMinSeparationM) return {};
  for (const Eigen::Vector2d& p : predicted) {
    const double to_part = std::min((parts[0].world.head<2>() - p).norm(), (parts[1].world.head<2>() - p).norm());
    if (to_part <= kSplitReachM && to_part < 0.5 * (whole.world.head<2>() - p).norm()) return parts;
  }
  return {};
}

// Sums of src over cell x cell blocks (the last row and column of blocks may be partial).
cv::Mat BlockSum(const cv::Mat& src, int cell) {
  WAMI_CHECK(src.type() == CV_32F && cell >= 1);
  const int rows = (src.rows + cell - 1) / cell, cols = (src.cols + cell - 1) / cell;
  cv::Mat out(rows, cols, CV_32F, cv::Scalar(0));
  std::vector<float> band(std::size_t(src.cols));
  for (int br = 0; br < rows; ++br) {
    std::fill(band.begin(), band.end(), 0.f);
    for (int r = br * cell; r < std::min(src.rows, (br + 1) * cell); ++r) {
      const float* s = src.ptr<float>(r);
      for (int c = 0; c < src.cols; ++c) band[std::size_t(c)] += s[c];
    }
    float* o = out.ptr<float>(br);
    for (int bc = 0; bc < cols; ++bc)
      for (int c = bc * cell; c < std::min(src.cols, (bc + 1) * cell); ++c) o[bc] += band[std::size_t(c)];
  }
  return out;
}
}  // namespace

void BlobOptions::Check() const {
  auto fail = [](const std::string& what) { throw InvalidOption("detect: " + what); };
  if (!(threshold > 0 && threshold < 1000)) fail(fmt::format("blobs.threshold must be in (0, 1000), got {}", threshold));
  if (!(dismount_threshold == 0 || (dismount_threshold > 0 && dismount_threshold < 1000)))
    fail(fmt::format("blobs.dismount_threshold must be 0 (= blobs.threshold) or in (0, 1000), got {}", dismount_threshold));
  if (!(grow_threshold > 0 && grow_threshold <= std::min(threshold, DismountThreshold())))
    fail("blobs.grow_threshold must be in (0, blobs.threshold] and at most blobs.dismount_threshold");
  if (merge_gap_px < 0 || merge_gap_px > 20) fail("blobs.merge_gap_px must be in [0, 20]");
  if (!(min_dismount_area_m2 >= 0 && min_dismount_area_m2 <= max_dismount_area_m2)) fail("blobs.min_dismount_area_m2 must be in [0, max_dismount_area_m2]");
  if (!(min_vehicle_area_m2 >= 0 && min_vehicle_area_m2 <= max_vehicle_area_m2)) fail("blobs.min_vehicle_area_m2 must be in [0, max_vehicle_area_m2]");
  if (!(max_vehicle_length_m > 0 && max_dismount_length_m > 0)) fail("blobs.max_*_length_m must be > 0");
  if (max_blobs < 1) fail("blobs.max_blobs must be >= 1");
  if (!(occluder_step_m > 0 && occluder_step_m <= 1000)) fail("blobs.occluder_step_m must be in (0, 1000]");
  if (!(suppress_radius_m >= 0 && suppress_radius_m < 100)) fail("blobs.suppress_radius_m must be in [0, 100)");
  if (!(split_length_m == 0 || (split_length_m > 0 && split_length_m <= 100)))
    fail(fmt::format("blobs.split_length_m must be 0 (off) or in (0, 100], got {}", split_length_m));
  if (!(faint_snr == 0 || (faint_snr >= 1 && faint_snr < 1000))) fail(fmt::format("blobs.faint_snr must be 0 (off) or in [1, 1000), got {}", faint_snr));
  if (!(faint_side_m > 0 && faint_side_m <= 20)) fail(fmt::format("blobs.faint_side_m must be in (0, 20], got {}", faint_side_m));
}

void ModelChangeOptions::Check() const {
  auto fail = [](const std::string& what) { throw InvalidOption("detect: " + what); };
  if (neighbourhood_px < 0 || neighbourhood_px > 5) fail(fmt::format("model.neighbourhood_px must be in [0, 5], got {}", neighbourhood_px));
  if (!(spread_floor_grey > 0 && spread_floor_grey < 100)) fail("model.spread_floor_grey must be in (0, 100)");
  if (!(filled_spread_factor >= 1 && filled_spread_factor < 100)) fail("model.filled_spread_factor must be in [1, 100)");
  if (!(guessed_spread_factor >= 1 && guessed_spread_factor < 100)) fail("model.guessed_spread_factor must be in [1, 100)");
  if (!(depth_edge_m >= 0 && depth_edge_m < 1e4)) fail(fmt::format("model.depth_edge_m must be in [0, 1e4), got {}", depth_edge_m));
  if (fit_samples < 200) fail(fmt::format("model.fit_samples must be >= 200, got {}", fit_samples));
}

ModelChange ChangeAgainstModel(const cv::Mat& frame_grey, const RenderedView& view, const ModelChangeOptions& o) {
  WAMI_CHECK(frame_grey.type() == CV_32F && frame_grey.size() == view.expected.size());
  WAMI_CHECK(!view.q05.empty() && !view.q95.empty());
  const int rows = frame_grey.rows, cols = frame_grey.cols;
  ModelChange out;
  std::vector<float> xs, ys;
  const int stride = std::max(1, int(std::sqrt(double(rows) * cols / o.fit_samples)));
  for (int r = stride / 2; r < rows; r += stride)
    for (int c = stride / 2; c < cols; c += stride)
      if (view.mask.at<std::uint8_t>(r, c) == kTexelObserved)
        xs.push_back(view.expected.at<float>(r, c)), ys.push_back(frame_grey.at<float>(r, c));
  if (xs.size() >= 200) {
    const RobustLineFit fit = FitLineRobust(xs, ys, 3, 3, 0.5);
    if (fit.ok && fit.gain > 0.2 && fit.gain < 5) out.gain = fit.gain, out.offset = fit.offset, out.fit_sigma = fit.sigma, out.normalised = true;
  }
  const float g = float(out.gain), b = float(out.offset);
  // Predictions padded by n pixels each way. Where there is none (and beyond the frame) the padding
  // holds kFar, which is never the closest, so the loops below need no bounds or NaN tests and vectorise.
  const int n = o.neighbourhood_px;
  const int pw = cols + 2 * n;
  const std::size_t padded_size = std::size_t(rows + 2 * n) * std::size_t(pw);
  // Only the padding is filled up front; the rows' insides are written below (these buffers are large).
  const std::unique_ptr<float[]> padded(new float[padded_size]);
  const auto pad_top_and_bottom = [&](float* buffer, float value) {
    std::fill(buffer, buffer + std::size_t(n) * std::size_t(pw), value);
    std::fill(buffer + std::size_t(rows + n) * std::size_t(pw), buffer + padded_size, value);
  };
  const auto pad_sides = [&](float* row, float value) { std::fill(row - n, row, value), std::fill(row + cols, row + cols + n, value); };
  pad_top_and_bottom(padded.get(), kFar);
  // Occlusion edges: the range spread over the neighbourhood. No surface (NaN, or beyond the frame)
  // counts as no spread: 0 for the farthest and kFar for the nearest, so a neighbourhood without any
  // surface spreads by -kFar.
  const bool edges = o.depth_edge_m > 0 && n > 0 && !view.range.empty();
  std::unique_ptr<float[]> range_far, range_near;
  if (edges) {
    range_far.reset(new float[padded_size]), range_near.reset(new float[padded_size]);
    pad_top_and_bottom(range_far.get(), 0.0f), pad_top_and_bottom(range_near.get(), kFar);
  }
  // Rows in parallel, in the caller's task arena.
  tbb::parallel_for(tbb::blocked_range<int>(0, rows, 16), [&](const tbb::blocked_range<int>& rr) {
    for (int r = rr.begin(); r != rr.end(); ++r) {
      const float* e = view.expected.ptr<float>(r);
      const std::uint8_t* m = view.mask.ptr<std::uint8_t>(r);
      const std::size_t at = std::size_t(r + n) * std::size_t(pw) + std::size_t(n);
      float* p = padded.get() + at;
      pad_sides(p, kFar);
      for (int c = 0; c < cols; ++c) p[c] = (m[c] == kTexelObserved || m[c] == kTexelFilled || m[c] == kTexelGuessed) ? g * e[c] + b : kFar;
      if (!edges) continue;
      const float* rg = view.range.ptr<float>(r);
      float* f = range_far.get() + at;
      float* nr = range_near.get() + at;
      pad_sides(f, 0.0f), pad_sides(nr, kFar);
      for (int c = 0; c < cols; ++c) {
        const bool known = rg[c] == rg[c];
        f[c] = known ? rg[c] : 0.0f, nr[c] = known ? rg[c] : kFar;
      }
    }
  });
  out.z.create(rows, cols, CV_32F);
  const float floor = float(o.spread_floor_grey), filled = float(o.filled_spread_factor), guessed = float(o.guessed_spread_factor);
  const float edge_m = float(o.depth_edge_m);
  tbb::parallel_for(tbb::blocked_range<int>(0, rows, 16), [&](const tbb::blocked_range<int>& rr) {
    std::vector<float> best(static_cast<std::size_t>(cols));
    std::vector<float> col_far, col_near, far, near;
    std::vector<std::uint8_t> edge;
    if (edges) {
      col_far.resize(std::size_t(pw)), col_near.resize(std::size_t(pw));
      far.resize(std::size_t(cols)), near.resize(std::size_t(cols)), edge.resize(std::size_t(cols));
    }
    for (int r = rr.begin(); r != rr.end(); ++r) {
      const float* obs = frame_grey.ptr<float>(r);
      const std::size_t at = std::size_t(r + n) * std::size_t(pw) + std::size_t(n);
      const float* centre = padded.get() + at;
      // The deviation from the closest prediction nearby (the centre's wins ties).
      for (int c = 0; c < cols; ++c) best[std::size_t(c)] = obs[c] - centre[c];
      for (int dr = -n; dr <= n; ++dr)
        for (int dc = -n; dc <= n; ++dc) {
          if (dr == 0 && dc == 0) continue;
          const float* p = centre + std::ptrdiff_t(dr) * pw + dc;
          for (int c = 0; c < cols; ++c) {
            const float d = obs[c] - p[c];
            best[std::size_t(c)] = std::abs(d) < std::abs(best[std::size_t(c)]) ? d : best[std::size_t(c)];
          }
        }
      if (edges) {
        // The range's max and min over the neighbourhood, separably: down the columns, then along the row.
        const float* f0 = range_far.get() + at - std::size_t(n);
        const float* n0 = range_near.get() + at - std::size_t(n);
        for (int c = 0; c < pw; ++c) col_far[std::size_t(c)] = f0[c], col_near[std::size_t(c)] = n0[c];
        for (int dr = -n; dr <= n; ++dr) {
          if (dr == 0) continue;
          const float* f = f0 + std::ptrdiff_t(dr) * pw;
          const float* nr = n0 + std::ptrdiff_t(dr) * pw;
          for (int c = 0; c < pw; ++c) {
            col_far[std::size_t(c)] = std::max(col_far[std::size_t(c)], f[c]);
            col_near[std::size_t(c)] = std::min(col_near[std::size_t(c)], nr[c]);
          }
        }
        for (int c = 0; c < cols; ++c) far[std::size_t(c)] = col_far[std::size_t(c)], near[std::size_t(c)] = col_near[std::size_t(c)];
        for (int dc = 1; dc <= 2 * n; ++dc)
          for (int c = 0; c < cols; ++c) {
            far[std::size_t(c)] = std::max(far[std::size_t(c)], col_far[std::size_t(c + dc)]);
            near[std::size_t(c)] = std::min(near[std::size_t(c)], col_near[std::size_t(c + dc)]);
          }
        for (int c = 0; c < cols; ++c) edge[std::size_t(c)] = far[std::size_t(c)] - near[std::size_t(c)] > edge_m;
        // Between the lowest and the highest prediction nearby: no deviation (a mixed pixel).
        for (int c = 0; c < cols; ++c) {
          if (!edge[std::size_t(c)]) continue;
          float lo = kFar, hi = -kFar;
          for (int dr = -n; dr <= n; ++dr)
            for (int dc = -n; dc <= n; ++dc) {
              const float p = centre[std::ptrdiff_t(dr) * pw + dc + c];
              if (p == kFar) continue;
              lo = std::min(lo, p), hi = std::max(hi, p);
            }
          if (lo <= obs[c] && obs[c] <= hi) best[std::size_t(c)] = 0;
        }
      }
      ZRow(cols, best.data(), view.expected.ptr<float>(r), view.spread.ptr<float>(r), view.q05.ptr<float>(r),
           view.q95.ptr<float>(r), view.mask.ptr<std::uint8_t>(r), centre, floor, g, g * filled, g * guessed, out.z.ptr<float>(r));
    }
  });
  return out;
}

cv::Mat StructureShaftPixels(const std::vector<StructureShaft>& shafts, const RayGrid& rays, const Rigid3d& cam_from_world,
                             const cv::Mat& range) {
  const Camera& cam = rays.camera();
  WAMI_CHECK(range.type() == CV_32F && range.rows == cam.height && range.cols == cam.width);
  cv::Mat shown = cv::Mat::zeros(range.size(), CV_8U);
  const Eigen::Matrix3d world_from_cam = cam_from_world.RotationMatrix().transpose();
  const Eigen::Vector3d centre = cam_from_world.Inverse().translation;
  for (const StructureShaft& s : shafts) {
    if (!(s.radius_m > 0) || !(s.top_z > s.bottom_z)) continue;
    // The pixels it can cover: its bounding box's corners projected (all of the image if one is behind).
    int c0 = cam.width, c1 = -1, r0 = cam.height, r1 = -1;
    bool behind = false;
    for (int k = 0; k < 8; ++k) {
      const Eigen::Vector3d corner(s.at.x() + ((k & 1) ? s.radius_m : -s.radius_m), s.at.y() + ((k & 2) ? s.radius_m : -s.radius_m),
                                   (k & 4) ? s.top_z : s.bottom_z);
      const std::optional<Eigen::Vector2d> px = cam.Project(cam_from_world * corner);
      if (!px) {
        behind = true;
        break;
      }
      c0 = std::min(c0, int(std::floor(px->x())) - 1), c1 = std::max(c1, int(std::ceil(px->x())) + 1);
      r0 = std::min(r0, int(std::floor(px->y())) - 1), r1 = std::max(r1, int(std::ceil(px->y())) + 1);
    }
    if (behind) c0 = 0, c1 = cam.width - 1, r0 = 0, r1 = cam.height - 1;
    c0 = std::max(c0, 0), r0 = std::max(r0, 0), c1 = std::min(c1, cam.width - 1), r1 = std::min(r1, cam.height - 1);
    const Eigen::Vector2d rel = centre.head<2>() - s.at;
    for (int r = r0; r <= r1; ++r) {
      std::uint8_t* out = shown.ptr<std::uint8_t>(r);
      const float* rr = range.ptr<float>(r);
      for (int c = c0; c <= c1; ++c) {
        const Eigen::Vector3d dir = world_from_cam * rays.PixelCentreDirection(c, r).cast<double>();
        // Where the ray is within radius_m of the axis: a t^2 + b t + cc <= 0 (t along dir).
        const double a = dir.head<2>().squaredNorm(), b = 2 * rel.dot(dir.head<2>()), cc = rel.squaredNorm() - s.radius_m * s.radius_m;
        const double disc = b * b - 4 * a * cc;
        if (a <= 0 || disc < 0) continue;
        double t_in = (-b - std::sqrt(disc)) / (2 * a), t_out = (-b + std::sqrt(disc)) / (2 * a);
        // ... and between its bottom and top.
        if (std::abs(dir.z()) > 1e-12) {
          const double ta = (s.bottom_z - centre.z()) / dir.z(), tb = (s.top_z - centre.z()) / dir.z();
          t_in = std::max(t_in, std::min(ta, tb)), t_out = std::min(t_out, std::max(ta, tb));
        } else if (centre.z() < s.bottom_z || centre.z() > s.top_z) {
          continue;
        }
        if (t_out <= t_in || t_out <= 0) continue;
        const double hit_m = std::max(t_in, 0.0) * dir.norm();
        if (std::isfinite(rr[c]) && double(rr[c]) <= hit_m) continue;  // the model's surface is in front of it
        out[c] = 255;
      }
    }
  }
  return shown;
}

std::vector<Detection> ExtractBlobs(const cv::Mat& z, const cv::Mat& range, const RayGrid& rays,
                                    const Rigid3d& cam_from_world, double ground_z, const BlobOptions& o,
                                    std::int64_t frame, BlobStats* stats_out, const std::vector<Eigen::Vector2d>* predicted) {
  WAMI_CHECK(z.type() == CV_32F && (range.empty() || range.size() == z.size()));
  BlobStats stats;
  cv::Mat grow(z.size(), CV_8U);
  const float tg = float(o.grow_threshold);
  const int cols = z.cols;  // a local: the stores below could otherwise alias z.cols, and not vectorise
  for (int r = 0; r < z.rows; ++r) {
    const float* zr = z.ptr<float>(r);
    std::uint8_t* gr = grow.ptr<std::uint8_t>(r);
    for (int c = 0; c < cols; ++c) gr[c] = std::abs(zr[c]) > tg ? 255 : 0;  // NaN compares false
  }
  cv::Mat joined;  // a separate buffer: dilating in place would grow the blobs themselves
  if (o.merge_gap_px == 0) joined = grow;
  else
    cv::dilate(grow, joined, cv::getStructuringElement(cv::MORPH_RECT, cv::Size(2 * o.merge_gap_px + 1, 2 * o.merge_gap_px + 1)));
  cv::Mat labels;
  const int n = cv::connectedComponents(joined, labels, 8, CV_32S);
  struct Acc {
    int count = 0;
    double w = 0, su = 0, sv = 0, pu = 0, pv = 0, suu = 0, svv = 0, suv = 0, peak = 0, energy = 0, range_sum = 0;
    int range_n = 0;
    bool bright = true;
    bool clipped = false;
    bool at_occluder = false;
    int rmin = 1 << 30, rmax = -1, cmin = 1 << 30, cmax = -1;  // its pixels' box
  };
  std::vector<Acc> acc(std::size_t(std::max(n, 1)));
  for (int r = 0; r < z.rows; ++r) {
    const int* lr = labels.ptr<int>(r);
    const std::uint8_t* gr = grow.ptr<std::uint8_t>(r);
    const float* zr = z.ptr<float>(r);
    // Blob pixels are few: jump from one to the next (memchr scans many bytes at a time).
    for (const std::uint8_t* p = gr; (p = static_cast<const std::uint8_t*>(std::memchr(p, 255, std::size_t(gr + cols - p)))); ++p) {
      const int c = int(p - gr);
      if (lr[c] == 0) continue;
      Acc& a = acc[std::size_t(lr[c])];
      const double w = std::abs(zr[c]);
      ++a.count;
      a.w += w, a.su += w * c, a.sv += w * r;
      a.pu += c, a.pv += r, a.suu += double(c) * c, a.svv += double(r) * r, a.suv += double(c) * r;
      a.energy += w * w;
      a.clipped |= c == 0 || r == 0 || c == cols - 1 || r == z.rows - 1;
      a.rmin = std::min(a.rmin, r), a.rmax = std::max(a.rmax, r), a.cmin = std::min(a.cmin, c), a.cmax = std::max(a.cmax, c);
      if (w > a.peak) a.peak = w, a.bright = zr[c] > 0;
      if (!range.empty()) {
        const float rg = range.at<float>(r, c);
        if (std::isfinite(rg)) {
          a.range_sum += rg, ++a.range_n;
          if (!a.at_occluder)
            for (int dr = -2; dr <= 2 && !a.at_occluder; dr += 2)
              for (int dc = -2; dc <= 2; dc += 2) {
                const int rr = r + dr, cc = c + dc;
                if (rr < 0 || cc < 0 || rr >= z.rows || cc >= cols) continue;
                if (range.at<float>(rr, cc) < rg - float(o.occluder_step_m)) a.at_occluder = true;  // NaN compares false
              }
        }
      }
    }
  }
  const Camera& cam = rays.camera();
  std::vector<Detection> out;
  for (int k = 1; k < n; ++k) {
    const Acc& a = acc[std::size_t(k)];
    const double score = std::sqrt(a.energy);  // the blob's combined z: sqrt(sum z^2)
    if (a.count == 0 || score < o.threshold) continue;
    if (++stats.blobs > o.max_blobs) {
      stats.saturated = true;
      out.clear();
      break;
    }
    Detection d;
    d.frame = frame;
    d.u = a.su / a.w, d.v = a.sv / a.w;
    d.score = score, d.pixels = a.count, d.bright = a.bright, d.clipped = a.clipped, d.at_occluder = a.at_occluder;
    const auto ray = PlaceOnRay(rays, cam_from_world, a.range_n > 0 ? a.range_sum / a.range_n : std::numeric_limits<double>::quiet_NaN(),
                                ground_z, &d);
    if (!ray) continue;
    const auto& [dir, t] = *ray;
    // Ground footprint of one pixel at that range, for objects on (near-)horizontal ground.
    const double gsd = t / cam.fx();
    const double tilt = std::max(0.2, std::abs(dir.z()));
    d.area_m2 = a.count * gsd * gsd / tilt;
    const double mu = a.pu / a.count, mv = a.pv / a.count;  // the blob's shape: unweighted second moments
    const double cuu = a.suu / a.count - mu * mu, cvv = a.svv / a.count - mv * mv, cuv = a.suv / a.count - mu * mv;
    const double tr = cuu + cvv, det = cuu * cvv - cuv * cuv;
    const double l1 = 0.5 * tr + std::sqrt(std::max(0.0, 0.25 * tr * tr - det)), l2 = std::max(0.0, tr - l1);
    const double stretch = 1 / std::sqrt(tilt);
    d.length_m = std::sqrt(12 * std::max(l1, 1.0 / 12)) * gsd * stretch;
    d.width_m = std::sqrt(12 * std::max(l2, 1.0 / 12)) * gsd * stretch;
    if (d.area_m2 < o.min_dismount_area_m2) {
      ++stats.rejected_small;
      continue;
    }
    if (d.area_m2 <= o.max_dismount_area_m2 && d.length_m <= o.max_dismount_length_m) {
      d.cls = "dismount";
    } else if (d.area_m2 >= o.min_vehicle_area_m2 && d.area_m2 <= o.max_vehicle_area_m2 && d.length_m <= o.max_vehicle_length_m) {
      d.cls = "vehicle";
    } else {
      ++(d.area_m2 > o.max_vehicle_area_m2 ? stats.rejected_large : stats.rejected_shape);
      continue;
    }
    if (o.split_length_m > 0 && predicted && !predicted->empty() && d.cls == "vehicle" && d.length_m >= o.split_length_m) {
      const std::vector<Detection> parts = SplitAlongLength(z, labels, k, {a.cmin, a.rmin, a.cmax - a.cmin + 1, a.rmax - a.rmin + 1}, tg,
                                                            {mu, mv}, cuu, cvv, cuv, l1, d, o, rays, cam_from_world,
                                                            a.range_n > 0 ? a.range_sum / a.range_n : std::numeric_limits<double>::quiet_NaN(),
                                                            ground_z, gsd, tilt, stretch, *predicted);
      if (!parts.empty()) {
        ++stats.split;
        out.insert(out.end(), parts.begin(), parts.end());
        continue;
      }
    }
    out.push_back(d);
  }
  // Strongest first; the weaker blobs near a kept one are parts of the same target.
  std::sort(out.begin(), out.end(), [](const Detection& a, const Detection& b) { return a.score > b.score; });
  std::vector<Detection> kept;
  for (const Detection& d : out) {
    bool near = false;
    for (const Detection& k : kept)
      if ((k.world - d.world).head<2>().norm() < o.suppress_radius_m) near = true;
    if (near) ++stats.suppressed;
    else kept.push_back(d);
  }
  if (stats_out) *stats_out = stats;
  return kept;
}

std::vector<Detection> FaintDetections(const cv::Mat& z, const cv::Mat& range, const RayGrid& rays, const Rigid3d& cam_from_world,
                                       double ground_z, const BlobOptions& o, const std::vector<Detection>& all_blobs,
                                       std::int64_t frame, double veto_score) {
  WAMI_CHECK(z.type() == CV_32F && (range.empty() || range.size() == z.size()));
  std::vector<Detection> out;
  if (o.faint_snr <= 0 || z.empty()) return out;
  std::vector<Detection> blobs;  // those that may hold a car
  std::copy_if(all_blobs.begin(), all_blobs.end(), std::back_inserter(blobs), [&](const Detection& d) { return d.score >= veto_score; });
  Detection centre;
  centre.u = 0.5 * z.cols, centre.v = 0.5 * z.rows;
  const auto centre_ray = PlaceOnRay(rays, cam_from_world, range.empty() ? std::numeric_limits<double>::quiet_NaN() : double(range.at<float>(z.rows / 2, z.cols / 2)),
                                     ground_z, &centre);
  if (!centre_ray) return out;
  const double gsd = centre_ray->second / rays.camera().fx() / std::max(0.2, std::abs(centre_ray->first.z()));
  const int side = 2 * int(std::lround(0.5 * o.faint_side_m / gsd)) + 1, half = side / 2;
  // The surroundings' mean varies slowly: summed over blocks of cell px, over a box of wide_cells blocks about
  // the pixel's block (about 8x the box's side), where at least a quarter of it is predicted.
  const int cell = half + 1, wide_cells = 2 * int(std::lround(4.0 * side / cell)) + 1;
  if (side < 3 || wide_cells * cell >= std::min(z.cols, z.rows)) return out;  // finer than 3 px, or the frame too small
  // On the calling thread's task arena: the clamped z and the predicted pixels; then the box's sums, where a box
  // holds an unpredicted pixel, and the surroundings' means side by side; then the SNR by bands of rows.
  cv::Mat clamped(z.size(), CV_32F), predicted(z.size(), CV_32F), unpredicted, sum, wide_mean;
  const float cap = float(o.grow_threshold);
  tbb::parallel_for(tbb::blocked_range<int>(0, z.rows, 64), [&](const tbb::blocked_range<int>& rows) {
    for (int r = rows.begin(); r < rows.end(); ++r) {
      const float* zr = z.ptr<float>(r);
      float* cr = clamped.ptr<float>(r);
      float* pr = predicted.ptr<float>(r);
      for (int c = 0; c < z.cols; ++c) {
        const bool ok = !std::isnan(zr[c]);
        cr[c] = ok ? std::clamp(zr[c], -cap, cap) : 0.f, pr[c] = ok ? 1.f : 0.f;
      }
    }
  });
  const float min_wide = 0.25f * float(wide_cells * cell) * float(wide_cells * cell);
  tbb::parallel_invoke(
      [&] {
        cv::compare(z, z, unpredicted, cv::CMP_NE);  // NaN is not itself
        cv::dilate(unpredicted, unpredicted, cv::getStructuringElement(cv::MORPH_RECT, cv::Size(side, side)));
      },
      [&] { sum = BoxSum(clamped, side); },
      [&] {
        const cv::Mat wide_sum = BoxSum(BlockSum(clamped, cell), wide_cells), wide_count = BoxSum(BlockSum(predicted, cell), wide_cells);
        wide_mean.create(wide_sum.size(), CV_32F);  // NaN: too little predicted
        for (int r = 0; r < wide_sum.rows; ++r)
          for (int c = 0; c < wide_sum.cols; ++c) {
            const float n = wide_count.at<float>(r, c);
            wide_mean.at<float>(r, c) = n >= min_wide ? wide_sum.at<float>(r, c) / n : std::numeric_limits<float>::quiet_NaN();
          }
      });
  const float box_pixels = float(side * side), inv_side = 1.f / float(side);
  cv::Mat snr(z.size(), CV_32F, cv::Scalar(0));  // signed; 0 where a box leaves the image or holds an unpredicted pixel
  tbb::parallel_for(tbb::blocked_range<int>(0, wide_mean.rows, 8), [&](const tbb::blocked_range<int>& blocks) {
    std::vector<float> mean_row(std::size_t(z.cols));
    for (int br = blocks.begin(); br < blocks.end(); ++br) {
      const float* wm = wide_mean.ptr<float>(br);  // the blocks' means along this band of rows
      for (int bc = 0; bc < wide_mean.cols; ++bc)
        for (int c = bc * cell; c < std::min(z.cols, (bc + 1) * cell); ++c) mean_row[std::size_t(c)] = wm[bc];
      for (int r = std::max(half, br * cell); r < std::min(z.rows - half, (br + 1) * cell); ++r) {
        const float* s = sum.ptr<float>(r);
        const std::uint8_t* u = unpredicted.ptr<std::uint8_t>(r);
        float* out_r = snr.ptr<float>(r);
        for (int c = half; c < z.cols - half; ++c) {
          const float v = (s[c] - box_pixels * mean_row[std::size_t(c)]) * inv_side;
          out_r[c] = u[c] || std::isnan(v) ? 0.f : v;
        }
      }
    }
  });
  const float floor = float(o.faint_snr);
  std::vector<cv::Point> over;  // |snr| at the floor or more
  for (int r = half; r < z.rows - half; ++r) {
    const float* sr = snr.ptr<float>(r);
    for (int c = half; c < z.cols - half; ++c)
      if (std::abs(sr[c]) >= floor) over.emplace_back(c, r);
  }
  struct Max {
    int u, v;
    float snr;
  };
  std::vector<Max> maxima;  // the largest |snr| within (side + 2) px square
  const int reach = half + 1;
  for (const cv::Point& p : over) {
    const float m = std::abs(snr.at<float>(p));
    bool is_max = true;
    for (int r = std::max(0, p.y - reach); r <= std::min(z.rows - 1, p.y + reach) && is_max; ++r) {
      const float* sr = snr.ptr<float>(r);
      for (int c = std::max(0, p.x - reach); c <= std::min(z.cols - 1, p.x + reach); ++c)
        if (std::abs(sr[c]) > m) {
          is_max = false;
          break;
        }
    }
    if (is_max) maxima.push_back({p.x, p.y, snr.at<float>(p)});
  }
  std::sort(maxima.begin(), maxima.end(), [](const Max& a, const Max& b) { return std::abs(a.snr) > std::abs(b.snr); });
  const double near2 = o.suppress_radius_m * o.suppress_radius_m;
  auto near = [&](const std::vector<Detection>& ds, const Eigen::Vector3d& at) {
    return std::any_of(ds.begin(), ds.end(), [&](const Detection& e) { return (e.world - at).head<2>().squaredNorm() < near2; });
  };
  for (const Max& m : maxima) {
    Detection d;
    d.frame = frame, d.u = m.u, d.v = m.v, d.score = std::abs(m.snr), d.bright = m.snr > 0;
    d.pixels = side * side;
    const float rg = range.empty() ? std::numeric_limits<float>::quiet_NaN() : range.at<float>(m.v, m.u);
    if (!PlaceOnRay(rays, cam_from_world, rg, ground_z, &d) || near(blobs, d.world) || near(out, d.world)) continue;
    d.clipped = m.u - half <= 0 || m.v - half <= 0 || m.u + half >= z.cols - 1 || m.v + half >= z.rows - 1;
    if (!range.empty() && std::isfinite(rg))  // an occluding edge within the box (and 2 px about it), as for a blob
      for (int r = std::max(0, m.v - half - 2); r <= std::min(z.rows - 1, m.v + half + 2) && !d.at_occluder; ++r) {
        const float* rr = range.ptr<float>(r);
        for (int c = std::max(0, m.u - half - 2); c <= std::min(z.cols - 1, m.u + half + 2); ++c)
          if (rr[c] < rg - float(o.occluder_step_m)) {  // NaN compares false
            d.at_occluder = true;
            break;
          }
      }
    d.cls = "vehicle", d.weak = true, d.faint = true;
    d.area_m2 = o.faint_side_m * o.faint_side_m, d.length_m = d.width_m = o.faint_side_m;
    out.push_back(d);
  }
  return out;
}

std::optional<Detection> GuidedDetection(const cv::Mat& z, const cv::Mat& range, const RayGrid& rays, const Rigid3d& cam_from_world,
                                         double ground_z, const Eigen::Vector3d& predicted, const Eigen::Vector2d& heading,
                                         double length_m, double width_m, double radius_m, double min_snr, double strong_z,
                                         std::int64_t frame) {
  WAMI_CHECK(z.type() == CV_32F && (range.empty() || range.size() == z.size()));
  const Camera& cam = rays.camera();
  auto pixel = [&](const Eigen::Vector3d& world) { return cam.Project(cam_from_world * world); };
  const std::optional<Eigen::Vector2d> at = pixel(predicted);
  if (!at || !(at->x() >= 0 && at->y() >= 0 && at->x() < z.cols && at->y() < z.rows)) return std::nullopt;
  // The footprint's axes in the image, pixels per metre.
  const Eigen::Vector3d along(heading.x(), heading.y(), 0), across(-heading.y(), heading.x(), 0);
  const std::optional<Eigen::Vector2d> a = pixel(predicted + along), b = pixel(predicted + across);
  if (!a || !b) return std::nullopt;
  const Eigen::Vector2d e_len = *a - *at, e_wid = *b - *at;
  const double px_per_m = std::max(e_len.norm(), e_wid.norm());
  if (!(px_per_m > 1e-3)) return std::nullopt;
  std::vector<cv::Point> offsets;  // the footprint's pixels about its centre, each once
  const double step = 0.5 / px_per_m;
  for (double s = -0.5 * length_m; s <= 0.5 * length_m + 1e-9; s += step)
    for (double t = -0.5 * width_m; t <= 0.5 * width_m + 1e-9; t += step) {
      const Eigen::Vector2d o = s * e_len + t * e_wid;
      offsets.emplace_back(int(std::lround(o.x())), int(std::lround(o.y())));
    }
  std::sort(offsets.begin(), offsets.end(), [](const cv::Point& p, const cv::Point& q) { return p.y != q.y ? p.y < q.y : p.x < q.x; });
  offsets.erase(std::unique(offsets.begin(), offsets.end()), offsets.end());
  const int reach = int(std::ceil(radius_m * px_per_m));
  const int cu = int(std::lround(at->x())), cv0 = int(std::lround(at->y()));
  double best_snr = -1, best_sum = 0;
  int best_u = cu, best_v = cv0, best_n = 0;
  bool best_cut = false;
  for (int dv = -reach; dv <= reach; ++dv)
    for (int du = -reach; du <= reach; ++du) {
      if (du * du + dv * dv > reach * reach) continue;
      const int u = cu + du, v = cv0 + dv;
      if (u < 0 || v < 0 || u >= z.cols || v >= z.rows) continue;
      double sum = 0;
      int n = 0, strong = 0;
      bool cut = false;  // part of the footprint beyond the image
      for (const cv::Point& o : offsets) {
        const int x = u + o.x, y = v + o.y;
        if (x < 0 || y < 0 || x >= z.cols || y >= z.rows) {
          cut = true;
          continue;
        }
        const float zv = z.at<float>(y, x);
        if (std::isnan(zv)) continue;
        ++n;
        // A strong pixel was the blobs' to find (one too large or too long for a mover is not one): it adds nothing.
        if (std::abs(zv) > strong_z) ++strong;
        else sum += zv;
      }
      if (4 * n < 3 * int(offsets.size()) || n == 0 || 3 * strong > n) continue;
      const double snr = std::abs(sum) / std::sqrt(double(n));
      if (snr > best_snr) best_snr = snr, best_sum = sum, best_u = u, best_v = v, best_n = n, best_cut = cut;
    }
  if (best_snr < min_snr) return std::nullopt;
  Detection d;
  d.frame = frame;
  d.u = best_u, d.v = best_v;
  d.score = best_snr, d.pixels = best_n, d.bright = best_sum > 0;
  if (!PlaceOnRay(rays, cam_from_world, range.empty() ? std::numeric_limits<double>::quiet_NaN() : double(range.at<float>(best_v, best_u)),
                  ground_z, &d))
    return std::nullopt;
  d.area_m2 = length_m * width_m, d.length_m = length_m, d.width_m = width_m;
  d.clipped = best_cut;
  return d;
}

int StationaryFilter::Apply(double time_s, std::vector<Detection>* detections) {
  const std::vector<Detection>* before = nullptr;
  for (auto it = history_.rbegin(); it != history_.rend() && !before; ++it)
    if (time_s - it->first >= lookback_s_) before = &it->second;
  std::vector<Detection> all = *detections;  // later frames compare with every detection, stationary ones too
  int dropped = 0;
  if (before) {
    std::vector<Detection> moving;
    for (const Detection& d : *detections) {
      const bool still = std::any_of(before->begin(), before->end(), [&](const Detection& b) {
        return (b.world - d.world).head<2>().norm() < radius_m_;
      });
      if (still) ++dropped;
      else moving.push_back(d);
    }
    *detections = std::move(moving);
  }
  history_.emplace_back(time_s, std::move(all));
  while (history_.size() > 64) history_.pop_front();
  return dropped;
}

}  // namespace wami
