#include "wami/georegister/georegister.h"

#include <fmt/format.h>
#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>
#include <tbb/parallel_reduce.h>
#include <tbb/task_arena.h>

#include <Eigen/Cholesky>
#include <algorithm>
#include <chrono>
#include <cmath>
#include <functional>
#include <limits>

#include "wami/core/error.h"
#include "wami/core/file_util.h"
#include <spdlog/spdlog.h>
#include "wami/io/cameras_io.h"
#include "wami/core/random.h"
#include "wami/core/statistics.h"
#include "wami/sensor/geodesy.h"

namespace wami {
namespace {

// A coarse MI peak less than this over the best elsewhere is ambiguous (two offsets fit about as well).
constexpr double kMinPeakRatio = 1.05;

double Seconds(std::chrono::steady_clock::time_point since) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - since).count();
}

CellWeight WeightOf(const std::string& name) {
  if (name == "gaussian") return CellWeight::kGaussian;
  if (name == "linear") return CellWeight::kLinear;
  return CellWeight::kUniform;
}

// The heights a bilinear lookup may use: a grid's altitude where it is in the mask (and, when
// `max_offset` is given, where its points' centroid lies within that of the cell centre), NaN elsewhere.
// One float array, so the refinement's lookups touch a quarter of the memory of the grid's own arrays.
struct HeightField {
  GridSpec spec;
  std::vector<float> z;
  double inv_spacing = 1;
};

HeightField HeightsOf(const AltitudeGrid& g, double max_offset = std::numeric_limits<double>::infinity(),
                      double max_std = std::numeric_limits<double>::infinity()) {
  HeightField f{g.spec, std::vector<float>(g.spec.size(), std::numeric_limits<float>::quiet_NaN()), 1 / g.spec.spacing};
  const double m2 = max_offset * max_offset;
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, f.z.size(), 1 << 16), [&](const tbb::blocked_range<std::size_t>& r) {
    for (std::size_t i = r.begin(); i < r.end(); ++i)
      if (g.mask[i] && g.CentroidOffset2(i) <= m2 && !(g.altitude_std[i] >= max_std)) f.z[i] = g.altitude[i];
  });
  return f;
}

// Bilinear height at a local position, and its gradient (d/dx, d/dy); false unless all four cells have one.
bool HeightAt(const HeightField& f, double x, double y, double* z, Eigen::Vector2d* gradient = nullptr) {
  const Eigen::Vector2d u((x - f.spec.left) * f.inv_spacing - 0.5, (f.spec.top - y) * f.inv_spacing - 0.5);  // GridSpec::CellAt
  const double fc = std::floor(u.x()), fr = std::floor(u.y());
  if (!(fc >= 0 && fr >= 0 && fc + 1 < f.spec.cols && fr + 1 < f.spec.rows)) return false;
  const std::size_t i00 = std::size_t(fr) * f.spec.cols + std::size_t(fc), i01 = i00 + f.spec.cols;
  const double h00 = f.z[i00], h10 = f.z[i00 + 1], h01 = f.z[i01], h11 = f.z[i01 + 1];
  if (std::isnan(h00 + h10 + h01 + h11)) return false;
  const double fx = u.x() - fc, fy = u.y() - fr;
  *z = (1 - fx) * (1 - fy) * h00 + fx * (1 - fy) * h10 + (1 - fx) * fy * h01 + fx * fy * h11;
  if (gradient) {
    // Columns run east, rows south.
    *gradient = Eigen::Vector2d(((1 - fy) * (h10 - h00) + fy * (h11 - h01)) / f.spec.spacing,
                                -((1 - fx) * (h01 - h00) + fx * (h11 - h10)) / f.spec.spacing);
  }
  return true;
}

// A similarity about a pivot c: p_ref = c + t + s R (p_model - c); the refinement's parameterisation.
struct PivotSim {
  Eigen::Vector3d c = Eigen::Vector3d::Zero(), t = Eigen::Vector3d::Zero();
  Eigen::Matrix3d R = Eigen::Matrix3d::Identity();
  double s = 1;
  Eigen::Vector3d Inverse(const Eigen::Vector3d& p) const { return c + R.transpose() * (p - c - t) / s; }
  // Left perturbation by d = (dt, dw, ds).
  PivotSim Perturbed(const Eigen::Matrix<double, 7, 1>& d) const {
    PivotSim o = *this;
    o.t += d.head<3>();
    o.R = RotationFromAngleAxis(d.segment<3>(3)) * R;
    o.s *= 1 + d[6];
    return o;
  }
  Sim3d ToSim3d() const { return Sim3d(s, Eigen::Quaterniond(R), c + t - s * (R * c)); }
  static PivotSim From(const Sim3d& sim, const Eigen::Vector3d& c) {
    PivotSim p;
    p.c = c;
    p.s = sim.scale;
    p.R = sim.rotation.toRotationMatrix();
    p.t = sim.translation - c + p.s * (p.R * c);
    return p;
  }
};

// Model cells whose points' centroid is further than this fraction of DistThresh from the centre (one-
// sided support at the data's edge) stay out of the refinement: their mean altitude belongs elsewhere.
constexpr double kInteriorFraction = 0.25;

// A PivotSim's inverse as used per point: q = c + R^T (p - c - t) / s = M p + b.
struct InverseMap {
  Eigen::Matrix3d M;  // R^T / s
  Eigen::Vector3d b;
  explicit InverseMap(const PivotSim& T) : M(T.R.transpose() / T.s), b(T.c - M * (T.c + T.t)) {}
};

// Vertical distance, scaled to the reference, of reference point p from the transformed model surface,
// and optionally its derivatives by the left perturbation (dt, dw, ds) of PivotSim::Perturbed.
bool Residual(const HeightField& model, const PivotSim& T, const InverseMap& inv, const Eigen::Vector3d& p, double* r,
              Eigen::Matrix<double, 7, 1>* jacobian = nullptr) {
  const Eigen::Vector3d q = inv.M * p + inv.b;
  double h;
  Eigen::Vector2d grad;
  if (!HeightAt(model, q.x(), q.y(), &h, jacobian ? &grad : nullptr)) return false;
  *r = T.s * (q.z() - h);
  if (jacobian) {
    // r = s (q_z - h(q_x, q_y)): dr/dq = s (-h_x, -h_y, 1); q = c + R^T v / s with v = p - c - t.
    const Eigen::Vector3d v = p - T.c - T.t;
    const Eigen::RowVector3d dr_dq = T.s * Eigen::RowVector3d(-grad.x(), -grad.y(), 1.0);
    const Eigen::Matrix3d& Rt_s = inv.M;
    Eigen::Matrix3d vx;
    vx << 0, -v.z(), v.y(), v.z(), 0, -v.x(), -v.y(), v.x(), 0;
    jacobian->segment<3>(0) = -(dr_dq * Rt_s).transpose();          // dq/dt = -R^T / s
    jacobian->segment<3>(3) = (dr_dq * Rt_s * vx).transpose();      // R' = Exp(w) R: dq/dw = R^T [v]x / s
    (*jacobian)[6] = *r + dr_dq * (-(Rt_s * v));                     // s' = s (1 + ds): r's own factor, and q
  }
  return true;
}

using Vec7 = Eigen::Matrix<double, 7, 1>;
using Mat7 = Eigen::Matrix<double, 7, 7>;

// Residual of every point at X (NaN where it has none, or where its `weights` entry is 0) and, when
// `jacobian` is given, its derivatives.
void Linearise(const HeightField& model, const std::vector<Eigen::Vector3d>& points, const std::vector<float>* weights, const PivotSim& X,
               std::vector<double>* residual, std::vector<Vec7>* jacobian) {
  residual->resize(points.size());
  if (jacobian) jacobian->resize(points.size());
  const InverseMap inv(X);
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, points.size(), 8192), [&](const tbb::blocked_range<std::size_t>& range) {
    for (std::size_t i = range.begin(); i < range.end(); ++i) {
      double r;
      const bool ok = (!weights || (*weights)[i] > 0) && Residual(model, X, inv, points[i], &r, jacobian ? &(*jacobian)[i] : nullptr);
      (*residual)[i] = ok ? r : std::numeric_limits<double>::quiet_NaN();
    }
  });
}

