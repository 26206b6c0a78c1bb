#include "wami/calibrate/patch_refine.h"

#include <fmt/format.h>
#include <tbb/parallel_for.h>

#include <Eigen/Cholesky>
#include <algorithm>
#include <chrono>
#include <cmath>

#include "wami/core/error.h"
#include "wami/core/statistics.h"

namespace wami {

void PatchRefineOptions::Check() const {
  if (!(half_size >= 2 && half_size <= 32)) throw InvalidOption(fmt::format("patch_refine: half_size must be in [2, 32], got {}", half_size));
  if (!(search_px >= 0 && search_px <= 16)) throw InvalidOption(fmt::format("patch_refine: search_px must be in [0, 16], got {}", search_px));
  if (!(max_shift_px > 0 && max_shift_px <= 50)) throw InvalidOption(fmt::format("patch_refine: max_shift_px must be in (0, 50], got {}", max_shift_px));
  if (!(min_ncc > -1 && min_ncc < 1)) throw InvalidOption(fmt::format("patch_refine: min_ncc must be in (-1, 1), got {}", min_ncc));
  if (!(min_eigen_ratio >= 0 && min_eigen_ratio <= 1))
    throw InvalidOption(fmt::format("patch_refine: min_eigen_ratio must be in [0, 1], got {}", min_eigen_ratio));
  if (!(outlier_px > 0)) throw InvalidOption(fmt::format("patch_refine: outlier_px must be positive, got {}", outlier_px));
  if (!(max_iterations >= 1 && max_iterations <= 200))
    throw InvalidOption(fmt::format("patch_refine: max_iterations must be in [1, 200], got {}", max_iterations));
}

namespace {

// Grey levels: a patch whose standard deviation is below this holds nothing to align.
constexpr double kMinContrast = 2.0;

// Bilinear sample of a CV_8U image; the caller keeps (x, y) within [0, cols - 1) x [0, rows - 1).
inline float Sample(const cv::Mat& image, double x, double y) {
  const int x0 = int(x), y0 = int(y);
  const float fx = float(x - x0), fy = float(y - y0);
  const std::uint8_t* r0 = image.ptr<std::uint8_t>(y0) + x0;
  const std::uint8_t* r1 = r0 + image.step[0];
  return (1 - fy) * ((1 - fx) * r0[0] + fx * r0[1]) + fy * ((1 - fx) * r1[0] + fx * r1[1]);
}

// Whether every sample within `reach` pixels of `centre` (and the gradient's half-pixel steps) is inside.
inline bool Inside(const cv::Mat& image, const Eigen::Vector2d& centre, double reach) {
  return centre.x() - reach >= 1 && centre.y() - reach >= 1 && centre.x() + reach < image.cols - 2 &&
         centre.y() + reach < image.rows - 2;
}

// The patch offsets, row by row.
std::vector<Eigen::Vector2d> Offsets(int h) {
  std::vector<Eigen::Vector2d> w;
  for (int y = -h; y <= h; ++y)
    for (int x = -h; x <= h; ++x) w.emplace_back(x, y);
  return w;
}

}  // namespace

bool PatchIsTextured(const cv::Mat& image, const Eigen::Vector2d& pixel, const PatchRefineOptions& options) {
  WAMI_CHECK(image.type() == CV_8U);
  const int h = options.half_size;
  if (!Inside(image, pixel, h + 1)) return false;
  double sum = 0, sum2 = 0, xx = 0, xy = 0, yy = 0;
  int n = 0;
  for (const Eigen::Vector2d& w : Offsets(h)) {
    const Eigen::Vector2d p = pixel + w;
    const double v = Sample(image, p.x(), p.y());
    const double gx = 0.5 * (Sample(image, p.x() + 1, p.y()) - Sample(image, p.x() - 1, p.y()));
    const double gy = 0.5 * (Sample(image, p.x(), p.y() + 1) - Sample(image, p.x(), p.y() - 1));
    sum += v, sum2 += v * v, ++n;
    xx += gx * gx, xy += gx * gy, yy += gy * gy;
  }
  const double var = sum2 / n - (sum / n) * (sum / n);
  if (!(var >= kMinContrast * kMinContrast)) return false;
  const double tr = xx + yy, det = xx * yy - xy * xy;
  const double disc = std::sqrt(std::max(0.0, 0.25 * tr * tr - det));
  const double large = 0.5 * tr + disc, small = 0.5 * tr - disc;
  return large > 0 && small >= options.min_eigen_ratio * large;
}

PatchAlignment AlignPatch(const cv::Mat& reference, const Eigen::Vector2d& reference_pixel, const cv::Mat& target,
                          const Eigen::Vector2d& predicted, const Eigen::Matrix2d& target_from_reference,
                          const PatchRefineOptions& options) {
  WAMI_CHECK(reference.type() == CV_8U && target.type() == CV_8U);
  PatchAlignment out;
  const int h = options.half_size;
  if (!Inside(reference, reference_pixel, h) || !predicted.allFinite() || !target_from_reference.allFinite()) return out;
  const std::vector<Eigen::Vector2d> w = Offsets(h);
  const int n = int(w.size());
  // The reference patch, standardised (zero mean, unit variance).
  std::vector<double> t(n);
  double mean = 0;
  for (int k = 0; k < n; ++k) mean += t[k] = Sample(reference, reference_pixel.x() + w[k].x(), reference_pixel.y() + w[k].y());
  mean /= n;
  double var = 0;
  for (double& v : t) v -= mean, var += v * v;
  var /= n;
  if (!(var >= kMinContrast * kMinContrast)) return out;
  const double inv_sd = 1 / std::sqrt(var);
  for (double& v : t) v *= inv_sd;
  // The target samples' offsets, and how far they reach from the centre.
  std::vector<Eigen::Vector2d> aw(n);
  double reach = 0;
  for (int k = 0; k < n; ++k) aw[k] = target_from_reference * w[k], reach = std::max(reach, aw[k].cwiseAbs().maxCoeff());
  if (!(reach < 4.0 * h)) return out;  // a target patch four times the reference's: not the same surface
  std::vector<double> s(n);
  auto ncc_at = [&](const Eigen::Vector2d& c) {
    double m = 0;
    for (int k = 0; k < n; ++k) m += s[k] = Sample(target, c.x() + aw[k].x(), c.y() + aw[k].y());
    m /= n;
    double st = 0, ss = 0;
    for (int k = 0; k < n; ++k) st += (s[k] - m) * t[k], ss += (s[k] - m) * (s[k] - m);
    return ss > 0 ? st / std::sqrt(ss * n) : -1.0;
  };
  // The best whole-pixel offset about the prediction.
  const int r = options.search_px;
  Eigen::Vector2d c = predicted;
  double best = -2;
  for (int dy = -r; dy <= r; ++dy)
    for (int dx = -r; dx <= r; ++dx) {
      const Eigen::Vector2d trial = predicted + Eigen::Vector2d(dx, dy);
      if (!Inside(target, trial, reach + 1)) continue;
      const double v = ncc_at(trial);
      if (v > best) best = v, c = trial;
    }
  if (best < -1) return out;
  const Eigen::Vector2d start = c;
  // Gauss-Newton on the translation with a gain and an offset: s(c + A w) = gain * t(w) + offset.
  double gain = 0, offset = 0;
  {
    ncc_at(c);
    double m = 0, v2 = 0;
    for (double v : s) m += v;
    m /= n;
    for (double v : s) v2 += (v - m) * (v - m);
    gain = std::sqrt(v2 / n), offset = m;
  }
  for (int it = 0; it < options.max_iterations; ++it) {
    Eigen::Matrix4d jtj = Eigen::Matrix4d::Zero();
    Eigen::Vector4d jtr = Eigen::Vector4d::Zero();
    for (int k = 0; k < n; ++k) {
      const double x = c.x() + aw[k].x(), y = c.y() + aw[k].y();
      const double v = Sample(target, x, y);
      const double gx = Sample(target, x + 0.5, y) - Sample(target, x - 0.5, y);
      const double gy = Sample(target, x, y + 0.5) - Sample(target, x, y - 0.5);
      const Eigen::Vector4d j(gx, gy, -t[k], -1.0);
      const double res = v - gain * t[k] - offset;
      jtj.selfadjointView<Eigen::Lower>().rankUpdate(j);
      jtr += j * res;
    }
    const Eigen::Vector4d step = -jtj.selfadjointView<Eigen::Lower>().ldlt().solve(jtr);
    if (!step.allFinite()) return out;
    c += step.head<2>();
    gain += step[2], offset += step[3];
    if ((c - start).norm() > 1.5 || !Inside(target, c, reach + 1)) return out;  // wandered off the best offset
    if (step.head<2>().norm() < 1e-3) break;
  }
  out.ncc = ncc_at(c);
  out.pixel = c;
  out.ok = out.ncc >= options.min_ncc && gain > 0;
  return out;
}

int AlignedObservationClass(double ncc, const PatchRefineOptions& options) {
  const int band = int(std::floor((ncc - options.min_ncc) / (1 - options.min_ncc) * kAlignedBands));
  return kAlignedObservation + std::clamp(band, 0, kAlignedBands - 1);
}

std::array<double, kObservationClasses> ClassWeights(const std::vector<double>& residuals_px, const std::vector<int>& classes,
                                                     double outlier_px, bool normalise) {
  WAMI_CHECK(residuals_px.size() == classes.size());
  std::array<double, kObservationClasses> sum2{}, weights{};
  std::array<int, kObservationClasses> count{};
  for (std::size_t o = 0; o < classes.size(); ++o) {
    WAMI_CHECK(classes[o] >= 0 && classes[o] < kObservationClasses);
    if (residuals_px[o] <= outlier_px) sum2[classes[o]] += residuals_px[o] * residuals_px[o], ++count[classes[o]];
  }
  constexpr int kMinCount = 20;
  weights.fill(1.0);
  if (count[kPlainObservation] < kMinCount || !(sum2[kPlainObservation] > 0)) return weights;
  const double plain = std::sqrt(sum2[kPlainObservation] / count[kPlainObservation]);
  for (int c = 0; c < kObservationClasses; ++c)
    if (count[c] >= kMinCount && sum2[c] > 0) weights[c] = plain / std::sqrt(sum2[c] / count[c]);
  if (normalise) {
    double w2 = 0;
    int total = 0;
    for (int c = 0; c < kObservationClasses; ++c) w2 += count[c] * weights[c] * weights[c], total += count[c];
    const double norm = std::sqrt(w2 / total);
    for (double& w : weights) w /= norm;
  }
  return weights;
}

bool PlaneInducedMap(const Camera& camera, const Rigid3d& reference_from_world, const Rigid3d& target_from_world,
                     double plane_z, const Eigen::Vector2d& reference_pixel, Eigen::Vector2d* predicted,
                     Eigen::Matrix2d* target_from_reference) {
  const Eigen::Matrix3d world_from_reference = reference_from_world.RotationMatrix().transpose();
  const Eigen::Vector3d centre = -(world_from_reference * reference_from_world.translation);
  auto map = [&](const Eigen::Vector2d& u, Eigen::Vector2d* out) {
    const Eigen::Vector3d d = world_from_reference * camera.Unproject(u);
    if (std::abs(d.z()) < 1e-12) return false;
    const double s = (plane_z - centre.z()) / d.z();
    if (!(s > 0)) return false;
    const auto px = camera.Project(target_from_world * (centre + s * d));
    if (!px) return false;
    *out = *px;
    return true;
  };
  Eigen::Vector2d c, xp, xm, yp, ym;
  if (!map(reference_pixel, &c) || !map(reference_pixel + Eigen::Vector2d(1, 0), &xp) ||
      !map(reference_pixel - Eigen::Vector2d(1, 0), &xm) || !map(reference_pixel + Eigen::Vector2d(0, 1), &yp) ||
      !map(reference_pixel - Eigen::Vector2d(0, 1), &ym))
    return false;
  *predicted = c;
  target_from_reference->col(0) = 0.5 * (xp - xm);
  target_from_reference->col(1) = 0.5 * (yp - ym);
  return true;
}

PatchRefineSummary RefineObservations(const PatchRefineOptions& options, const std::vector<cv::Mat>& images,
                                      BundleProblem* problem) {
  options.Check();
  WAMI_CHECK(images.size() == problem->frames.size());
  const auto t0 = std::chrono::steady_clock::now();
  PatchRefineSummary summary;
  const std::vector<double> residuals = problem->ResidualsPx();
  std::vector<Rigid3d> poses;
  std::vector<Eigen::Vector3d> centres;
  for (int k = 0; k < int(problem->frames.size()); ++k) {
    poses.push_back(problem->CamFromWorld(k));
    centres.push_back(-(poses.back().RotationMatrix().transpose() * poses.back().translation));
  }
  std::vector<std::vector<int>> of_point(problem->points.size());
  for (int o = 0; o < int(problem->observations.size()); ++o)
    if (residuals[o] <= options.outlier_px) of_point[problem->observations[o].point].push_back(o);
  summary.reference.assign(problem->points.size(), -1);
  std::vector<Eigen::Vector2d> refined(problem->observations.size(), Eigen::Vector2d::Constant(std::nan("")));
  std::vector<int> tried(problem->points.size(), 0);
  summary.observation_class.assign(problem->observations.size(), kPlainObservation);
  tbb::parallel_for(std::size_t(0), problem->points.size(), [&](std::size_t p) {
    std::vector<int>& obs = of_point[p];
    if (obs.size() < 2) return;
    const Eigen::Vector3d& x = problem->points[p];
    std::sort(obs.begin(), obs.end(), [&](int a, int b) {
      return (centres[problem->observations[a].frame] - x).squaredNorm() > (centres[problem->observations[b].frame] - x).squaredNorm();
    });
    int ref = -1;
    for (int o : obs)
      if (PatchIsTextured(images[problem->observations[o].frame], problem->observations[o].pixel, options)) {
        ref = o;
        break;
      }
    if (ref < 0) return;
    summary.reference[p] = ref;
    summary.observation_class[ref] = kReferenceObservation;
    const BundleObservation& r = problem->observations[ref];
    for (int o : obs) {
      if (o == ref) continue;
      const BundleObservation& b = problem->observations[o];
      ++tried[p];
      Eigen::Vector2d predicted;
      Eigen::Matrix2d a;
      if (!PlaneInducedMap(problem->intrinsics, poses[r.frame], poses[b.frame], x.z(), r.pixel, &predicted, &a)) continue;
      const PatchAlignment al = AlignPatch(images[r.frame], r.pixel, images[b.frame], predicted, a, options);
      if (al.ok && (al.pixel - b.pixel).norm() <= options.max_shift_px)
        refined[o] = al.pixel, summary.observation_class[o] = AlignedObservationClass(al.ncc, options);
    }
  });
  std::vector<double> shifts;
  for (std::size_t p = 0; p < problem->points.size(); ++p)
    if (summary.reference[p] >= 0) ++summary.points, summary.observations += tried[p];
  for (std::size_t o = 0; o < refined.size(); ++o) {
    if (!refined[o].allFinite()) continue;
    shifts.push_back((refined[o] - problem->observations[o].pixel).norm());
    problem->observations[o].pixel = refined[o];
  }
  summary.refined = int(shifts.size());
  if (!shifts.empty()) summary.median_shift_px = Median(std::move(shifts));
  summary.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  return summary;
}

}  // namespace wami
