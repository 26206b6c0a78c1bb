#include "wami/calibrate/bundle.h"

#include <ceres/ceres.h>
#include <ceres/rotation.h>
#include <fmt/format.h>

#include <chrono>
#include <cmath>

#include "wami/core/error.h"

namespace wami {

namespace {

// p_cam = M^T Exp(-b) Exp(-d) A^T (X - C), then the OPENCV projection with fx = fy = f.
struct Reprojection {
  Reprojection(const Eigen::Matrix3d& a, const Eigen::Matrix3d& m, const Eigen::Vector2d& obs, double weight = 1)
      : at(a.transpose()), mt(m.transpose()), pixel(obs), weight(weight) {}

  template <typename T>
  bool operator()(const T* intr, const T* boresight, const T* delta, const T* centre, const T* point, T* residual) const {
    T v[3] = {point[0] - centre[0], point[1] - centre[1], point[2] - centre[2]};
    T v1[3];
    for (int r = 0; r < 3; ++r) v1[r] = T(at(r, 0)) * v[0] + T(at(r, 1)) * v[1] + T(at(r, 2)) * v[2];
    const T minus_d[3] = {-delta[0], -delta[1], -delta[2]};
    const T minus_b[3] = {-boresight[0], -boresight[1], -boresight[2]};
    T v2[3], v3[3], p[3];
    ceres::AngleAxisRotatePoint(minus_d, v1, v2);
    ceres::AngleAxisRotatePoint(minus_b, v2, v3);
    for (int r = 0; r < 3; ++r) p[r] = T(mt(r, 0)) * v3[0] + T(mt(r, 1)) * v3[1] + T(mt(r, 2)) * v3[2];
    if (p[2] <= T(0)) return false;
    const T params[9] = {intr[0], intr[0], intr[1], intr[2], intr[3], intr[4], T(0), T(0), T(0)};
    T px[2];
    ProjectToPixel(params, p, px);
    residual[0] = (px[0] - T(pixel.x())) * T(weight);
    residual[1] = (px[1] - T(pixel.y())) * T(weight);
    return true;
  }