// Cauchy scale from the MAD of the finite residuals; NaN when fewer than 50 have one. The median of at
// most about 50 000 of them (evenly strided): as precise as the scale needs, and the serial median of
// every residual was a tenth of the refinement's time.
double CauchyScale(const std::vector<double>& residual) {
  std::vector<double> abs_r;
  const std::size_t stride = std::max<std::size_t>(1, residual.size() / 50000);
  abs_r.reserve(residual.size() / stride + 1);
  for (std::size_t i = 0; i < residual.size(); i += stride)
    if (std::isfinite(residual[i])) abs_r.push_back(std::abs(residual[i]));
  if (abs_r.size() < 50) return std::numeric_limits<double>::quiet_NaN();
  return 2.385 * std::max(1e-3, 1.4826 * Median(abs_r));
}

// Normal equations of the robustly weighted Gauss-Newton step.
struct NormalEquations {
  Mat7 H = Mat7::Zero();
  Vec7 g = Vec7::Zero();
  void Add(const Vec7& J, double r, double w) {
    H.noalias() += w * J * J.transpose();
    g.noalias() += w * r * J;
  }
  NormalEquations& operator+=(const NormalEquations& o) {
    H += o.H, g += o.g;
    return *this;
  }
};

double CauchyWeight(double r, double cauchy) {
  const double u = r / cauchy;
  return 1 / (1 + u * u);
}

// Parameters of the refinement (bits of Refine's `free`, in PivotSim::Perturbed's order): all seven, or
// the vertical ones (the altitude and the tilts about east and north).
constexpr unsigned kAllParameters = 0x7f;
constexpr unsigned kVerticalParameters = (1u << 2) | (1u << 3) | (1u << 4);
// Fewer flat cells than this: the altitude and tilts stay those of every cell.
constexpr std::size_t kMinFlatCells = 1000;

struct RefineOutcome {
  PivotSim T;
  int iterations = 0;
  std::size_t cells = 0;
  double inlier_fraction = 0, sigma = 0, rms = 0;
};

// The residuals and Jacobians of all points at one transform, unweighted: the bootstrap's refits all
// start from the solution, and share the linearisation the fit ended with instead of each making it again.
struct Linearisation {
  std::vector<double> residual;
  std::vector<Vec7> jacobian;
};

// Robust (Cauchy, scale from the MAD) Gauss-Newton over the 7 parameters with an analytic Jacobian and
// a doubling line search along each step (the robust problem creeps otherwise). `weights` (optional)
// multiply each point's robust weight. One pass over the points linearises at each accepted transform;
// the line search's trials evaluate residuals only. Sums are reduced in a fixed order, so the result
// does not depend on the thread schedule. `at_start`: the linearisation at T, unweighted (not made
// again); `at_end` (only without weights): receives the linearisation at the result.
RefineOutcome Refine(const HeightField& model, const std::vector<Eigen::Vector3d>& points, const std::vector<float>* weights,
                     PivotSim T, int iterations, double radius, double tolerance, const Linearisation* at_start = nullptr,
                     Linearisation* at_end = nullptr, unsigned free = kAllParameters) {
  WAMI_CHECK(!(at_end && weights));
  RefineOutcome out;
  const std::size_t n = points.size();
  std::vector<double> residual, trial;
  std::vector<Vec7> jacobian;
  const std::vector<Vec7>* J = &jacobian;  // the Jacobians at T
  auto weight_of = [&](std::size_t i) { return weights ? double((*weights)[i]) : 1.0; };
  // Robust cost over the points that have a residual at the current transform; one that loses its
  // residual at a trial keeps its current cost, so cells entering or leaving the overlap do not make the
  // cost jump (they would swamp the smooth change a small step makes).
  auto cost = [&](const std::vector<double>& at, double c) {
    return tbb::parallel_deterministic_reduce(
        tbb::blocked_range<std::size_t>(0, n, 8192), 0.0,
        [&](const tbb::blocked_range<std::size_t>& range, double sum) {
          for (std::size_t i = range.begin(); i < range.end(); ++i) {
            if (!std::isfinite(residual[i])) continue;
            const double u = (std::isfinite(at[i]) ? at[i] : residual[i]) / c;
            sum += weight_of(i) * 0.5 * c * c * std::log1p(u * u);
          }
          return sum;
        },
        std::plus<double>());
  };
  if (at_start) {
    residual = at_start->residual;
    if (weights)
      for (std::size_t i = 0; i < n; ++i)
        if (!((*weights)[i] > 0)) residual[i] = std::numeric_limits<double>::quiet_NaN();
    J = &at_start->jacobian;
  } else {
    Linearise(model, points, weights, T, &residual, &jacobian);
  }
  for (int it = 0; it < iterations; ++it) {
    const double cauchy = CauchyScale(residual);
    if (!std::isfinite(cauchy)) break;
    const NormalEquations ne = tbb::parallel_deterministic_reduce(
        tbb::blocked_range<std::size_t>(0, n, 8192), NormalEquations(),
        [&](const tbb::blocked_range<std::size_t>& range, NormalEquations a) {
          for (std::size_t i = range.begin(); i < range.end(); ++i)
            if (std::isfinite(residual[i])) a.Add((*J)[i], residual[i], weight_of(i) * CauchyWeight(residual[i], cauchy));
          return a;
        },
        [](NormalEquations a, const NormalEquations& b) { return a += b; });
    Mat7 H = ne.H;
    Vec7 g = ne.g;
    for (int k = 0; k < 7; ++k)
      if (!(free & (1u << k))) H.row(k).setZero(), H.col(k).setZero(), H(k, k) = 1, g[k] = 0;
    H.diagonal() *= 1 + 1e-9;
    const Vec7 d = -H.ldlt().solve(g);
    if (!d.allFinite()) break;
    // Doubling line search: the best of 1, 2, 4, ... steps (or halving when a full step does not help).
    auto trial_cost = [&](double a) {
      Linearise(model, points, weights, T.Perturbed(a * d), &trial, nullptr);
      return cost(trial, cauchy);
    };
    const double c0 = cost(residual, cauchy);
    double alpha = 1, best = trial_cost(1);
    if (best < c0) {
      for (double a2 = 2; a2 <= 32; a2 *= 2) {
        const double c2 = trial_cost(a2);
        if (!(c2 < best)) break;
        best = c2, alpha = a2;
      }
    } else {
      for (alpha = 0.5; alpha > 1e-3; alpha *= 0.5)
        if ((best = trial_cost(alpha)) < c0) break;
      if (!(best < c0)) break;  // no descent along the step: converged
    }
    T = T.Perturbed(alpha * d);
    out.iterations = it + 1;
    const double moved = alpha * std::max(d.head<3>().norm(), (d.segment<3>(3).norm() + std::abs(d[6])) * radius);
    const bool last = moved < tolerance || it + 1 == iterations;
    // The last step's Jacobians are needed only when handed out.
    Linearise(model, points, weights, T, &residual, last && !at_end ? nullptr : &jacobian);
    J = &jacobian;
    if (last) break;
  }
  if (at_end) {
    at_end->residual = residual;
    at_end->jacobian = J == &jacobian ? std::move(jacobian) : *J;
  }
  // Final statistics.
  std::vector<double> abs_r;
  double sum2 = 0;
  for (double r : residual) {
    if (!std::isfinite(r)) continue;
    abs_r.push_back(std::abs(r));
    sum2 += r * r;
  }
  out.T = T;
  out.cells = abs_r.size();
  if (!abs_r.empty()) {
    out.rms = std::sqrt(sum2 / abs_r.size());
    out.sigma = 1.4826 * Median(abs_r);
    out.inlier_fraction = double(std::count_if(abs_r.begin(), abs_r.end(), [&](double a) { return a < 3 * out.sigma; })) /
                          abs_r.size();
  }
  return out;
}

