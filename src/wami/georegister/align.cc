#include "wami/georegister/align.h"

#include <tbb/blocked_range.h>
#include <tbb/enumerable_thread_specific.h>
#include <tbb/parallel_for.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <limits>
#include <numeric>
#include <stdexcept>

namespace wami {

namespace {
double Seconds(std::chrono::steady_clock::time_point since) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - since).count();
}
}  // namespace

std::size_t BandGrid::Valid() const { return std::size_t(std::count(mask.begin(), mask.end(), 1)); }

BandGrid BandsOf(const AltitudeGrid& grid) {
  BandGrid b;
  b.spec = grid.spec;
  b.bands = {grid.altitude, grid.altitude_std};
  b.mask = grid.mask;
  return b;
}

BandGrid DownsampleMean(const BandGrid& fine) {
  BandGrid g;
  g.spec = fine.spec;
  g.spec.spacing *= 2;
  g.spec.cols = (fine.spec.cols + 1) / 2;
  g.spec.rows = (fine.spec.rows + 1) / 2;
  g.mask.assign(g.spec.size(), 0);
  g.bands.assign(fine.bands.size(), std::vector<float>(g.spec.size(), std::numeric_limits<float>::quiet_NaN()));
  for (int row = 0; row < g.spec.rows; ++row)
    for (int col = 0; col < g.spec.cols; ++col) {
      std::vector<double> sum(fine.bands.size(), 0.0);
      int n = 0;
      for (int dr = 0; dr < 2; ++dr)
        for (int dc = 0; dc < 2; ++dc) {
          const int c = 2 * col + dc, r = 2 * row + dr;
          if (c >= fine.spec.cols || r >= fine.spec.rows) continue;
          const std::size_t i = std::size_t(r) * fine.spec.cols + c;
          if (!fine.mask[i]) continue;
          ++n;
          for (std::size_t b = 0; b < sum.size(); ++b) sum[b] += fine.bands[b][i];
        }
      if (n == 0) continue;
      const std::size_t i = std::size_t(row) * g.spec.cols + col;
      g.mask[i] = 1;
      for (std::size_t b = 0; b < sum.size(); ++b) g.bands[b][i] = float(sum[b] / n);
    }
  return g;
}

Eigen::Vector2d Similarity2d::Apply(const Eigen::Vector2d& p, const Eigen::Vector2d& pivot) const {
  const double c = std::cos(angle), s = std::sin(angle);
  const Eigen::Vector2d d = p - pivot;
  return pivot + translation + scale * Eigen::Vector2d(c * d.x() - s * d.y(), s * d.x() + c * d.y());
}

Eigen::Vector2d Similarity2d::Invert(const Eigen::Vector2d& p, const Eigen::Vector2d& pivot) const {
  const double c = std::cos(angle), s = std::sin(angle);
  const Eigen::Vector2d d = (p - pivot - translation) / scale;
  return pivot + Eigen::Vector2d(c * d.x() + s * d.y(), -s * d.x() + c * d.y());
}