  Eigen::Matrix3d at, mt;
  Eigen::Vector2d pixel;
  double weight;
};

// Weak priors on k1, k2 (entries 3 and 4 of the intrinsics block) about the nominal camera's values.
struct DistortionPrior {
  double k1, k2, inv_k1, inv_k2;
  template <typename T>
  bool operator()(const T* intr, T* residual) const {
    residual[0] = (intr[3] - T(k1)) * T(inv_k1);
    residual[1] = (intr[4] - T(k2)) * T(inv_k2);
    return true;
  }
};

// The focal length (entry 0 of the intrinsics block) about a known value.
struct FocalPrior {
  double focal, inv_sigma;
  template <typename T>
  bool operator()(const T* intr, T* residual) const {
    residual[0] = (intr[0] - T(focal)) * T(inv_sigma);
    return true;
  }
};

struct Prior3 {
  Prior3(const Eigen::Vector3d& mean, double sigma) : mean(mean), inv_sigma(1.0 / sigma) {}
  template <typename T>
  bool operator()(const T* x, T* residual) const {
    for (int k = 0; k < 3; ++k) residual[k] = (x[k] - T(mean[k])) * T(inv_sigma);
    return true;
  }
  Eigen::Vector3d mean;
  double inv_sigma;
};

// delta_b - delta_a ~ N(0, sigma).
struct AttitudeDifference {
  double inv_sigma;
  template <typename T>
  bool operator()(const T* a, const T* b, T* residual) const {
    for (int k = 0; k < 3; ++k) residual[k] = (b[k] - a[k]) * T(inv_sigma);
    return true;
  }
};

// (C_b - C_a) - d ~ N(0, sigma).
struct CentreDifference {
  Eigen::Vector3d d;
  double inv_sigma;
  template <typename T>
  bool operator()(const T* a, const T* b, T* residual) const {
    for (int k = 0; k < 3; ++k) residual[k] = (b[k] - a[k] - T(d[k])) * T(inv_sigma);
    return true;
  }
};

double Rms(const std::vector<double>& r) {
  double s = 0;
  for (double v : r) s += v * v;
  return r.empty() ? 0 : std::sqrt(s / double(r.size()));
}

}  // namespace

void BundleOptions::Check() const {
  if (!(k1_sigma > 0) || !(k2_sigma > 0)) throw InvalidOption("bundle: k1_sigma and k2_sigma must be > 0");
  if (!(k2_corner_sigma_px > 0))
    throw InvalidOption(fmt::format("bundle: k2_corner_sigma_px must be > 0, got {}", k2_corner_sigma_px));
  if (!(coarse_loss_px > 0) || !(fine_loss_px > 0) || !(outlier_px > 0))
    throw InvalidOption("bundle: coarse_loss_px, fine_loss_px and outlier_px must be > 0");
  if (!(focal_prior_sigma_px >= 0) || (focal_prior_sigma_px > 0 && !(focal_prior_px > 0)))
    throw InvalidOption(fmt::format("bundle: focal_prior_sigma_px must be >= 0, and with it focal_prior_px > 0; got {} and {}",
                                    focal_prior_sigma_px, focal_prior_px));
  if (max_iterations < 1) throw InvalidOption(fmt::format("bundle: max_iterations must be >= 1, got {}", max_iterations));
  if (threads < 1) throw InvalidOption(fmt::format("bundle: threads must be >= 1, got {}", threads));
}

double DriftLinkSigma(double white, double walk_per_sqrt_s, double dt_s) {
  return std::sqrt(2 * white * white + walk_per_sqrt_s * walk_per_sqrt_s * std::abs(dt_s));
}

double EffectiveK2Sigma(const BundleOptions& options, const Camera& camera) {
  double r_max = 0;  // normalised radius of the farthest corner
  for (double u : {-0.5, camera.width - 0.5})
    for (double v : {-0.5, camera.height - 0.5})
      r_max = std::max(r_max, std::hypot((u - camera.cx()) / camera.fx(), (v - camera.cy()) / camera.fy()));
  const double corner_px_per_k2 = camera.fx() * std::pow(r_max, 5);  // the k2 term: x r^4, in pixels at the corner
  if (!(corner_px_per_k2 > 0)) return options.k2_sigma;
  return std::min(options.k2_sigma, options.k2_corner_sigma_px / corner_px_per_k2);
}

Eigen::Matrix3d BundleProblem::BodyFromCamera() const { return RotationFromAngleAxis(boresight) * body_from_camera_nominal; }

Rigid3d CamFromWorld(const BundleFrame& f, const Eigen::Matrix3d& body_from_camera) {
  const Eigen::Matrix3d world_from_cam = f.world_from_body_ins * RotationFromAngleAxis(f.attitude_correction) * body_from_camera;
  return Rigid3d(Eigen::Matrix3d(world_from_cam.transpose()), -world_from_cam.transpose() * f.centre);
}

Rigid3d BundleProblem::CamFromWorld(int k) const { return wami::CamFromWorld(frames[k], BodyFromCamera()); }

std::vector<double> BundleProblem::ResidualsPx() const {
  std::vector<double> out;
  out.reserve(observations.size());
  std::vector<Rigid3d> poses;
  for (int k = 0; k < int(frames.size()); ++k) poses.push_back(CamFromWorld(k));
  for (const BundleObservation& o : observations) {
    const auto px = intrinsics.Project(poses[o.frame] * points[o.point]);
    out.push_back(px ? (*px - o.pixel).norm() : 1e6);
  }
  return out;
}

namespace {

// The covariance of the intrinsics and the boresight at the solution of `problem`, its reprojection
// residuals (pixels) scaled to the observation noise `noise_px` (the kept observations' RMS).
BundleUncertainty Uncertainty(const BundleOptions& options, ceres::Problem* problem, double* intr, double* boresight,
                              double noise_px) {
  const auto t0 = std::chrono::steady_clock::now();
  BundleUncertainty u;
  ceres::Covariance::Options co;
  co.algorithm_type = ceres::SPARSE_QR;
  co.num_threads = options.threads;
  ceres::Covariance covariance(co);
  std::vector<std::pair<const double*, const double*>> blocks = {{intr, intr}};
  const bool with_boresight = problem->HasParameterBlock(boresight) && !problem->IsParameterBlockConstant(boresight);
  if (with_boresight) blocks.push_back({boresight, boresight});
  if (covariance.Compute(blocks, problem)) {
    double c[25], b[9];
    covariance.GetCovarianceBlock(intr, intr, c);
    u.computed = true;
    // The reprojection residuals are in pixels (noise taken as 1 px by the solver): the covariance is
    // scaled to the observed noise. The whitened priors get scaled with it, an approximation that
    // matters little for what the images determine (focal length, distortion, boresight).
    const double s2 = noise_px * noise_px;
    auto sigma = [&](double v) { return v > 0 ? std::sqrt(v * s2) : std::numeric_limits<double>::quiet_NaN(); };
    if (options.refine_focal) u.focal_px = sigma(c[0]);
    if (options.refine_distortion) u.k1 = sigma(c[18]), u.k2 = sigma(c[24]);
    if (with_boresight) {
      covariance.GetCovarianceBlock(boresight, boresight, b);
      for (int k = 0; k < 3; ++k) u.boresight_rad[k] = sigma(b[4 * k]);
    }
  }
  u.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  return u;
}

}  // namespace

BundleSummary AdjustBundle(const BundleOptions& options, BundleProblem* bp) {
  options.Check();
  const auto t0 = std::chrono::steady_clock::now();
  BundleSummary summary;
  summary.initial_rms_px = Rms(bp->ResidualsPx());
  summary.k2_sigma = EffectiveK2Sigma(options, bp->intrinsics);
  double intr[5] = {bp->intrinsics.fx(), bp->intrinsics.cx(), bp->intrinsics.cy(),
                    bp->intrinsics.params[camera_param::kK1], bp->intrinsics.params[camera_param::kK2]};
  std::vector<bool> keep(bp->observations.size(), true);
  for (int pass = 0; pass < 2; ++pass) {
    ceres::Problem problem;
    const double scale = pass == 0 ? options.coarse_loss_px : options.fine_loss_px;
    for (std::size_t i = 0; i < bp->observations.size(); ++i) {
      if (!keep[i]) continue;
      const BundleObservation& o = bp->observations[i];
      BundleFrame& f = bp->frames[o.frame];
      auto* cost = new ceres::AutoDiffCostFunction<Reprojection, 2, 5, 3, 3, 3, 3>(
          new Reprojection(f.world_from_body_ins, bp->body_from_camera_nominal, o.pixel, o.weight));
      problem.AddResidualBlock(cost, new ceres::HuberLoss(scale), intr, bp->boresight.data(), f.attitude_correction.data(),
                               f.centre.data(), bp->points[o.point].data());
    }
    for (BundleFrame& f : bp->frames) {
      if (!problem.HasParameterBlock(f.centre.data())) continue;
      if (f.fixed) {
        problem.SetParameterBlockConstant(f.centre.data());
        problem.SetParameterBlockConstant(f.attitude_correction.data());
        continue;
      }
      problem.AddResidualBlock(new ceres::AutoDiffCostFunction<Prior3, 3, 3>(new Prior3(f.gps_centre, f.gps_sigma_m)),
                               nullptr, f.centre.data());
      problem.AddResidualBlock(
          new ceres::AutoDiffCostFunction<Prior3, 3, 3>(new Prior3(f.attitude_prior, f.attitude_sigma_rad)), nullptr,
          f.attitude_correction.data());
    }
    // A drift-model link between frames a and b (over their blocks pa, pb) adds something only where both
    // frames are in the problem (a frame without observations is not) and not both are held.
    auto link_applies = [&](int a, int b, const double* pa, const double* pb) {
      return problem.HasParameterBlock(pa) && problem.HasParameterBlock(pb) && !(bp->frames[a].fixed && bp->frames[b].fixed);
    };
    for (const AttitudeLink& link : bp->attitude_links) {
      WAMI_CHECK(link.a >= 0 && link.b >= 0 && link.a < int(bp->frames.size()) && link.b < int(bp->frames.size()) && link.sigma_rad > 0);
      double* da = bp->frames[link.a].attitude_correction.data();
      double* db = bp->frames[link.b].attitude_correction.data();
      if (!link_applies(link.a, link.b, da, db)) continue;
      problem.AddResidualBlock(new ceres::AutoDiffCostFunction<AttitudeDifference, 3, 3, 3>(new AttitudeDifference{1.0 / link.sigma_rad}),
                               nullptr, da, db);
    }
    for (const CentreLink& link : bp->centre_links) {
      WAMI_CHECK(link.a >= 0 && link.b >= 0 && link.a < int(bp->frames.size()) && link.b < int(bp->frames.size()) && link.sigma_m > 0);
      double* ca = bp->frames[link.a].centre.data();
      double* cb = bp->frames[link.b].centre.data();
      if (!link_applies(link.a, link.b, ca, cb)) continue;
      problem.AddResidualBlock(new ceres::AutoDiffCostFunction<CentreDifference, 3, 3, 3>(
                                   new CentreDifference{link.gps_b_minus_a, 1.0 / link.sigma_m}),
                               nullptr, ca, cb);
    }
    if (problem.HasParameterBlock(intr) && options.refine_distortion)
      problem.AddResidualBlock(new ceres::AutoDiffCostFunction<DistortionPrior, 2, 5>(
                                   new DistortionPrior{bp->distortion_prior_mean.x(), bp->distortion_prior_mean.y(),
                                                       1.0 / options.k1_sigma, 1.0 / summary.k2_sigma}),
                               nullptr, intr);
    if (problem.HasParameterBlock(intr) && options.refine_focal && options.focal_prior_sigma_px > 0)
      problem.AddResidualBlock(new ceres::AutoDiffCostFunction<FocalPrior, 1, 5>(
                                   new FocalPrior{options.focal_prior_px, 1.0 / options.focal_prior_sigma_px}),
                               nullptr, intr);
    if (problem.HasParameterBlock(intr)) {
      std::vector<int> fixed;
      if (!options.refine_focal) fixed.push_back(0);
      if (!options.refine_principal_point) fixed.push_back(1), fixed.push_back(2);
      if (!options.refine_distortion) fixed.push_back(3), fixed.push_back(4);
      if (int(fixed.size()) == 5) problem.SetParameterBlockConstant(intr);
      else if (!fixed.empty()) problem.SetManifold(intr, new ceres::SubsetManifold(5, fixed));
    }
    if (!options.refine_boresight && problem.HasParameterBlock(bp->boresight.data()))
      problem.SetParameterBlockConstant(bp->boresight.data());
    ceres::Solver::Options so;
    so.linear_solver_type = ceres::SPARSE_SCHUR;
    so.max_num_iterations = options.max_iterations;
    so.num_threads = options.threads;
    so.logging_type = ceres::SILENT;
    so.function_tolerance = 1e-8;
    ceres::Solver::Summary s;
    ceres::Solve(so, &problem, &s);
    summary.iterations += int(s.iterations.size());
    summary.converged = s.termination_type == ceres::CONVERGENCE;
    bp->intrinsics.params[camera_param::kFx] = bp->intrinsics.params[camera_param::kFy] = intr[0];
    bp->intrinsics.params[camera_param::kCx] = intr[1];
    bp->intrinsics.params[camera_param::kCy] = intr[2];
    bp->intrinsics.params[camera_param::kK1] = intr[3];
    bp->intrinsics.params[camera_param::kK2] = intr[4];
    if (pass == 0) {
      const std::vector<double> r = bp->ResidualsPx();
      for (std::size_t i = 0; i < r.size(); ++i)
        if (r[i] > options.outlier_px) keep[i] = false, ++summary.dropped;
    } else {  // the final pass: its fit, and how well it determines the shared parameters
      std::vector<double> kept, kept_weighted;
      const std::vector<double> r = bp->ResidualsPx();
      for (std::size_t i = 0; i < r.size(); ++i)
        if (keep[i]) kept.push_back(r[i]), kept_weighted.push_back(r[i] * bp->observations[i].weight);
      summary.final_rms_px = Rms(kept);
      summary.observations = int(kept.size());
      if (options.uncertainty && problem.HasParameterBlock(intr)) {
        // A tie point whose rays are nearly parallel leaves the Jacobian rank deficient; a 100 m prior at
        // each point's solution (zero residual, so the solution stays) keeps the covariance defined. (1 km
        // was too weak for the sparse QR's rank tolerance on the clif-like preset's 8000 px focal length
        // and 45 keyframes: "rank deficient", no covariance.)
        for (Eigen::Vector3d& x : bp->points)
          if (problem.HasParameterBlock(x.data()))
            problem.AddResidualBlock(new ceres::AutoDiffCostFunction<Prior3, 3, 3>(new Prior3(x, 100.0)), nullptr, x.data());
        // The noise of a weight-1 observation: the weighted residuals' RMS.
        summary.uncertainty = Uncertainty(options, &problem, intr, bp->boresight.data(), Rms(kept_weighted));
      }
    }
  }
  summary.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  return summary;
}

ResectionSummary ResectFrame(const BundleOptions& options, const BundleProblem& model, const Eigen::Vector3d& attitude_prior,
                             const std::vector<Eigen::Vector3d>& points, const std::vector<Eigen::Vector2d>& pixels,
                             BundleFrame* frame, const std::vector<double>* weights) {
  options.Check();
  WAMI_CHECK(points.size() == pixels.size());
  WAMI_CHECK(!weights || weights->size() == points.size());
  ResectionSummary summary;
  summary.observations = int(points.size());
  double intr[5] = {model.intrinsics.fx(), model.intrinsics.cx(), model.intrinsics.cy(),
                    model.intrinsics.params[camera_param::kK1], model.intrinsics.params[camera_param::kK2]};
  Eigen::Vector3d boresight = model.boresight;
  std::vector<Eigen::Vector3d> fixed_points = points;
  const Eigen::Matrix3d body_from_camera = model.BodyFromCamera();
  auto residuals = [&] {
    std::vector<double> r;
    const Rigid3d cam = CamFromWorld(*frame, body_from_camera);
    for (std::size_t i = 0; i < points.size(); ++i) {
      const auto px = model.intrinsics.Project(cam * points[i]);
      r.push_back(px ? (*px - pixels[i]).norm() : 1e6);
    }
    return r;
  };
  std::vector<bool> keep(points.size(), true);
  {
    const std::vector<double> r = residuals();
    summary.initial_rms_px = Rms(r);
  }
  for (int pass = 0; pass < 2; ++pass) {
    ceres::Problem problem;
    const double scale = pass == 0 ? options.coarse_loss_px : options.fine_loss_px;
    for (std::size_t i = 0; i < points.size(); ++i) {
      if (!keep[i]) continue;
      auto* cost = new ceres::AutoDiffCostFunction<Reprojection, 2, 5, 3, 3, 3, 3>(
          new Reprojection(frame->world_from_body_ins, model.body_from_camera_nominal, pixels[i], weights ? (*weights)[i] : 1.0));
      problem.AddResidualBlock(cost, new ceres::HuberLoss(scale), intr, boresight.data(), frame->attitude_correction.data(),
                               frame->centre.data(), fixed_points[i].data());
      problem.SetParameterBlockConstant(fixed_points[i].data());
    }
    if (!problem.HasParameterBlock(intr)) break;
    problem.SetParameterBlockConstant(intr);
    problem.SetParameterBlockConstant(boresight.data());
    problem.AddResidualBlock(new ceres::AutoDiffCostFunction<Prior3, 3, 3>(new Prior3(frame->gps_centre, frame->gps_sigma_m)), nullptr,
                             frame->centre.data());
    problem.AddResidualBlock(new ceres::AutoDiffCostFunction<Prior3, 3, 3>(new Prior3(attitude_prior, frame->attitude_sigma_rad)),
                             nullptr, frame->attitude_correction.data());
    ceres::Solver::Options so;
    so.linear_solver_type = ceres::DENSE_QR;
    so.max_num_iterations = options.max_iterations;
    so.num_threads = 1;
    so.logging_type = ceres::SILENT;
    ceres::Solver::Summary s;
    ceres::Solve(so, &problem, &s);
    if (pass == 0) {
      const std::vector<double> r = residuals();
      for (std::size_t i = 0; i < r.size(); ++i)
        if (r[i] > options.outlier_px) keep[i] = false;
    }
  }
  std::vector<double> kept;
  const std::vector<double> r = residuals();
  for (std::size_t i = 0; i < r.size(); ++i)
    if (keep[i]) kept.push_back(r[i]);
  summary.kept = int(kept.size());
  summary.final_rms_px = Rms(kept);
  return summary;
}

std::optional<Eigen::Vector3d> TriangulateRays(const std::vector<Eigen::Vector3d>& centres,
                                               const std::vector<Eigen::Vector3d>& directions) {
  Eigen::Matrix3d a = Eigen::Matrix3d::Zero();
  Eigen::Vector3d b = Eigen::Vector3d::Zero();
  for (std::size_t k = 0; k < centres.size(); ++k) {
    const Eigen::Vector3d d = directions[k].normalized();
    const Eigen::Matrix3d p = Eigen::Matrix3d::Identity() - d * d.transpose();
    a += p;
    b += p * centres[k];
  }
  Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> eig(a);
  if (eig.eigenvalues()(0) < 1e-6 * eig.eigenvalues()(2)) return std::nullopt;
  return a.ldlt().solve(b);
}

}  // namespace wami