// Reference cells in the mask as 3D points: the weighted centroid of their points, the mean altitude.
std::vector<Eigen::Vector3d> GridPoints(const AltitudeGrid& g, std::vector<float>* altitude_std = nullptr) {
  std::vector<std::size_t> offset(g.spec.rows + 1, 0);
  tbb::parallel_for(0, g.spec.rows, [&](int row) {
    offset[row + 1] = std::size_t(std::count(g.mask.begin() + g.Index(0, row), g.mask.begin() + g.Index(0, row) + g.spec.cols, 1));
  });
  for (int row = 0; row < g.spec.rows; ++row) offset[row + 1] += offset[row];
  std::vector<Eigen::Vector3d> pts(offset[g.spec.rows]);
  if (altitude_std) altitude_std->resize(pts.size());
  tbb::parallel_for(0, g.spec.rows, [&](int row) {
    std::size_t k = offset[row];
    for (int col = 0; col < g.spec.cols; ++col) {
      const std::size_t i = g.Index(col, row);
      if (!g.mask[i]) continue;
      const Eigen::Vector2d c = g.spec.Centre(col, row);
      if (altitude_std) (*altitude_std)[k] = g.altitude_std[i];
      pts[k++] = Eigen::Vector3d(c.x() + g.centroid_dx[i], c.y() + g.centroid_dy[i], g.altitude[i]);
    }
  });
  return pts;
}

// The baseline without decoupling: exhaustive (dx, dy, dz) search of the mean absolute altitude
// difference on the coarsest level, then +-1 cell in all three per finer level.
Eigen::Vector3d JointSearch(const std::vector<const AltitudeGrid*>& ref, const std::vector<const AltitudeGrid*>& model, double max_offset,
                            int* evaluations) {
  auto cost = [&](int level, const Eigen::Vector3d& d) {
    const AltitudeGrid& r = *ref[level];
    const AltitudeGrid& m = *model[level];
    // Integer cell shifts on a shared lattice: model cell (c, r) lands on reference cell (c + kx, r - ky).
    const int kx = int(std::lround(d.x() / r.spec.spacing)), ky = int(std::lround(d.y() / r.spec.spacing));
    const int oc = int(std::lround((m.spec.left - r.spec.left) / r.spec.spacing)) + kx;
    const int orow = int(std::lround((r.spec.top - m.spec.top) / r.spec.spacing)) - ky;
    double sum = 0;
    std::size_t n = 0;
    for (int row = 0; row < m.spec.rows; ++row) {
      const int rr = row + orow;
      if (rr < 0 || rr >= r.spec.rows) continue;
      for (int col = 0; col < m.spec.cols; ++col) {
        const int rc = col + oc;
        if (rc < 0 || rc >= r.spec.cols) continue;
        const std::size_t mi = m.Index(col, row), ri = r.Index(rc, rr);
        if (!(m.mask[mi] && r.mask[ri])) continue;
        sum += std::abs(r.altitude[ri] - m.altitude[mi] - d.z());
        ++n;
      }
    }
    ++*evaluations;
    return n >= 200 ? sum / n : std::numeric_limits<double>::infinity();
  };
  const int top = int(ref.size()) - 1;
  const double sp = ref[top]->spec.spacing;
  const int reach = int(std::ceil(max_offset / sp));
  Eigen::Vector3d best = Eigen::Vector3d::Zero();
  double best_cost = std::numeric_limits<double>::infinity();
  for (int iz = -reach; iz <= reach; ++iz)
    for (int iy = -reach; iy <= reach; ++iy)
      for (int ix = -reach; ix <= reach; ++ix) {
        const Eigen::Vector3d d(ix * sp, iy * sp, iz * sp);
        const double c = cost(top, d);
        if (c < best_cost) best_cost = c, best = d;
      }
  for (int level = top - 1; level >= 0; --level) {
    const double s = ref[level]->spec.spacing;
    const Eigen::Vector3d centre = best;
    best_cost = std::numeric_limits<double>::infinity();
    for (int iz = -2; iz <= 2; ++iz)
      for (int iy = -1; iy <= 1; ++iy)
        for (int ix = -1; ix <= 1; ++ix) {
          const Eigen::Vector3d d = centre + Eigen::Vector3d(ix * s, iy * s, iz * s * 0.5);
          const double c = cost(level, d);
          if (c < best_cost) best_cost = c, best = d;
        }
  }
  return best;
}

// Standard deviation of the altitudes about their least-squares plane: what a horizontal offset can be
// measured against (a tilted plane offers nothing).
double PlaneResidualStd(const std::vector<Eigen::Vector3d>& p) {
  if (p.size() < 4) return 0;
  Eigen::Matrix3d A = Eigen::Matrix3d::Zero();
  Eigen::Vector3d b = Eigen::Vector3d::Zero();
  for (const auto& q : p) {
    const Eigen::Vector3d row(q.x(), q.y(), 1);
    A += row * row.transpose();
    b += row * q.z();
  }
  const Eigen::Vector3d plane = A.ldlt().solve(b);
  double s2 = 0;
  for (const auto& q : p) {
    const double r = q.z() - plane.dot(Eigen::Vector3d(q.x(), q.y(), 1));
    s2 += r * r;
  }
  return std::sqrt(s2 / p.size());
}

}  // namespace

void GeoregisterOptions::Check() const {
  auto fail = [](const std::string& what) { throw InvalidOption("georegister: " + what); };
  if (!(grid_spacing_m > 0 && grid_spacing_m <= 100)) fail(fmt::format("grid_spacing_m must be in (0, 100], got {}", grid_spacing_m));
  if (!(dist_thresh_m >= grid_spacing_m / 2 && dist_thresh_m <= 50 * grid_spacing_m))
    fail(fmt::format("dist_thresh_m must be in [grid_spacing_m / 2, 50 grid_spacing_m], got {}", dist_thresh_m));
  if (weight != "gaussian" && weight != "linear" && weight != "uniform")
    fail("weight must be gaussian, linear or uniform, got '" + weight + "'");
  if (mi_bins < 4 || mi_bins > 256) fail(fmt::format("mi_bins must be in [4, 256], got {}", mi_bins));
  if (!(max_offset_m >= grid_spacing_m && max_offset_m <= 10000)) fail(fmt::format("max_offset_m must be in [grid_spacing_m, 10000], got {}", max_offset_m));
  if (!(max_rotation_deg >= 0 && max_rotation_deg <= 45)) fail(fmt::format("max_rotation_deg must be in [0, 45], got {}", max_rotation_deg));
  if (!(max_scale_error >= 0 && max_scale_error <= 0.2)) fail(fmt::format("max_scale_error must be in [0, 0.2], got {}", max_scale_error));
  if (candidates < 1 || candidates > 20) fail(fmt::format("candidates must be in [1, 20], got {}", candidates));
  if (search != "decoupled" && search != "joint") fail("search must be decoupled or joint, got '" + search + "'");
  if (refine_iterations < 1 || refine_iterations > 200) fail(fmt::format("refine_iterations must be in [1, 200], got {}", refine_iterations));
  if (!(refine_tolerance_m > 0 && refine_tolerance_m <= 1)) fail(fmt::format("refine_tolerance_m must be in (0, 1], got {}", refine_tolerance_m));
  if (refine_max_cells < 1000) fail(fmt::format("refine_max_cells must be >= 1000, got {}", refine_max_cells));
  if (bootstrap < 0 || bootstrap > 1000) fail(fmt::format("bootstrap must be in [0, 1000], got {}", bootstrap));
  if (!(bootstrap_block_m > 0)) fail(fmt::format("bootstrap_block_m must be > 0, got {}", bootstrap_block_m));
  if (min_overlap_cells < 10) fail(fmt::format("min_overlap_cells must be >= 10, got {}", min_overlap_cells));
  if (low_overlap_cells < min_overlap_cells) fail("low_overlap_cells must be >= min_overlap_cells");
  if (!(min_relief_m >= 0)) fail("min_relief_m must be >= 0");
  if (!(max_uncertainty_m > 0)) fail("max_uncertainty_m must be > 0");
  if (!(top_surface_cell_m > 0 && top_surface_cell_m <= 10)) fail(fmt::format("top_surface_cell_m must be in (0, 10], got {}", top_surface_cell_m));
  if (!(top_surface_depth_m > 0)) fail(fmt::format("top_surface_depth_m must be > 0, got {}", top_surface_depth_m));
  if (!(flat_std_m >= 0 && flat_std_m <= 100)) fail(fmt::format("flat_std_m must be in [0, 100], got {}", flat_std_m));
}