MiMetric::MiMetric(const BandGrid& reference, const BandGrid& model, const std::vector<Binning>& ref_bins,
                   const std::vector<Binning>& model_bins, const Eigen::Vector2d& pivot, std::size_t max_samples)
    : ref_(reference), model_(model), ref_bins_(ref_bins), model_bins_(model_bins), pivot_(pivot) {
  const GridSpec& rs = ref_.spec;
  ref_positions_.resize(ref_.bands.size());
  double keep = 1;
  if (max_samples > 0) {
    const std::size_t cells = std::size_t(std::count(ref_.mask.begin(), ref_.mask.end(), 1));
    if (cells > max_samples) keep = double(max_samples) / double(cells);
  }
  for (int row = 0; row < rs.rows; ++row)
    for (int col = 0; col < rs.cols; ++col) {
      const std::size_t i = std::size_t(row) * rs.cols + col;
      if (!ref_.mask[i]) continue;
      if (keep < 1 && UnitFromBits(Hash(i, 0x5a3e)) >= keep) continue;
      // Jitter towards the neighbours that exist: +-0.5 cell when the 2 x 2 block is in the mask.
      const std::uint64_t h = Hash(i, 0x6d69);
      float jx = float(UnitFromBits(h) - 0.5), jy = float(UnitFromBits(Mix64(h)) - 0.5);
      const int c0 = jx < 0 ? col - 1 : col, r0 = jy < 0 ? row - 1 : row;
      const bool block = c0 >= 0 && r0 >= 0 && c0 + 1 < rs.cols && r0 + 1 < rs.rows &&
                         ref_.mask[std::size_t(r0) * rs.cols + c0] && ref_.mask[std::size_t(r0) * rs.cols + c0 + 1] &&
                         ref_.mask[std::size_t(r0 + 1) * rs.cols + c0] && ref_.mask[std::size_t(r0 + 1) * rs.cols + c0 + 1];
      if (!block) jx = jy = 0;
      const float u = float(col) + jx, v = float(row) + jy;
      ref_samples_.emplace_back(u, v);
      for (std::size_t b = 0; b < ref_.bands.size(); ++b) {
        const std::vector<float>& a = ref_.bands[b];
        double value = a[i];
        if (block) {
          const double fx = u - c0, fy = v - r0;
          const std::size_t k = std::size_t(r0) * rs.cols + c0;
          value = (1 - fx) * (1 - fy) * a[k] + fx * (1 - fy) * a[k + 1] + (1 - fx) * fy * a[k + rs.cols] + fx * fy * a[k + rs.cols + 1];
        }
        ref_positions_[b].push_back(float(ref_bins_[b].Position(value)));
      }
    }
}

double MiMetric::operator()(const Similarity2d& t, std::size_t* overlap) const {
  // Reference cell (col, row) -> model continuous cell coordinates, an affine map.
  const GridSpec& rs = ref_.spec;
  const GridSpec& ms = model_.spec;
  const Eigen::Vector2d u0 = ms.CellAt(t.Invert(rs.Centre(0, 0), pivot_));
  const Eigen::Vector2d du_col = ms.CellAt(t.Invert(rs.Centre(1, 0), pivot_)) - u0;
  const Eigen::Vector2d du_row = ms.CellAt(t.Invert(rs.Centre(0, 1), pivot_)) - u0;
  const std::size_t nb = ref_.bands.size();
  struct Local {
    std::vector<JointHistogram> h;
    std::size_t n = 0;
  };
  tbb::enumerable_thread_specific<Local> locals([&] {
    Local l;
    for (std::size_t b = 0; b < nb; ++b) l.h.emplace_back(ref_bins_[b].bins, model_bins_[b].bins);
    return l;
  });
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, ref_samples_.size(), 8192), [&](const tbb::blocked_range<std::size_t>& range) {
    Local& l = locals.local();
    for (std::size_t k = range.begin(); k < range.end(); ++k) {
      const Eigen::Vector2f& cell = ref_samples_[k];
      const Eigen::Vector2d u = u0 + double(cell.x()) * du_col + double(cell.y()) * du_row;
      const int c0 = int(std::floor(u.x())), r0 = int(std::floor(u.y()));
      if (c0 < 0 || r0 < 0 || c0 + 1 >= ms.cols || r0 + 1 >= ms.rows) continue;
      const std::size_t m00 = std::size_t(r0) * ms.cols + c0, m10 = m00 + 1, m01 = m00 + ms.cols, m11 = m01 + 1;
      if (!(model_.mask[m00] && model_.mask[m10] && model_.mask[m01] && model_.mask[m11])) continue;
      const double fx = u.x() - c0, fy = u.y() - r0;
      const double w00 = (1 - fx) * (1 - fy), w10 = fx * (1 - fy), w01 = (1 - fx) * fy, w11 = fx * fy;
      for (std::size_t b = 0; b < nb; ++b) {
        const std::vector<float>& m = model_.bands[b];
        const double v = w00 * m[m00] + w10 * m[m10] + w01 * m[m01] + w11 * m[m11];
        l.h[b].Add(ref_positions_[b][k], model_bins_[b].Position(v));
      }
      ++l.n;
    }
  });
  std::vector<JointHistogram> total;
  for (std::size_t b = 0; b < nb; ++b) total.emplace_back(ref_bins_[b].bins, model_bins_[b].bins);
  std::size_t n = 0;
  for (const Local& l : locals) {
    for (std::size_t b = 0; b < nb; ++b) total[b].Merge(l.h[b]);
    n += l.n;
  }
  if (overlap) *overlap = n;
  double mi = 0;
  for (const JointHistogram& h : total) mi += h.MutualInformation();
  return mi;
}