void OrthoRegisterOptions::Check() const {
  auto fail = [](const std::string& what) { throw InvalidOption("georegister: ortho." + what); };
  if (!(max_offset_m > 0 && max_offset_m <= 10000)) fail(fmt::format("max_offset_m must be in (0, 10000], got {}", max_offset_m));
  if (!(max_rotation_deg >= 0 && max_rotation_deg <= 45)) fail(fmt::format("max_rotation_deg must be in [0, 45], got {}", max_rotation_deg));
  if (!(max_scale_error >= 0 && max_scale_error <= 0.2)) fail(fmt::format("max_scale_error must be in [0, 0.2], got {}", max_scale_error));
  if (mi_bins < 4 || mi_bins > 256) fail(fmt::format("mi_bins must be in [4, 256], got {}", mi_bins));
}

TransformDifference CompareTransforms(const Sim3d& a, const Sim3d& b, const std::vector<Eigen::Vector3d>& points) {
  TransformDifference d;
  double h2 = 0, v2 = 0;
  for (const Eigen::Vector3d& p : points) {
    const Eigen::Vector3d e = a * p - b * p;
    const double h = e.head<2>().norm(), v = std::abs(e.z());
    h2 += h * h;
    v2 += v * v;
    d.horizontal_max_m = std::max(d.horizontal_max_m, h);
    d.vertical_max_m = std::max(d.vertical_max_m, v);
  }
  if (!points.empty()) {
    d.horizontal_rms_m = std::sqrt(h2 / points.size());
    d.vertical_rms_m = std::sqrt(v2 / points.size());
  }
  d.rotation_deg = RotationAngle(a.rotation, b.rotation) * 180 / M_PI;
  d.scale_error = std::abs(a.scale / b.scale - 1);
  return d;
}

GeoregisterResult Georegister(const GeoregisterOptions& o, const PointCloud& model, const PointCloud& reference, int threads) {
  o.Check();
  const auto t_start = std::chrono::steady_clock::now();
  tbb::task_arena arena(threads > 0 ? threads : tbb::task_arena::automatic);
  GeoregisterResult result;
  GeoregisterReport& rep = result.report;
  rep.search = o.search;
  rep.grid_spacing_m = o.grid_spacing_m;
  if (model.size() < 3) throw Error("georegister: the model has fewer than 3 points");
  if (reference.size() < 3) throw Error("georegister: the reference has fewer than 3 points");

  // One CRS for both; its unit converts to metres.
  const std::string crs = CommonCrs(reference.crs_wkt, "reference", model.crs_wkt, "model", "georegister");
  if (model.crs_wkt.empty() || reference.crs_wkt.empty())
    rep.warnings.push_back(crs.empty() ? "neither input states a CRS: coordinates taken as metres"
                                       : "one input states no CRS: taken to be in the other's");
  rep.crs_wkt = crs;
  double mpu = 1;
  if (!crs.empty()) {
    const CrsDescription d = DescribeCrs(crs);
    if (d.type != "projected" && d.type.find("compound") == std::string::npos)
      throw Error("georegister: the inputs' CRS (" + d.name + ") is not projected; reproject to UTM or a national grid first");
    mpu = d.metres_per_unit;
  }
  rep.metres_per_unit = mpu;
  rep.model_points = model.size();
  rep.reference_points = reference.size();

  // Local frame: metres about the centre of the model's bounds within the reference's.
  const Eigen::AlignedBox3d mb = model.Bounds(), rb = reference.Bounds();
  const double reach_crs = (o.max_offset_m + o.dist_thresh_m) / mpu;
  Eigen::AlignedBox2d mb2(mb.min().head<2>(), mb.max().head<2>()), rb2(rb.min().head<2>(), rb.max().head<2>());
  Eigen::AlignedBox2d search = mb2;
  search.extend(mb2.min() - Eigen::Vector2d::Constant(reach_crs)).extend(mb2.max() + Eigen::Vector2d::Constant(reach_crs));
  const Eigen::AlignedBox2d overlap = search.intersection(rb2);
  if (overlap.isEmpty())
    throw Error(fmt::format("georegister: the model and the reference do not overlap, even {} m apart", o.max_offset_m));
  const Eigen::AlignedBox2d core = mb2.intersection(rb2);
  const Eigen::Vector2d centre = core.isEmpty() ? overlap.center() : core.center();
  const Eigen::Vector3d origin(std::round(centre.x()), std::round(centre.y()), 0.0);
  auto to_local = [&](const PointCloud& pc) {
    std::vector<Eigen::Vector3d> v(pc.size());
    arena.execute([&] {
      tbb::parallel_for(tbb::blocked_range<std::size_t>(0, pc.size(), 65536), [&](const tbb::blocked_range<std::size_t>& r) {
        for (std::size_t i = r.begin(); i < r.end(); ++i) v[i] = (pc.xyz[i] - origin) * mpu;
      });
    });
    return v;
  };
  auto t0 = std::chrono::steady_clock::now();
  const std::vector<Eigen::Vector3d> mpts =
      o.top_surface ? arena.execute([&] { return TopSurface(model.xyz, o.top_surface_cell_m, o.top_surface_depth_m, origin, mpu); })
                    : to_local(model);
  const std::vector<Eigen::Vector3d> rpts_all = to_local(reference);
  rep.model_top_points = mpts.size();
  rep.prepare_seconds = Seconds(t0);
  auto local_box = [&](const Eigen::AlignedBox2d& b) {
    return std::pair<Eigen::Vector2d, Eigen::Vector2d>((b.min() - origin.head<2>()) * mpu, (b.max() - origin.head<2>()) * mpu);
  };

  // Grids (paper: Altitude, AltitudeStd, Mask) on one lattice.
  t0 = std::chrono::steady_clock::now();
  const double s = o.grid_spacing_m;
  const auto [mlo, mhi] = local_box(mb2);
  const auto [olo, ohi] = local_box(overlap);
  const GridSpec mspec = GridSpec::Covering(mlo, mhi, s), rspec = GridSpec::Covering(olo, ohi, s);
  if (double(mspec.size()) > 4e8 || double(rspec.size()) > 4e8)
    throw Error(fmt::format("georegister: a {} m grid over this area has more than 400 million cells; use a coarser grid_spacing_m", s));
  arena.execute([&] {
    result.model_grid = BuildAltitudeGrid(mpts, mspec, o.dist_thresh_m, WeightOf(o.weight));
    result.reference_grid = BuildAltitudeGrid(rpts_all, rspec, o.dist_thresh_m, WeightOf(o.weight));
  });
  rep.model_cells = result.model_grid.valid;
  rep.reference_cells = result.reference_grid.valid;
  rep.grid_seconds = Seconds(t0);
  const AltitudeGrid& mg = result.model_grid;
  const AltitudeGrid& rg = result.reference_grid;
  if (rep.model_cells < std::size_t(o.min_overlap_cells) || rep.reference_cells < std::size_t(o.min_overlap_cells))
    throw Error(fmt::format("georegister: too few grid cells to register ({} model, {} reference within the search area; need {})",
                            rep.model_cells, rep.reference_cells, o.min_overlap_cells));

  // Pyramids.
  t0 = std::chrono::steady_clock::now();
  const int levels = PyramidLevels(s, o.max_offset_m, std::min(rep.model_cells, rep.reference_cells));
  rep.pyramid_levels = levels;
  // Levels 1.. are new grids; level 0 is the grids themselves (not copied).
  std::vector<AltitudeGrid> mcoarse, rcoarse;
  mcoarse.reserve(levels);
  rcoarse.reserve(levels);
  std::vector<const AltitudeGrid*> mpyr{&mg}, rpyr{&rg};
  arena.execute([&] {
    for (int k = 1; k < levels; ++k) {
      mpyr.push_back(&mcoarse.emplace_back(Downsample(*mpyr.back())));
      rpyr.push_back(&rcoarse.emplace_back(Downsample(*rpyr.back())));
    }
  });
  std::vector<BandGrid> mband, rband;
  for (int k = 0; k < levels; ++k) {
    mband.push_back(BandsOf(*mpyr[k]));
    rband.push_back(BandsOf(*rpyr[k]));
  }
  const Eigen::Vector2d pivot = Eigen::Vector2d::Zero();
  rep.pyramid_seconds = Seconds(t0);

  // Horizontal: MI (decoupled from altitude), or the joint baseline.
  AlignOptions ao;
  ao.max_offset_m = o.max_offset_m;
  ao.max_rotation_deg = o.max_rotation_deg;
  ao.max_scale_error = o.max_scale_error;
  ao.candidates = o.candidates;
  ao.bins = o.mi_bins;
  ao.finest_level = (o.refine && levels > 1) ? 1 : 0;
  // With the refinement to follow, the MI stage need only come within its reach: a tenth of a cell
  // (0.2 m at 2 m) instead of a fiftieth halves the evaluations at the finest level, and the final
  // errors are the same (docs/benchmarks.md).
  ao.tolerance_cells = o.refine ? 0.1 : 0.02;
  ao.max_samples = o.refine ? 100000 : 0;  // likewise: MI from 100 000 cells of the overlap is as good a start
  ao.recheck_below_ratio = kMinPeakRatio;
  double joint_dz = std::numeric_limits<double>::quiet_NaN();
  arena.execute([&] {
    if (o.search == "decoupled") {
      result.align = AlignMutualInformation(ao, rband, mband, pivot);
    } else {
      t0 = std::chrono::steady_clock::now();
      int evals = 0;
      const Eigen::Vector3d d = JointSearch(rpyr, mpyr, o.max_offset_m, &evals);
      result.align.search_seconds = Seconds(t0);
      result.align.evaluations = evals;
      result.align.coarsest_level = levels - 1;
      result.align.coarse_spacing_m = rpyr.back()->spec.spacing;
      result.align.transform.translation = d.head<2>();
      joint_dz = d.z();
      // The same local optimisation as the decoupled path, from the joint search's translation.
      AlignOptions local = ao;
      local.max_offset_m = std::max(2 * rpyr.back()->spec.spacing, s);
      std::vector<BandGrid> r1(rband.begin(), rband.begin() + std::max(1, levels - 1)),
          m1(mband.begin(), mband.begin() + std::max(1, levels - 1));
      // Shift the model bands by the joint estimate, then search a small window around it.
      const auto t1 = std::chrono::steady_clock::now();
      for (BandGrid& b : m1) {
        b.spec.left += d.x();
        b.spec.top += d.y();
      }
      local.finest_level = std::min(ao.finest_level, int(m1.size()) - 1);
      local.recheck_below_ratio = 0;  // its window is too small for a peak ratio
      AlignResult a = AlignMutualInformation(local, r1, m1, pivot);
      // Undo the shift: the model grid moved by d, so the total translation is d rotated in as well.
      a.transform.translation += a.transform.scale * Eigen::Rotation2Dd(a.transform.angle).toRotationMatrix() * d.head<2>();
      a.search_seconds = result.align.search_seconds;
      a.local_seconds = Seconds(t1);
      a.evaluations += evals;
      a.surface.clear();
      a.surface_side = 0;
      result.align = a;
    }
  });
  const AlignResult& al = result.align;
  if (!(al.metric > 0) && o.search == "decoupled")
    throw Error("georegister: no offset within max_offset_m gives enough overlapping cells between the model and the reference");
  rep.search_offset_m = al.transform.translation;
  rep.search_peak_ratio = al.peak_ratio;
  rep.search_peak_ratio_at_solution = al.peak_ratio_at_solution;
  rep.search_metric = al.metric;
  rep.search_evaluations = al.evaluations;
  rep.coarse_spacing_m = al.coarse_spacing_m;
  rep.horizontal = al.transform;
  rep.horizontal_metric = al.metric;
  rep.search_seconds = al.search_seconds;
  rep.local_seconds = al.local_seconds;

  // Altitude: the median altitude difference over the combined mask (minimises the mean |difference|).
  t0 = std::chrono::steady_clock::now();
  std::vector<float> rcells_std;
  const std::vector<Eigen::Vector3d> rcells = arena.execute([&] { return GridPoints(rg, &rcells_std); });
  const HeightField model_heights = arena.execute([&] { return HeightsOf(mg); });
  // The inverse similarity as an affine map (its sine and cosine once, not per cell).
  const Eigen::Vector2d q0 = al.transform.Invert(Eigen::Vector2d::Zero(), pivot);
  const Eigen::Vector2d qx = al.transform.Invert(Eigen::Vector2d::UnitX(), pivot) - q0, qy = al.transform.Invert(Eigen::Vector2d::UnitY(), pivot) - q0;
  std::vector<double> dz_all(rcells.size());
  arena.execute([&] {
    tbb::parallel_for(tbb::blocked_range<std::size_t>(0, rcells.size(), 1 << 14), [&](const tbb::blocked_range<std::size_t>& r) {
      for (std::size_t i = r.begin(); i < r.end(); ++i) {
        const Eigen::Vector2d q = q0 + rcells[i].x() * qx + rcells[i].y() * qy;
        double h;
        dz_all[i] = HeightAt(model_heights, q.x(), q.y(), &h) ? rcells[i].z() - al.transform.scale * h : std::numeric_limits<double>::quiet_NaN();
      }
    });
  });
  // The medians of at most about 200 000 overlapping cells, evenly strided (their precision is well
  // under the refinement's, which re-estimates the altitude).
  rep.overlap_cells = std::size_t(std::count_if(dz_all.begin(), dz_all.end(), [](double d) { return !std::isnan(d); }));
  const std::size_t stride = std::max<std::size_t>(1, rep.overlap_cells / 200000);
  std::vector<double> dz, ref_alt;
  dz.reserve(rep.overlap_cells / stride + 1);
  ref_alt.reserve(rep.overlap_cells / stride + 1);
  for (std::size_t i = 0, j = 0; i < rcells.size(); ++i)
    if (!std::isnan(dz_all[i]) && j++ % stride == 0) dz.push_back(dz_all[i]), ref_alt.push_back(rcells[i].z());
  if (rep.overlap_cells < std::size_t(o.min_overlap_cells))
    throw Error(fmt::format("georegister: only {} grid cells overlap after the horizontal registration (need {})",
                            rep.overlap_cells, o.min_overlap_cells));
  rep.altitude_offset_m = Median(dz);
  if (std::isfinite(joint_dz)) rep.warnings.push_back(fmt::format("joint search altitude {:.2f} m (median difference {:.2f} m)", joint_dz, rep.altitude_offset_m));
  rep.relief_m = PlaneResidualStd(rcells);
  rep.altitude_seconds = Seconds(t0);

  // The pivot for 3D: overlap centre horizontally, the reference's median altitude vertically.
  const Eigen::Vector3d c3(pivot.x(), pivot.y(), Median(ref_alt));
  PivotSim T;
  T.c = c3;
  T.s = al.transform.scale;
  T.R = Eigen::AngleAxisd(al.transform.angle, Eigen::Vector3d::UnitZ()).toRotationMatrix();
  // Horizontal part about the 2D pivot (= c3's x, y), altitude from the median difference: with the
  // scale acting about c3.z, z_ref = c3.z + t.z + s (z_model - c3.z) = s z_model + dz.
  T.t = Eigen::Vector3d(al.transform.translation.x(), al.transform.translation.y(), rep.altitude_offset_m - c3.z() * (1 - T.s));
  const double radius = 0.5 * std::hypot(rg.spec.cols * s, rg.spec.rows * s);

  // 7-DOF refinement and its block-bootstrap uncertainty, over an evenly thinned set of cells (a
  // pseudo-random subset: a regular stride would alias with the grid's rows).
  std::vector<Eigen::Vector3d> fit_cells;
  std::vector<float> fit_std;
  if (rcells.size() <= std::size_t(o.refine_max_cells)) {
    fit_cells = rcells;
    fit_std = rcells_std;
  } else {
    const double keep = double(o.refine_max_cells) / rcells.size();
    for (std::size_t i = 0; i < rcells.size(); ++i)
      if (UnitFromBits(Hash(i, 0x7e41)) < keep) fit_cells.push_back(rcells[i]), fit_std.push_back(rcells_std[i]);
  }
  const HeightField interior = o.refine ? arena.execute([&] { return HeightsOf(mg, kInteriorFraction * o.dist_thresh_m); }) : HeightField{};
  Linearisation at_solution;  // the refinement's last, where the bootstrap's refits start
  PivotSim T_all;             // its solution, over every cell
  HeightField flat_model;     // the flat stage's model heights, and its cells (flat_std_m): which of fit_cells
  std::vector<std::size_t> flat_index;
  std::vector<Eigen::Vector3d> flat_cells;
  if (o.refine) {
    t0 = std::chrono::steady_clock::now();
    arena.execute([&] {
      const RefineOutcome ro =
          Refine(interior, fit_cells, nullptr, T, o.refine_iterations, radius, o.refine_tolerance_m, nullptr, &at_solution);
      T = T_all = ro.T;
      rep.refine_iterations = ro.iterations;
      rep.refine_cells = ro.cells;
      rep.refine_inlier_fraction = ro.inlier_fraction;
      rep.refine_sigma_m = ro.sigma;
      rep.refine_rms_m = ro.rms;
      // Altitude and tilts again over the flat cells alone: what the model holds and the LIDAR does not
      // (cars and trees of the other epoch, roof edges the reconstruction rounded or widened) stands
      // mostly above the LIDAR, and over every cell pulls the heights down by centimetres
      // (docs/georegister.md step 6).
      if (o.flat_std_m > 0) {
        flat_model = HeightsOf(mg, kInteriorFraction * o.dist_thresh_m, o.flat_std_m);
        for (std::size_t i = 0; i < fit_cells.size(); ++i)
          if (fit_std[i] < o.flat_std_m) flat_index.push_back(i), flat_cells.push_back(fit_cells[i]);
        const RefineOutcome fo = Refine(flat_model, flat_cells, nullptr, T, o.refine_iterations, radius, o.refine_tolerance_m, nullptr,
                                        nullptr, kVerticalParameters);
        rep.flat_cells = fo.cells;
        if (fo.cells >= kMinFlatCells) {
          rep.flat_applied = true;
          rep.flat_vertical_step_m = (fo.T.t - T.t).z();
          rep.flat_tilt_step_deg = RotationAngle(Eigen::Quaterniond(fo.T.R), Eigen::Quaterniond(T.R)) * 180 / M_PI;
          rep.flat_sigma_m = fo.sigma;
          T = fo.T;
        } else {
          rep.warnings.push_back(fmt::format("only {} flat cells (std under flat_std_m {} m in both grids; {} needed): altitude and "
                                             "tilts are from every cell", fo.cells, o.flat_std_m, kMinFlatCells));
        }
      }
    });
    rep.refine_seconds = Seconds(t0);
  }
  const Sim3d local = T.ToSim3d();
  rep.local_ref_from_model = local;

  // Check points for displacement statistics: a sample of the overlap.
  std::vector<Eigen::Vector3d> check;
  for (std::size_t i = 0; i < rcells.size(); i += std::max<std::size_t>(1, rcells.size() / 2000)) check.push_back(T.Inverse(rcells[i]));
  if (o.refine && o.bootstrap > 0) {
    t0 = std::chrono::steady_clock::now();
    const double B = o.bootstrap_block_m;
    std::vector<int> block(fit_cells.size());
    const int bcols = int(std::ceil(rg.spec.cols * s / B)) + 1;
    int nblocks = 0;
    for (std::size_t i = 0; i < fit_cells.size(); ++i) {
      // Centroids may sit a little outside the grid: clamp into the block lattice.
      const int bx = std::clamp(int(std::floor((fit_cells[i].x() - rg.spec.left) / B)), 0, bcols - 1);
      const int by = std::max(0, int(std::floor((rg.spec.top - fit_cells[i].y()) / B)));
      block[i] = by * bcols + bx;
      nblocks = std::max(nblocks, block[i] + 1);
    }
    std::vector<int> used;
    {
      std::vector<char> seen(nblocks, 0);
      for (int b : block) seen[b] = 1;
      for (int b = 0; b < nblocks; ++b)
        if (seen[b]) used.push_back(b);
    }
    Rng rng(o.seed);
    double h2 = 0, v2 = 0, r2 = 0, s2 = 0;
    std::vector<float> w(fit_cells.size()), w_flat(rep.flat_applied ? flat_cells.size() : 0);
    std::vector<int> mult(nblocks, 0);
    arena.execute([&] {
      for (int k = 0; k < o.bootstrap; ++k) {
        std::fill(mult.begin(), mult.end(), 0);
        for (std::size_t j = 0; j < used.size(); ++j) ++mult[used[rng.UniformInt(0, int(used.size()) - 1)]];
        for (std::size_t i = 0; i < fit_cells.size(); ++i) w[i] = float(mult[block[i]]);
        // The whole refinement again on the resampled cells, from its solution.
        PivotSim Tb = Refine(interior, fit_cells, &w, T_all, 3, radius, o.refine_tolerance_m, &at_solution).T;
        if (rep.flat_applied) {
          for (std::size_t j = 0; j < flat_index.size(); ++j) w_flat[j] = w[flat_index[j]];
          Tb = Refine(flat_model, flat_cells, &w_flat, Tb, 3, radius, o.refine_tolerance_m, nullptr, nullptr, kVerticalParameters).T;
        }
        const TransformDifference d = CompareTransforms(Tb.ToSim3d(), local, check);
        h2 += d.horizontal_rms_m * d.horizontal_rms_m;
        v2 += d.vertical_rms_m * d.vertical_rms_m;
        r2 += d.rotation_deg * d.rotation_deg;
        s2 += d.scale_error * d.scale_error;
      }
    });
    const double n = o.bootstrap;
    rep.uncertainty.horizontal_rms_m = std::sqrt(h2 / n);
    rep.uncertainty.vertical_rms_m = std::sqrt(v2 / n);
    rep.uncertainty.rotation_deg = std::sqrt(r2 / n);
    rep.uncertainty.scale_error = std::sqrt(s2 / n);
    rep.bootstrap_samples = o.bootstrap;
    rep.bootstrap_seconds = Seconds(t0);
  }

  // Back to CRS units: ref_crs = U^-1 (local (U model_crs)), U(p) = (p - origin) mpu.
  const Sim3d U(mpu, Eigen::Quaterniond::Identity(), -origin * mpu);
  rep.ref_from_model = U.Inverse() * local * U;
  rep.pivot_crs = origin + c3 / mpu;

  // Confidence.
  auto low = [&](const std::string& why) {
    rep.low_confidence = true;
    rep.warnings.push_back(why);
  };
  if (rep.overlap_cells < std::size_t(o.low_overlap_cells))
    low(fmt::format("low confidence: only {} grid cells overlap (fewer than {})", rep.overlap_cells, o.low_overlap_cells));
  if (rep.relief_m < o.min_relief_m)
    low(fmt::format("low confidence: the overlap is nearly flat (altitude std about a plane {:.2f} m < {:.2f} m), so the horizontal offset is poorly determined",
                    rep.relief_m, o.min_relief_m));
  if (o.search == "decoupled" && al.peak_ratio < kMinPeakRatio && al.peak_ratio_at_solution < kMinPeakRatio)
    low(fmt::format("low confidence: the coarse mutual-information peak is not distinct (ratio {:.3f} to the best elsewhere; "
                    "{:.3f} at the solution's rotation and scale)", al.peak_ratio, al.peak_ratio_at_solution));
  if (rep.bootstrap_samples > 0 && rep.uncertainty.horizontal_rms_m > o.max_uncertainty_m)
    low(fmt::format("low confidence: bootstrap horizontal uncertainty {:.2f} m exceeds {:.2f} m", rep.uncertainty.horizontal_rms_m,
                    o.max_uncertainty_m));
  if (o.refine && rep.refine_inlier_fraction < 0.3)
    low(fmt::format("low confidence: only {:.0f} % of the overlap agrees after refinement", 100 * rep.refine_inlier_fraction));
  rep.total_seconds = Seconds(t_start);
  for (const std::string& w : rep.warnings) spdlog::warn("georegister: {}", w);
  return result;
}