int PyramidLevels(double spacing, double max_offset, std::size_t cells, int min_cells) {
  int levels = 1;
  double s = spacing;
  double n = double(cells);
  while (levels < 6 && s * 2 <= max_offset / 8 && n / 4 >= min_cells) {
    s *= 2;
    n /= 4;
    ++levels;
  }
  return levels;
}

Eigen::VectorXd NelderMead(const std::function<double(const Eigen::VectorXd&)>& f, const Eigen::VectorXd& x0,
                           const Eigen::VectorXd& steps, int max_evaluations, double tolerance, int* evaluations) {
  const int n = int(x0.size());
  std::vector<Eigen::VectorXd> x(n + 1, x0);
  std::vector<double> fx(n + 1);
  int evals = 0;
  auto eval = [&](const Eigen::VectorXd& p) {
    ++evals;
    return f(p);
  };
  for (int i = 0; i < n; ++i) x[i + 1][i] += steps[i];
  for (int i = 0; i <= n; ++i) fx[i] = eval(x[i]);
  std::vector<int> order(n + 1);
  while (evals < max_evaluations) {
    std::iota(order.begin(), order.end(), 0);
    std::sort(order.begin(), order.end(), [&](int a, int b) { return fx[a] < fx[b]; });
    const int best = order[0], worst = order[n], second = order[n - 1];
    double size = 0;
    for (int i = 1; i <= n; ++i) size = std::max(size, (x[order[i]] - x[best]).cwiseQuotient(steps).cwiseAbs().maxCoeff());
    if (size < tolerance) break;
    Eigen::VectorXd centroid = Eigen::VectorXd::Zero(n);
    for (int i = 0; i < n; ++i) centroid += x[order[i]];
    centroid /= n;
    const Eigen::VectorXd xr = centroid + (centroid - x[worst]);
    const double fr = eval(xr);
    if (fr < fx[best]) {
      const Eigen::VectorXd xe = centroid + 2 * (centroid - x[worst]);
      const double fe = eval(xe);
      if (fe < fr) x[worst] = xe, fx[worst] = fe;
      else x[worst] = xr, fx[worst] = fr;
    } else if (fr < fx[second]) {
      x[worst] = xr, fx[worst] = fr;
    } else {
      const bool outside = fr < fx[worst];
      const Eigen::VectorXd xc = outside ? Eigen::VectorXd(centroid + 0.5 * (xr - centroid))
                                         : Eigen::VectorXd(centroid + 0.5 * (x[worst] - centroid));
      const double fc = eval(xc);
      if (fc < std::min(fr, fx[worst])) {
        x[worst] = xc, fx[worst] = fc;
      } else {
        for (int i = 1; i <= n; ++i) {
          x[order[i]] = x[best] + 0.5 * (x[order[i]] - x[best]);
          fx[order[i]] = eval(x[order[i]]);
        }
      }
    }
  }
  if (evaluations) *evaluations += evals;
  return x[int(std::min_element(fx.begin(), fx.end()) - fx.begin())];
}