std::vector<float> ResidualMap(const GeoregisterResult& result) {
  const AltitudeGrid& rg = result.reference_grid;
  const Sim3d inv = result.report.local_ref_from_model.Inverse();
  const double s = result.report.local_ref_from_model.scale;
  std::vector<float> out(rg.spec.size(), std::numeric_limits<float>::quiet_NaN());
  const HeightField heights = HeightsOf(result.model_grid);
  for (int row = 0; row < rg.spec.rows; ++row)
    for (int col = 0; col < rg.spec.cols; ++col) {
      const std::size_t i = rg.Index(col, row);
      if (!rg.mask[i]) continue;
      const Eigen::Vector2d c = rg.spec.Centre(col, row);
      const Eigen::Vector3d q = inv * Eigen::Vector3d(c.x(), c.y(), rg.altitude[i]);
      double h;
      if (HeightAt(heights, q.x(), q.y(), &h)) out[i] = float(s * (q.z() - h));
    }
  return out;
}

PointCloud SampleSurface(const TriangleMesh& mesh, double spacing) {
  PointCloud pc;
  pc.crs_wkt = mesh.crs_wkt;
  for (const auto& f : mesh.faces) {
    const Eigen::Vector3d& a = mesh.vertices[f[0]];
    const Eigen::Vector3d u = mesh.vertices[f[1]] - a, v = mesh.vertices[f[2]] - a;
    // Spacing as seen from above: a wall facet (little horizontal extent) gets few points, like in LIDAR.
    const double longest = std::max({u.head<2>().norm(), v.head<2>().norm(), (u - v).head<2>().norm()});
    if (!std::isfinite(longest)) continue;
    const int n = std::clamp(int(std::ceil(longest / spacing)), 1, 4096);
    for (int i = 0; i < n; ++i)
      for (int j = 0; i + j < n; ++j) {
        pc.xyz.push_back(a + ((i + 1.0 / 3) * u + (j + 1.0 / 3) * v) / n);
        if (i + j + 1 < n) pc.xyz.push_back(a + ((i + 2.0 / 3) * u + (j + 2.0 / 3) * v) / n);
      }
  }
  return pc;
}