AlignResult AlignMutualInformation(const AlignOptions& o, const std::vector<BandGrid>& ref_pyr,
                                   const std::vector<BandGrid>& model_pyr, const Eigen::Vector2d& pivot) {
  if (ref_pyr.empty() || ref_pyr.size() != model_pyr.size()) throw std::logic_error("AlignMutualInformation: pyramid sizes differ");
  const int nb = int(ref_pyr[0].bands.size());
  // Bins from each side's own level-0 values: an additive altitude shift moves the bins with the data.
  std::vector<Binning> ref_bins, model_bins;
  for (int b = 0; b < nb; ++b) {
    std::vector<float> rv, mv;
    for (std::size_t i = 0; i < ref_pyr[0].mask.size(); ++i)
      if (ref_pyr[0].mask[i]) rv.push_back(ref_pyr[0].bands[b][i]);
    for (std::size_t i = 0; i < model_pyr[0].mask.size(); ++i)
      if (model_pyr[0].mask[i]) mv.push_back(model_pyr[0].bands[b][i]);
    ref_bins.push_back(Binning::FromQuantiles(std::move(rv), o.bins));
    model_bins.push_back(Binning::FromQuantiles(std::move(mv), o.bins));
  }
  AlignResult result;
  const int top = int(ref_pyr.size()) - 1;
  result.coarsest_level = top;
  const double sp = ref_pyr[top].spec.spacing;
  result.coarse_spacing_m = sp;

  // Exhaustive integer-cell translation search on the coarsest level.
  auto t0 = std::chrono::steady_clock::now();
  const int reach = int(std::ceil(o.max_offset_m / sp));
  const int side = 2 * reach + 1;
  result.surface.assign(std::size_t(side) * side, 0.0f);
  result.surface_side = side;
  const MiMetric coarse(ref_pyr[top], model_pyr[top], ref_bins, model_bins, pivot);
  // The coarse metric over integer-cell translations about `at` (its rotation and scale kept).
  const auto search = [&](const Similarity2d& at, std::vector<float>* surface) {
    for (int iy = 0; iy < side; ++iy)
      for (int ix = 0; ix < side; ++ix) {
        Similarity2d t = at;
        t.translation = at.translation + Eigen::Vector2d((ix - reach) * sp, (reach - iy) * sp);
        std::size_t n = 0;
        const double mi = coarse(t, &n);
        (*surface)[std::size_t(iy) * side + ix] = float(n >= std::size_t(o.min_cells) ? mi : 0.0);
        ++result.evaluations;
      }
  };
  // The best value over the best at least 3 cells away from it.
  const auto ratio_of = [&](const std::vector<float>& surface) {
    const int best = int(std::max_element(surface.begin(), surface.end()) - surface.begin());
    const int bx = best % side, by = best / side;
    float away = 0;
    for (int iy = 0; iy < side; ++iy)
      for (int ix = 0; ix < side; ++ix)
        if (std::max(std::abs(ix - bx), std::abs(iy - by)) >= 3) away = std::max(away, surface[std::size_t(iy) * side + ix]);
    return away > 0 ? surface[std::size_t(best)] / away : std::numeric_limits<double>::infinity();
  };
  search(Similarity2d{}, &result.surface);
  // Peaks: local maxima of the surface, best first.
  std::vector<std::pair<float, int>> peaks;
  for (int iy = 0; iy < side; ++iy)
    for (int ix = 0; ix < side; ++ix) {
      const float v = result.surface[std::size_t(iy) * side + ix];
      if (!(v > 0)) continue;
      bool is_max = true;
      for (int dy = -1; dy <= 1 && is_max; ++dy)
        for (int dx = -1; dx <= 1; ++dx) {
          const int x = ix + dx, y = iy + dy;
          if ((dx || dy) && x >= 0 && y >= 0 && x < side && y < side && result.surface[std::size_t(y) * side + x] > v) {
            is_max = false;
            break;
          }
        }
      if (is_max) peaks.emplace_back(v, iy * side + ix);
    }
  std::sort(peaks.begin(), peaks.end(), [](const auto& a, const auto& b) { return a.first > b.first; });
  if (peaks.empty()) {
    result.search_seconds = Seconds(t0);
    return result;  // metric 0: no overlap anywhere in the search window
  }
  result.peak_ratio = ratio_of(result.surface);
  result.search_seconds = Seconds(t0);

  // Local optimisation, level by level, of each candidate; the best goes on to the finest level.
  t0 = std::chrono::steady_clock::now();
  const GridSpec& rs0 = ref_pyr[0].spec;
  const double radius = 0.5 * std::hypot(rs0.cols * rs0.spacing, rs0.rows * rs0.spacing);
  const double max_rot = o.max_rotation_deg * M_PI / 180;
  auto optimise = [&](const MiMetric& metric, Similarity2d start, int level, double* mi_out, std::size_t* overlap_out) {
    const double s = ref_pyr[level].spec.spacing;
    const int n = o.similarity ? 4 : 2;
    auto unpack = [&](const Eigen::VectorXd& x) {
      Similarity2d t = start;
      t.translation = start.translation + Eigen::Vector2d(x[0], x[1]) * s;
      if (o.similarity) {
        t.angle = start.angle + x[2] * s / radius;
        t.scale = start.scale + x[3] * s / radius;
      }
      return t;
    };
    auto cost = [&](const Eigen::VectorXd& x) {
      const Similarity2d t = unpack(x);
      if (std::abs(t.angle) > max_rot || std::abs(t.scale - 1) > o.max_scale_error || t.translation.norm() > 1.5 * o.max_offset_m)
        return 1e9;
      std::size_t overlap = 0;
      const double mi = metric(t, &overlap);
      return overlap >= std::size_t(o.min_cells) ? -mi : 0.0;
    };
    const Eigen::VectorXd x = NelderMead(cost, Eigen::VectorXd::Zero(n), Eigen::VectorXd::Constant(n, 0.75), 60 * n, o.tolerance_cells,
                                         &result.evaluations);
    const Similarity2d t = unpack(x);
    *mi_out = metric(t, overlap_out);
    return t;
  };
  struct Candidate {
    Similarity2d t;
    double mi = 0;
    std::size_t overlap = 0;
  };
  std::vector<Candidate> cands;
  for (int k = 0; k < std::min<int>(o.candidates, int(peaks.size())); ++k) {
    Candidate c;
    c.t.translation = {(peaks[k].second % side - reach) * sp, (reach - peaks[k].second / side) * sp};
    cands.push_back(c);
  }
  const int finest = std::min(o.finest_level, top);
  for (int level = top; level >= finest; --level) {
    if (level == finest && cands.size() > 1) {
      std::sort(cands.begin(), cands.end(), [](const Candidate& a, const Candidate& b) { return a.mi > b.mi; });
      cands.resize(1);
    }
    const MiMetric metric(ref_pyr[level], model_pyr[level], ref_bins, model_bins, pivot, o.max_samples);  // one for the candidates
    for (Candidate& c : cands) c.t = optimise(metric, c.t, level, &c.mi, &c.overlap);
  }
  result.transform = cands[0].t;
  result.metric = cands[0].mi;
  result.overlap_cells = cands[0].overlap;
  result.local_seconds = Seconds(t0);
  // A rotation or scale not yet found smears the translation-only surface; the same search at the
  // solution's rotation and scale says whether the answer itself is ambiguous.
  result.peak_ratio_at_solution = result.peak_ratio;
  if (result.peak_ratio < o.recheck_below_ratio && o.similarity) {
    t0 = std::chrono::steady_clock::now();
    std::vector<float> at(result.surface.size(), 0.0f);
    search(result.transform, &at);
    result.peak_ratio_at_solution = ratio_of(at);
    result.search_seconds += Seconds(t0);
  }
  return result;
}

}  // namespace wami