PointCloud PointsFromRaster(const Raster& dsm) {
  if (dsm.bands.empty() || !dsm.geo_transform) throw Error("georegister: the DSM has no bands or no geo-transform");
  cv::Mat z;
  dsm.bands[0].convertTo(z, CV_64F);
  const double nodata = !dsm.nodata.empty() && dsm.nodata[0] ? *dsm.nodata[0] : std::numeric_limits<double>::quiet_NaN();
  PointCloud pc;
  pc.crs_wkt = dsm.crs_wkt;
  for (int row = 0; row < z.rows; ++row)
    for (int col = 0; col < z.cols; ++col) {
      const double h = z.at<double>(row, col);
      if (!std::isfinite(h) || h == nodata) continue;  // a NaN nodata equals nothing
      const Eigen::Vector2d xy = dsm.geo_transform->MapFromRaster(col + 0.5, row + 0.5);
      pc.xyz.emplace_back(xy.x(), xy.y(), h);
    }
  return pc;
}

void ApplySimilarity(const Sim3d& t, PointCloud* cloud) {
  for (Eigen::Vector3d& p : cloud->xyz) p = t * p;
}

void ApplySimilarity(const Sim3d& t, TriangleMesh* mesh) {
  for (Eigen::Vector3d& p : mesh->vertices) p = t * p;
  const Eigen::Matrix3f r = t.rotation.toRotationMatrix().cast<float>();
  for (Eigen::Vector3f& n : mesh->vertex_normals) n = r * n;
}

namespace {
nlohmann::ordered_json Vec(const Eigen::VectorXd& v) {
  nlohmann::ordered_json a = nlohmann::ordered_json::array();
  for (int i = 0; i < v.size(); ++i) a.push_back(v[i]);
  return a;
}
nlohmann::ordered_json Mat(const Eigen::MatrixXd& m) {
  nlohmann::ordered_json a = nlohmann::ordered_json::array();
  for (int r = 0; r < m.rows(); ++r) a.push_back(Vec(m.row(r).transpose()));
  return a;
}
nlohmann::ordered_json DiffJson(const TransformDifference& d) {
  return {{"horizontal_rms_m", d.horizontal_rms_m}, {"horizontal_max_m", d.horizontal_max_m}, {"vertical_rms_m", d.vertical_rms_m},
          {"vertical_max_m", d.vertical_max_m}, {"rotation_deg", d.rotation_deg}, {"scale_error", d.scale_error}};
}
// Tilts (about east and north) and heading (about up) of a small rotation, degrees.
Eigen::Vector3d SmallAngles(const Eigen::Quaterniond& q) {
  const Eigen::AngleAxisd aa(q);
  return aa.axis() * aa.angle() * 180 / M_PI;
}
}  // namespace

nlohmann::ordered_json GeoregisterReport::TransformJson() const {
  nlohmann::ordered_json j;
  j["schema"] = "wami.similarity";
  j["version"] = 1;
  j["maps"] = "model -> reference: p_ref = scale * rotation * p_model + translation (CRS units); equally p_ref = pivot + translation_at_pivot + scale * rotation * (p_model - pivot)";
  j["crs"] = crs_wkt;
  j["metres_per_unit"] = metres_per_unit;
  j["scale"] = ref_from_model.scale;
  j["rotation"] = Mat(ref_from_model.rotation.toRotationMatrix());
  const Eigen::Vector3d ang = SmallAngles(ref_from_model.rotation);
  j["rotation_deg"] = {{"about_east", ang.x()}, {"about_north", ang.y()}, {"about_up", ang.z()}};
  j["translation"] = Vec(ref_from_model.translation);
  j["pivot"] = Vec(pivot_crs);
  j["translation_at_pivot"] = Vec(ref_from_model * pivot_crs - pivot_crs);
  j["matrix"] = SimilarityMatrixJson(ref_from_model);
  j["uncertainty_1sigma"] = DiffJson(uncertainty);
  j["uncertainty_method"] = bootstrap_samples > 0 ? fmt::format("block bootstrap, {} resamplings", bootstrap_samples) : "none";
  j["low_confidence"] = low_confidence;
  return j;
}

nlohmann::ordered_json SimilarityMatrixJson(const Sim3d& similarity) { return Mat(similarity.ToMatrix4()); }

Sim3d SimilarityFromJson(const nlohmann::json& t) {
  try {
    Eigen::Matrix4d m;
    for (int r = 0; r < 4; ++r)
      for (int c = 0; c < 4; ++c) m(r, c) = t.at("matrix").at(r).at(c).get<double>();
    return Sim3d::FromMatrix4(m);
  } catch (const std::exception& e) {
    throw Error(std::string("not a wami.similarity transform: ") + e.what());
  }
}

Sim3d ReadSimilarity(const std::filesystem::path& path) {
  try {
    return SimilarityFromJson(nlohmann::json::parse(ReadFileText(path)));
  } catch (const FileError&) {
    throw;
  } catch (const std::exception& e) {
    throw FileError(path.string(), e.what());
  }
}

nlohmann::ordered_json GeoregisterReport::ToJson() const {
  nlohmann::ordered_json j;
  j["transform"] = TransformJson();
  j["inputs"] = {{"model_points", model_points}, {"model_top_surface_points", model_top_points}, {"reference_points", reference_points}};
  j["grids"] = {{"model_cells", model_cells}, {"reference_cells", reference_cells}, {"overlap_cells", overlap_cells},
                {"relief_m", relief_m}, {"spacing_m", grid_spacing_m}, {"pyramid_levels", pyramid_levels}, {"coarse_spacing_m", coarse_spacing_m}};
  j["search"] = {{"method", search}, {"offset_m", Vec(search_offset_m)}, {"peak_ratio", std::isfinite(search_peak_ratio) ? search_peak_ratio : 1e9},
                 {"peak_ratio_at_solution", std::isfinite(search_peak_ratio_at_solution) ? search_peak_ratio_at_solution : 1e9},
                 {"evaluations", search_evaluations}, {"seconds", search_seconds}};
  j["horizontal"] = {{"translation_m", Vec(horizontal.translation)}, {"rotation_deg", horizontal.angle * 180 / M_PI},
                     {"scale", horizontal.scale}, {"mutual_information", horizontal_metric}, {"seconds", local_seconds}};
  j["altitude"] = {{"offset_m", altitude_offset_m}, {"seconds", altitude_seconds}};
  j["refine"] = {{"iterations", refine_iterations}, {"cells", refine_cells}, {"inlier_fraction", refine_inlier_fraction},
                 {"robust_sigma_m", refine_sigma_m}, {"rms_m", refine_rms_m}, {"seconds", refine_seconds}};
  j["refine"]["flat"] = {{"cells", flat_cells}, {"applied", flat_applied}, {"vertical_step_m", flat_vertical_step_m},
                         {"tilt_step_deg", flat_tilt_step_deg}, {"robust_sigma_m", flat_sigma_m},
                         {"note", "altitude and tilts refit over the cells flat in both grids (flat_std_m), after the 7-DOF refinement over all"}};
  j["bootstrap"] = {{"samples", bootstrap_samples}, {"seconds", bootstrap_seconds}};
  j["low_confidence"] = low_confidence;
  j["warnings"] = warnings;
  j["seconds"] = {{"prepare", prepare_seconds}, {"grids", grid_seconds}, {"pyramid", pyramid_seconds}, {"search", search_seconds}, {"local", local_seconds}, {"altitude", altitude_seconds},
                  {"refine", refine_seconds}, {"bootstrap", bootstrap_seconds}, {"total", total_seconds}};
  return j;
}

Eigen::Vector2d ShiftAtOrthoPivot(const Sim3d& three_d, const OrthoRegisterReport& ortho) {
  const Eigen::Vector3d p(ortho.pivot_crs.x(), ortho.pivot_crs.y(), 0);
  return (three_d * p - p).head<2>() * ortho.metres_per_unit;
}

double OrthoDifferenceFrom3d(const Sim3d& three_d, const OrthoRegisterReport& ortho) {
  return (ShiftAtOrthoPivot(three_d, ortho) - ortho.transform.translation).norm();
}

Sim3d FrameRegistration(const Sim3d& three_d, double pivot_z, const OrthoRegisterReport& ortho) {
  const Eigen::Matrix3d r3 = three_d.rotation.toRotationMatrix();
  const double yaw3 = std::atan2(r3(1, 0), r3(0, 0));
  const Eigen::Matrix3d rotation = Eigen::AngleAxisd(ortho.transform.angle - yaw3, Eigen::Vector3d::UnitZ()).toRotationMatrix() * r3;
  const Eigen::Vector3d pivot(ortho.pivot_crs.x(), ortho.pivot_crs.y(), pivot_z);
  const Eigen::Vector2d to_xy = ortho.pivot_crs + ortho.transform.translation / ortho.metres_per_unit;
  const Eigen::Vector3d to(to_xy.x(), to_xy.y(), (three_d * pivot).z());
  const Eigen::Quaterniond q(rotation);
  return Sim3d(ortho.transform.scale, q.normalized(), to - ortho.transform.scale * (q.normalized() * pivot));
}

nlohmann::json TransformCameras(const nlohmann::json& cams, const Sim3d& t, bool turn_mount) {
  nlohmann::json out = cams;
  Eigen::Vector3d origin = Eigen::Vector3d::Zero();
  if (cams.contains("origin")) origin = Eigen::Vector3d(cams["origin"][0].get<double>(), cams["origin"][1].get<double>(), cams["origin"][2].get<double>());
  // In the file's world frame (CRS - origin): W(p) = t(p + origin) - origin.
  const Sim3d W = Sim3d(1, Eigen::Quaterniond::Identity(), -origin) * t * Sim3d(1, Eigen::Quaterniond::Identity(), origin);
  const Eigen::Matrix3d R = W.rotation.toRotationMatrix();
  Eigen::Vector4d seen_sum = Eigen::Vector4d::Zero();  // the frame's turn as each camera sees it (quaternion sum: a chordal mean of rotations this close)
  for (auto& f : out["frames"]) {
    const Rigid3d pose = PoseFromJson(f["cam_from_world"]);
    const Eigen::Vector3d centre = pose.Inverse().translation;
    const Eigen::Matrix3d cam_R = pose.RotationMatrix() * R.transpose();
    const Eigen::Vector3d new_centre = W * centre;
    f["cam_from_world"] = PoseToJson(Rigid3d(cam_R, -cam_R * new_centre));
    const Eigen::Quaterniond seen(Eigen::Matrix3d(pose.RotationMatrix() * R * pose.RotationMatrix().transpose()));
    seen_sum += seen.w() < 0 ? Eigen::Vector4d(-seen.coeffs()) : Eigen::Vector4d(seen.coeffs());
  }
  if (turn_mount && cams.contains("body_from_camera") && seen_sum.norm() > 0) {
    const Eigen::Matrix3d body_from_camera = Matrix3FromJson(cams["body_from_camera"]);
    const Eigen::Quaterniond mean_seen = Eigen::Quaterniond(seen_sum[3], seen_sum[0], seen_sum[1], seen_sum[2]).normalized();
    // world_ref_from_camera = R world_from_body body_from_camera, = world_from_body (body_from_camera mean_seen),
    // mean_seen = camera_from_world R world_from_camera: the turn seen from the camera.
    const Eigen::Matrix3d turned = body_from_camera * mean_seen.toRotationMatrix();
    out["body_from_camera"] = Mat(turned);
    out["mount_turned_deg"] = Eigen::AngleAxisd(mean_seen).angle() * 180 / M_PI;
  }
  if (out.contains("terrain_z") && out["terrain_z"].is_number()) {
    const double z = out["terrain_z"].get<double>();
    out["terrain_z"] = (W * Eigen::Vector3d(0, 0, z)).z();
  }
  out["georegistered"] = true;
  return out;
}

}  // namespace wami
