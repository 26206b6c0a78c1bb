#include "wami/detect/track.h"

#include <fmt/format.h>

#include <Eigen/Eigenvalues>

#include <algorithm>
#include <cmath>
#include <iterator>
#include <limits>
#include <set>

#include "wami/core/error.h"
#include "wami/core/statistics.h"

namespace wami {
namespace {
constexpr std::size_t kKeptHits = 32;  // a track keeps this many latest detections whole; a confirmed one keeps the path of the rest
}  // namespace

void TrackOptions::Check() const {
  if (confirm_hits < 2 || confirm_hits > 50) throw InvalidOption(fmt::format("track: confirm_hits must be in [2, 50], got {}", confirm_hits));
  if (confirm_frames < confirm_hits || confirm_frames > 1000) throw InvalidOption(fmt::format("track: confirm_frames must be in [confirm_hits, 1000], got {}", confirm_frames));
  if (max_missed_frames < 0 || max_missed_frames > 50) throw InvalidOption(fmt::format("track: max_missed_frames must be in [0, 50], got {}", max_missed_frames));
  if (!(gate_per_step >= 0 && gate_per_step <= 1)) throw InvalidOption(fmt::format("track: gate_per_step must be in [0, 1], got {}", gate_per_step));
  if (!(score_weight_m >= 0 && score_weight_m <= 100)) throw InvalidOption(fmt::format("track: score_weight_m must be in [0, 100], got {}", score_weight_m));
  if (!(vehicle_gate_m > 0 && vehicle_gate_m <= 100)) throw InvalidOption(fmt::format("track: vehicle_gate_m must be in (0, 100], got {}", vehicle_gate_m));
  if (!(dismount_gate_m > 0 && dismount_gate_m <= 100)) throw InvalidOption(fmt::format("track: dismount_gate_m must be in (0, 100], got {}", dismount_gate_m));
  if (!(vehicle_max_speed_mps > 0 && vehicle_max_speed_mps <= 500)) throw InvalidOption(fmt::format("track: vehicle_max_speed_mps must be in (0, 500], got {}", vehicle_max_speed_mps));
  if (!(dismount_max_speed_mps > 0 && dismount_max_speed_mps <= vehicle_max_speed_mps))
    throw InvalidOption(fmt::format("track: dismount_max_speed_mps must be in (0, vehicle_max_speed_mps], got {}", dismount_max_speed_mps));
  if (!(min_speed_mps >= 0 && min_speed_mps < dismount_max_speed_mps)) throw InvalidOption(fmt::format("track: min_speed_mps must be in [0, dismount_max_speed_mps), got {}", min_speed_mps));
  if (!(min_travel_m >= 0 && min_travel_m <= 1000)) throw InvalidOption(fmt::format("track: min_travel_m must be in [0, 1000], got {}", min_travel_m));
  if (fit_hits < 2 || fit_hits > 1000) throw InvalidOption(fmt::format("track: fit_hits must be in [2, 1000], got {}", fit_hits));
  if (continue_hits < 2 || continue_hits > confirm_hits)
    throw InvalidOption(fmt::format("track: continue_hits must be in [2, confirm_hits], got {}", continue_hits));
  if (!(parallax_tolerance_m >= 0 && parallax_tolerance_m <= 100))
    throw InvalidOption(fmt::format("track: parallax_tolerance_m must be in [0, 100], got {}", parallax_tolerance_m));
  if (!(parallax_min_area_m2 >= 0 && parallax_min_area_m2 <= 1000))
    throw InvalidOption(fmt::format("track: parallax_min_area_m2 must be in [0, 1000], got {}", parallax_min_area_m2));
  if (!(parallax_min_height_m >= 0 && parallax_min_height_m < parallax_max_height_m && parallax_max_height_m <= 1e4))
    throw InvalidOption(fmt::format("track: parallax_min_height_m must be in [0, parallax_max_height_m), and that in (0, 1e4], got {} and {}",
                                    parallax_min_height_m, parallax_max_height_m));
  if (!(parallax_ground_m >= 0 && parallax_ground_m <= 1000))
    throw InvalidOption(fmt::format("track: parallax_ground_m must be in [0, 1000], got {}", parallax_ground_m));
  if (!(structure_tolerance_m >= 0 && structure_tolerance_m <= 100))
    throw InvalidOption(fmt::format("track: structure_tolerance_m must be in [0, 100], got {}", structure_tolerance_m));
  if (!(structure_radius_m > 0 && structure_radius_m <= 100))
    throw InvalidOption(fmt::format("track: structure_radius_m must be in (0, 100], got {}", structure_radius_m));
  if (structure_min_hits < 3 || structure_min_hits > 8)
    throw InvalidOption(fmt::format("track: structure_min_hits must be in [3, 8], got {}", structure_min_hits));
  if (structure_min_tracks < 2 || structure_min_tracks > 100)
    throw InvalidOption(fmt::format("track: structure_min_tracks must be in [2, 100], got {}", structure_min_tracks));
  if (!(structure_height_gap_m >= 0 && structure_height_gap_m <= 1e4))
    throw InvalidOption(fmt::format("track: structure_height_gap_m must be in [0, 1e4], got {}", structure_height_gap_m));
  if (!(weak_factor > 0 && weak_factor <= 1)) throw InvalidOption(fmt::format("track: weak_factor must be in (0, 1], got {}", weak_factor));
  if (!(guided_snr >= 0 && guided_snr < 1000)) throw InvalidOption(fmt::format("track: guided_snr must be in [0, 1000), got {}", guided_snr));
  if (!(guided_radius_m > 0 && guided_radius_m <= 100)) throw InvalidOption(fmt::format("track: guided_radius_m must be in (0, 100], got {}", guided_radius_m));
  if (guided_max_run < 1 || guided_max_run > 1000) throw InvalidOption(fmt::format("track: guided_max_run must be in [1, 1000], got {}", guided_max_run));
  if (!(end_standing_mps >= 0 && end_standing_mps <= 100))
    throw InvalidOption(fmt::format("track: end_standing_mps must be in [0, 100], got {}", end_standing_mps));
  if (!(reacquire_s >= 0 && reacquire_s <= 3600)) throw InvalidOption(fmt::format("track: reacquire_s must be in [0, 3600], got {}", reacquire_s));
  if (!(faint_min_speed_mps >= 0 && faint_min_speed_mps <= 100))
    throw InvalidOption(fmt::format("track: faint_min_speed_mps must be in [0, 100], got {}", faint_min_speed_mps));
  if (weak_confirm_hits != 0 && (weak_confirm_hits < confirm_hits || weak_confirm_hits > int(kKeptHits)))
    throw InvalidOption(fmt::format("track: weak_confirm_hits must be 0 or in [confirm_hits, {}], got {}", kKeptHits, weak_confirm_hits));
  if (end_confirm_hits < 2 || end_confirm_hits > confirm_hits)
    throw InvalidOption(fmt::format("track: end_confirm_hits must be in [2, confirm_hits], got {}", end_confirm_hits));
  if (!(end_min_speed_mps >= 0 && end_min_speed_mps <= 500))
    throw InvalidOption(fmt::format("track: end_min_speed_mps must be in [0, 500], got {}", end_min_speed_mps));
  if (!(weak_min_speed_mps >= 0 && weak_min_speed_mps <= 500))
    throw InvalidOption(fmt::format("track: weak_min_speed_mps must be in [0, 500], got {}", weak_min_speed_mps));
  if (!(fast_slack_mps >= 0 && fast_slack_mps <= 500)) throw InvalidOption(fmt::format("track: fast_slack_mps must be in [0, 500], got {}", fast_slack_mps));
  if (recent_hits != 0 && (recent_hits < 2 || recent_hits > 8)) throw InvalidOption(fmt::format("track: recent_hits must be 0 or in [2, 8], got {}", recent_hits));
  if (!(max_frame_interval_s > 0 && max_frame_interval_s <= 3600))
    throw InvalidOption(fmt::format("track: max_frame_interval_s must be in (0, 3600], got {}", max_frame_interval_s));
}

namespace {

constexpr int kMotionHits = 8;  // latest positions the moving test fits
// A continuation's first detection may come this many frames more than max_missed_frames after the
// continued track's last: a car hidden by a building comes out partly visible, and its first, lagging
// blob starts a hypothesis that overshoots the next frame, so the track that holds on starts a frame
// later (one such car of the 60 s demo segment, hidden 3 frames).
constexpr int kContinueExtraFrames = 3;
constexpr double kTurnPenaltyM = 1000;  // Predecessor: a turn ranks after every straight continuation
constexpr std::size_t kReacquireFitHits = 12;  // Continued, a track lost longer: its line through this many latest positions
constexpr double kReacquireSlack = 0.1;         // ... and its start within 2 gates plus this fraction of the way lost
constexpr double kMaxAccelMps2 = 3;     // Continued: a car pulling away gains at most about this each second
constexpr double kMaxPullAwayS = 10;    // SinceDeparture: a car leaving a stop is moving at its track's speed within this
constexpr double kMaxChordTurn = 30 * M_PI / 180;  // gaps of 2+ frames are filled along a chord within this of the track's way

// Two tracks' speeds (m/s) of one mover: within half the faster, plus what it may have gained (m/s).
bool SimilarSpeeds(double a, double b, double gained) { return std::abs(a - b) <= 0.5 * std::max({a, b, 1.0}) + gained; }

// Least-squares straight line p(t) = a + b (t - t0); b is the velocity.
struct LineFit {
  Eigen::Vector2d a = Eigen::Vector2d::Zero(), b = Eigen::Vector2d::Zero();
  double t0 = 0;
};

// Over `count` samples: time(i) in seconds, point(i) the ground position.
template <class Time, class Point>
LineFit FitLine(std::size_t count, Time time, Point point) {
  LineFit f;
  for (std::size_t i = 0; i < count; ++i) f.t0 += time(i) / double(count), f.a += point(i) / double(count);
  double stt = 0;
  Eigen::Vector2d stp = Eigen::Vector2d::Zero();
  for (std::size_t i = 0; i < count; ++i) {
    const double dt = time(i) - f.t0;
    stt += dt * dt, stp += dt * (point(i) - f.a);
  }
  if (stt > 1e-12) f.b = stp / stt;
  return f;
}

// Through the last n hits.
template <class Hits>
LineFit FitLine(const Hits& hits, std::size_t n) {
  const std::size_t first = hits.size() > n ? hits.size() - n : 0;
  return FitLine(
      hits.size() - first, [&](std::size_t i) { return hits[first + i].time_s; },
      [&](std::size_t i) -> Eigen::Vector2d { return hits[first + i].det.world.template head<2>(); });
}

// Theil-Sen velocity of hits[i] for i in `idx`: per axis the median of the pairwise slopes (the mean
// of the middle two for an even count). Zero when no two of them differ in time.
// `where(i)`: the point of hit i tracked (its centroid unless given).
template <class Hits, class Where>
Eigen::Vector2d TheilSen(const Hits& hits, const std::vector<std::size_t>& idx, Where where) {
  std::vector<double> sx, sy;
  for (std::size_t a = 0; a < idx.size(); ++a)
    for (std::size_t b = 0; b < idx.size(); ++b) {
      const double dt = hits[idx[b]].time_s - hits[idx[a]].time_s;
      if (dt <= 0) continue;
      const Eigen::Vector2d d = (where(idx[b]) - where(idx[a])) / dt;
      sx.push_back(d.x()), sy.push_back(d.y());
    }
  if (sx.empty()) return Eigen::Vector2d::Zero();
  auto median = [](std::vector<double>& v) {
    std::sort(v.begin(), v.end());
    return v.size() % 2 ? v[v.size() / 2] : 0.5 * (v[v.size() / 2 - 1] + v[v.size() / 2]);
  };
  return {median(sx), median(sy)};
}
template <class Hits>
Eigen::Vector2d TheilSen(const Hits& hits, const std::vector<std::size_t>& idx) {
  return TheilSen(hits, idx, [&](std::size_t i) -> Eigen::Vector2d { return hits[i].det.world.template head<2>(); });
}

// The hits from `first` to the end, as indices.
std::vector<std::size_t> Latest(std::size_t first, std::size_t end) {
  std::vector<std::size_t> idx;
  for (std::size_t i = first; i < end; ++i) idx.push_back(i);
  return idx;
}

// A detection appended to a track's path (mean_score holds the sum of the scores until ConfirmedTracks).
void AppendToPath(Track* path, const Detection& det, double time_s) {
  path->frames.push_back(det.frame), path->points.push_back(det.world), path->eyes.push_back(det.eye), path->times_s.push_back(time_s);
  path->mean_score += det.score;
}

}  // namespace

MoverTracker::MoverTracker(const TrackOptions& options, const ClassThresholds& thresholds) : options_(options), thresholds_(thresholds) {
  options_.Check();
}

Eigen::Vector2d MoverTracker::Predict(const State& s, double time_s, Eigen::Vector2d* velocity) const {
  if (s.hits.size() < 2) {
    if (velocity) velocity->setZero();
    return s.hits.back().det.world.head<2>();
  }
  const LineFit f = FitLine(s.hits, std::size_t(options_.fit_hits));
  if (velocity) *velocity = f.b;
  return f.a + f.b * (time_s - f.t0);
}

std::string MoverTracker::ClassOf(const State& s) const {
  Eigen::Vector2d v;
  Predict(s, s.hits.back().time_s, &v);
  if (v.norm() > options_.dismount_max_speed_mps) return "vehicle";
  int vehicles = 0;
  for (const Hit& h : s.hits) vehicles += h.det.cls == "vehicle";
  return 2 * vehicles >= int(s.hits.size()) ? "vehicle" : "dismount";
}

bool MoverTracker::Moving(const State& s) const {
  // Over a longer window than the prediction's: a blob that jitters in place must not pass for motion.
  const std::size_t n = std::min(s.hits.size(), std::size_t(std::max(options_.fit_hits, kMotionHits)));
  const std::size_t first = s.hits.size() - n;
  const LineFit f = FitLine(s.hits, n);
  const double span = s.hits.back().time_s - s.hits[first].time_s;
  std::vector<double> lengths;
  double residual2 = 0;
  for (std::size_t i = first; i < s.hits.size(); ++i) {
    lengths.push_back(s.hits[i].det.length_m);
    residual2 += (s.hits[i].det.world.head<2>() - f.a - f.b * (s.hits[i].time_s - f.t0)).squaredNorm() / double(n);
  }
  std::nth_element(lengths.begin(), lengths.begin() + lengths.size() / 2, lengths.end());
  // A big blob's centroid wanders more with its shape, so it must travel further: half its length.
  const double travel = std::max(options_.min_travel_m, 0.5 * lengths[lengths.size() / 2]);
  // Motion is a straight line: a track that jumped onto another blob is not moving, it is confused.
  const double gate = Gate(s);
  // The speed from the median of the pairwise slopes per axis (Theil-Sen), not the least-squares line:
  // a change that stands still and jumps once onto a neighbouring blob (a parked car's shadow and body)
  // near the window's end does not move.
  std::vector<std::size_t> along = Latest(first, s.hits.size());
  if (along.size() < 2 || s.hits.back().time_s <= s.hits[first].time_s) return false;
  const Eigen::Vector2d b = TheilSen(s.hits, along);
  if (options_.reject_spots && n >= 5 && Spots(s, b, along, residual2)) return false;
  const auto at_occluder = [&] {  // most of the window's blobs touch an occluding edge
    int k = 0;
    for (std::size_t i : along) k += s.hits[i].det.at_occluder;
    return 2 * k > int(along.size());
  };
  if (options_.reject_uncovering && n >= 5 && b.norm() < 2 * options_.min_speed_mps && ClassOf(s) == "vehicle" && at_occluder()) {
    // A standing car coming out from behind a building as the camera moves grows from its hidden end:
    // its centroid creeps (the occluding edge sweeps the ground at under 1 m/s), its far end stays. A
    // mover's far end moves with it. Only at an occluding edge: on open ground the same growth is a car
    // pulling away from where the texture model holds it parked.
    const Eigen::Vector2d dir = b.normalized();
    const Eigen::Vector2d back = TheilSen(s.hits, along, [&](std::size_t i) -> Eigen::Vector2d {
      return s.hits[i].det.world.head<2>() - 0.5 * s.hits[i].det.length_m * dir;
    });
    if (back.dot(dir) < options_.min_speed_mps) return false;
  }
  return b.norm() >= options_.min_speed_mps && b.norm() * span >= travel && residual2 <= gate * gate && !Parallax(s, first);
}

bool MoverTracker::Spots(const State& s, const Eigen::Vector2d& velocity, std::vector<std::size_t> along, double line_residual2) const {
  // A blob that stands, jumps onto a neighbouring one (the next parked car, a car's shadow) and stands
  // again, or flickers between the two, sits at a few spots whatever the order of its frames; a blob
  // merged with its neighbour's for a frame sits between them. So: the positions, ordered along the
  // way, split into at most three runs of least scatter; standing if that explains them far better
  // than the mover's line does and no run moves on its own (after a pull-away from a stop, the later
  // positions advance; every run of a mover does).
  const auto at = [&](std::size_t i) -> Eigen::Vector2d { return s.hits[i].det.world.head<2>(); };
  const Eigen::Vector2d dir = velocity.norm() > 0 ? Eigen::Vector2d(velocity.normalized()) : Eigen::Vector2d::UnitX();
  std::sort(along.begin(), along.end(), [&](std::size_t x, std::size_t y) { return dir.dot(at(x)) < dir.dot(at(y)); });
  const auto scatter = [&](std::size_t lo, std::size_t hi) {
    Eigen::Vector2d mean = Eigen::Vector2d::Zero();
    for (std::size_t j = lo; j < hi; ++j) mean += at(along[j]) / double(hi - lo);
    double ss = 0;
    for (std::size_t j = lo; j < hi; ++j) ss += (at(along[j]) - mean).squaredNorm();
    return ss;
  };
  const std::size_t n = along.size();
  double best = INFINITY;
  std::size_t split1 = 0, split2 = 0;
  for (std::size_t k1 = 1; k1 < n; ++k1)
    for (std::size_t k2 = k1 + 1; k2 <= n; ++k2) {  // k2 == n: two runs
      const double ss = (scatter(0, k1) + scatter(k1, k2) + (k2 < n ? scatter(k2, n) : 0)) / double(n);
      if (ss < best) best = ss, split1 = k1, split2 = k2;
    }
  // A run stands below twice min_speed_mps: the centroid of a small blob on a parked car jitters by
  // 0.5 m from one frame to the next (0.6-0.9 m/s over a run of two or three), where a mover pulling
  // away is past 1 m/s a frame or two after it leaves.
  const auto still = [&](std::size_t lo, std::size_t hi) {
    return TheilSen(s.hits, std::vector<std::size_t>(along.begin() + std::ptrdiff_t(lo), along.begin() + std::ptrdiff_t(hi))).norm() <
           2 * options_.min_speed_mps;
  };
  return line_residual2 > 2 * best && still(0, split1) && still(split1, split2) && still(split2, n);
}

bool MoverTracker::EndsPullingAway(const State& s) const {
  // On the stream's last frame a stopped mover that has just moved off has no later frame on which its
  // window of positions would pass the moving test again (seed 7's mover 14, 0.6-2.6 m/s on the last
  // three frames): its latest recent_hits positions advancing at end_standing_mps or more are enough.
  if (!ending_ || options_.end_standing_mps <= 0 || options_.recent_hits == 0 || int(s.hits.size()) <= options_.recent_hits) return false;
  return RecentSpeed(s) >= options_.end_standing_mps;
}

double MoverTracker::RecentSpeed(const State& s) const {
  const std::size_t k = std::min<std::size_t>(s.hits.size(), std::size_t(options_.recent_hits));
  return TheilSen(s.hits, Latest(s.hits.size() - k, s.hits.size())).norm();
}

bool MoverTracker::RecentlyMoving(const State& s) const {
  return options_.recent_hits == 0 || RecentSpeed(s) >= options_.min_speed_mps;
}

bool MoverTracker::Clipped(const State& s) const {
  // A blob cut by the image border moves with the border as the camera moves (the change beyond it is
  // out of sight), so a track of such blobs alone is not yet a mover; one that enters the frame is
  // confirmed once a blob clears the border, and then reports its earlier positions too.
  if (!options_.border_confirm) return false;
  const std::size_t n = std::min<std::size_t>(s.hits.size(), std::size_t(options_.confirm_hits));
  for (std::size_t i = s.hits.size() - n; i < s.hits.size(); ++i)
    if (!s.hits[i].det.clipped) return false;
  return true;
}

bool MoverTracker::Parallax(const State& s, std::size_t first) const {
  // A point above the model that the model does not hold (a stack's top) is seen where its ray meets the
  // surface behind it, and that spot slides over the ground as the camera moves, like a mover. Its rays
  // all pass through it; a mover's pass through one point only when it moves along the camera's motion.
  // Alone, only tracks of large blobs: within a few frames a walker along the camera's motion fits a
  // static point as well, and walking speed is what a 10-150 m structure's parallax gives at 1-2 Hz; a
  // walker's blob with its shadow reaches 2-3 m^2.
  bool large = false;
  if (options_.parallax_tolerance_m > 0 && s.hits.size() - first >= 3) {
    std::vector<double> areas;
    for (std::size_t i = first; i < s.hits.size(); ++i) areas.push_back(s.hits[i].det.area_m2);
    large = Median(std::move(areas)) >= options_.parallax_min_area_m2;
  }
  // Near a structure (a stack's bands: many features at different heights on one vertical line, each
  // sliding as the camera moves), tracks of any blobs: a mover along the camera's motion fits a static
  // point too, but a second mover (or the same one later) lands on the same vertical line only at the
  // same height, the speed ratio fixing it, so a structure is not made of movers.
  const bool structures = options_.structure_tolerance_m > 0 &&
                          std::any_of(clusters_.begin(), clusters_.end(), [&](const Cluster& k) { return k.IsStructure(options_.structure_min_tracks); });
  // A model surface standing where there is none (a roof edge the reconstruction fattened over the street)
  // shows what lies below it, and a static feature there slides over the surface as the camera moves. Its
  // rays meet at the ground, well below the surface they hit. A mover's meet there only by chance: on
  // the ground it cannot stand parallax_min_height_m above it, and a walker against the camera's motion
  // fits a point 40-100 m below the ground (at 2-3 km and 70 m/s).
  const double ground = ElevatedGround(s, first);
  if (!large && !structures && !std::isfinite(ground)) return false;
  const StaticPoint p = FitStaticPoint(s, first);  // one fit for the three tests
  if (std::isfinite(ground) && p.ok && p.rms <= options_.structure_tolerance_m &&
      std::abs(p.point.z() - ground) <= options_.parallax_ground_m)
    return true;
  if (large && p.ok && p.rms <= options_.parallax_tolerance_m && p.height >= options_.parallax_min_height_m &&
      p.height <= options_.parallax_max_height_m)
    return true;
  if (!structures || !StructureCandidate(p)) return false;
  for (const Cluster& cl : clusters_)
    if (cl.IsStructure(options_.structure_min_tracks) && (p.point.head<2>() - cl.at).norm() <= options_.structure_radius_m) return true;
  return false;
}

double MoverTracker::ElevatedGround(const State& s, std::size_t first) const {
  const double none = std::numeric_limits<double>::quiet_NaN();
  if (options_.parallax_ground_m <= 0 || options_.structure_tolerance_m <= 0 || s.hits.size() - first < 3) return none;
  std::vector<double> above, ground;
  for (std::size_t i = first; i < s.hits.size(); ++i) {
    const Detection& d = s.hits[i].det;
    if (!std::isfinite(d.ground_z)) return none;
    above.push_back(d.world.z() - d.ground_z), ground.push_back(d.ground_z);
  }
  return Median(std::move(above)) >= options_.parallax_min_height_m ? Median(std::move(ground)) : none;
}

MoverTracker::StaticPoint MoverTracker::FitStaticPoint(const State& s, std::size_t first) const {
  StaticPoint out;
  if (s.hits.size() - first < 3) return out;
  Eigen::Matrix3d a = Eigen::Matrix3d::Zero();
  Eigen::Vector3d rhs = Eigen::Vector3d::Zero();
  std::vector<Eigen::Matrix3d> across;  // projects onto the plane across each ray
  std::vector<double> ground_z;
  for (std::size_t i = first; i < s.hits.size(); ++i) {
    const Detection& d = s.hits[i].det;
    if (!d.eye.allFinite()) return out;
    const Eigen::Vector3d dir = (d.world - d.eye).normalized();
    const Eigen::Matrix3d m = Eigen::Matrix3d::Identity() - dir * dir.transpose();
    a += m, rhs += m * d.eye;
    across.push_back(m), ground_z.push_back(d.world.z());
  }
  // The point nearest all the rays (least squares); nearly parallel rays leave it undetermined.
  const Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> eig(a);
  if (eig.eigenvalues()(0) < 1e-9 * eig.eigenvalues()(2)) return out;
  const Eigen::Vector3d p = a.ldlt().solve(rhs);
  double sum2 = 0;
  for (std::size_t i = first; i < s.hits.size(); ++i) {
    const Detection& d = s.hits[i].det;
    if ((p - d.eye).dot(d.world - d.eye) <= 0) return out;  // behind the camera
    sum2 += (across[i - first] * (p - d.eye)).squaredNorm();
  }
  out.ok = true, out.point = p;
  out.height = p.z() - Median(std::move(ground_z));
  out.rms = std::sqrt(sum2 / double(across.size()));
  return out;
}

bool MoverTracker::StructureCandidate(const StaticPoint& p) const {
  return options_.structure_tolerance_m > 0 && p.ok && p.rms <= options_.structure_tolerance_m &&
         p.height >= options_.parallax_min_height_m && p.height <= options_.parallax_max_height_m;
}

void MoverTracker::AddKnownStructure(const UnmodelledStructure& u) {
  Cluster cl;
  cl.at = u.at;
  cl.known_features = std::max(1, u.features);
  cl.known_min_height_m = u.min_height_m, cl.known_max_height_m = u.max_height_m;
  clusters_.insert(clusters_.begin() + std::ptrdiff_t(std::count_if(clusters_.begin(), clusters_.end(),
                                                                    [](const Cluster& k) { return k.known_features > 0; })),
                   std::move(cl));
}

std::vector<UnmodelledStructure> MoverTracker::Structures() const {
  std::vector<UnmodelledStructure> out;
  for (const Cluster& cl : clusters_) {
    if (!cl.IsStructure(options_.structure_min_tracks)) continue;
    UnmodelledStructure u;
    u.features = cl.known_features + int(cl.features.size());
    if (cl.known_features > 0) {
      u.at = cl.at;  // where the earlier run found it; this run's features add to its count and heights
      u.min_height_m = cl.known_min_height_m, u.max_height_m = cl.known_max_height_m;
    } else {
      u.min_height_m = u.max_height_m = cl.features.front().fit.height;
      for (const Candidate& c : cl.features) u.at += c.fit.point.head<2>() / double(cl.features.size());
    }
    for (const Candidate& c : cl.features)
      u.min_height_m = std::min(u.min_height_m, c.fit.height), u.max_height_m = std::max(u.max_height_m, c.fit.height);
    out.push_back(u);
  }
  return out;
}

void MoverTracker::LearnStructures(double time_s) {
  if (options_.structure_tolerance_m <= 0) return;
  const auto disjoint = [](const std::vector<std::int64_t>& x, const std::vector<std::int64_t>& y) {
    std::vector<std::int64_t> shared;
    std::set_intersection(x.begin(), x.end(), y.begin(), y.end(), std::back_inserter(shared));
    return shared.empty();
  };
  // A feature joins a cluster unless it is (a hypothesis of) one already in it; a cluster keeps its
  // latest 64 (a stack in view for hours shows thousands of band tracks).
  const auto join = [&](Cluster* cl, const Candidate& c) {
    for (const Candidate& m : cl->features)
      if (m.track == c.track || !disjoint(m.uids, c.uids)) return;
    cl->features.push_back(c);
    if (cl->features.size() > 64) cl->features.erase(cl->features.begin());
  };
  for (const State& s : live_) {
    if (s.missed != 0 || s.weak_born || s.hits.back().time_s != time_s || int(s.hits.size()) < options_.structure_min_hits) continue;
    const std::size_t first = s.hits.size() - std::min<std::size_t>(s.hits.size(), 8);
    Candidate c;
    c.track = s.id, c.time_s = time_s, c.fit = FitStaticPoint(s, first);
    if (!StructureCandidate(c.fit)) continue;
    for (std::size_t i = first; i < s.hits.size(); ++i) c.uids.push_back(s.hits[i].uid);
    std::sort(c.uids.begin(), c.uids.end());
    for (const Candidate& other : candidates_) {
      // Seen together: a structure's features are in view at once, where two movers that pass one spot
      // at different times (and speeds) would pair by chance over a long run.
      if (other.track == c.track || time_s - other.time_s > options_.max_frame_interval_s) continue;
      if ((c.fit.point.head<2>() - other.fit.point.head<2>()).norm() > options_.structure_radius_m ||
          std::abs(c.fit.height - other.fit.height) < options_.structure_height_gap_m || !disjoint(c.uids, other.uids))
        continue;
      // Two features on one vertical line; the cluster they belong to (or a new one) holds both.
      const Eigen::Vector2d mid = 0.5 * (c.fit.point.head<2>() + other.fit.point.head<2>());
      auto cl = std::find_if(clusters_.begin(), clusters_.end(),
                             [&](const Cluster& k) { return (k.at - mid).norm() <= options_.structure_radius_m; });
      if (cl == clusters_.end()) {
        // At most 256: the oldest that is not (yet) a structure makes room (chance pairs of movers pile up
        // over a long run; a structure found stays).
        if (clusters_.size() >= 256) {
          const auto pair_only = std::find_if(clusters_.begin(), clusters_.end(),
                                              [&](const Cluster& k) { return !k.IsStructure(options_.structure_min_tracks); });
          clusters_.erase(pair_only != clusters_.end() ? pair_only : clusters_.begin());
        }
        clusters_.push_back({mid, {}});
        cl = clusters_.end() - 1;
      }
      join(&*cl, c), join(&*cl, other);
    }
    std::erase_if(candidates_, [&](const Candidate& o) { return o.track == c.track; });
    candidates_.push_back(std::move(c));
    if (candidates_.size() > 512) candidates_.erase(candidates_.begin());
  }
}

std::vector<Detection> MoverTracker::Push(std::int64_t frame_id, double time_s, std::vector<Detection> detections) {
  std::vector<Detection> reported;
  if (!options_.enabled) {
    std::erase_if(detections, [](const Detection& d) { return d.weak; });
    return detections;
  }
  const std::int64_t push = pushes_++;
  // Candidate pairs: tracks with a velocity first (tight gate about the prediction), nearest first;
  // then single detections, whose gate is how far the fastest mover of their class gets.
  struct Pair {
    int rank;  // 0: a track with a velocity, 1: a stopped confirmed one, 2: a single detection, 3: a weak-born track
    double dist;  // from the prediction (m), a confirmed track's less its score_weight_m term
    std::size_t track, det;
  };
  std::vector<Pair> pairs;
  for (std::size_t i = 0; i < live_.size(); ++i) {
    const State& s = live_[i];
    Eigen::Vector2d v;
    const Eigen::Vector2d p = Predict(s, time_s, &v);
    const double dt = time_s - s.hits.back().time_s;
    const bool single = s.hits.size() == 1;
    // A confirmed track that stands (a mover stopped at a light) gives way to the others: a mover
    // passing over its blob keeps its line.
    const bool stopped = options_.stopped_yield && s.confirmed && int(s.hits.size()) >= options_.confirm_hits && !Moving(s);
    const double gate = PairingGate(s, v, dt);
    // Weak for this track: below its class's threshold (a dismount's blob that a lower dismount threshold
    // let through does not confirm a car's track) or, thresholds unknown, below the blob's own.
    const double threshold = thresholds_.For(ClassOf(s));
    for (std::size_t j = 0; j < detections.size(); ++j) {
      if (detections[j].for_track >= 0) {  // a guided detection: its own confirmed track's alone, whatever its score
        if (detections[j].for_track != s.id || !s.confirmed) continue;
      } else {
        const bool weak = detections[j].faint || (threshold > 0 ? detections[j].score < threshold : detections[j].weak);
        if (weak && !s.confirmed && !s.weak_born) continue;  // a weak blob only extends a confirmed track
        if (detections[j].faint) {  // its score is an SNR; a standing car's faint change stands
          if (s.confirmed && v.norm() < options_.faint_min_speed_mps) continue;
        } else if (weak && detections[j].score < options_.weak_factor * threshold) {
          continue;
        }
      }
      const double d = (detections[j].world.head<2>() - p).norm();
      if (d > gate) continue;
      // A confirmed track's mover is the likelier the stronger the blob: a car braking to a stop falls behind its
      // prediction, where its blob may split into a strong part and a faint one ahead (seed 7's mover 15).
      const double cost = s.confirmed && threshold > 0 && options_.score_weight_m > 0
                              ? d - options_.score_weight_m * std::log(std::max(detections[j].score, 1e-3) / threshold)
                              : d;
      pairs.push_back({single ? 2 : stopped ? 1 : (s.weak_born && !s.confirmed) ? 3 : 0, cost, i, j});
    }
  }
  std::sort(pairs.begin(), pairs.end(), [](const Pair& a, const Pair& b) { return a.rank != b.rank ? a.rank < b.rank : a.dist < b.dist; });
  std::vector<char> det_taken(detections.size(), 0), track_taken(live_.size(), 0), weak_track_took(detections.size(), 0);
  std::vector<State> spawned;
  for (const Pair& p : pairs) {
    if (det_taken[p.det] || track_taken[p.track]) continue;
    if (p.rank != 2) {
      // An established track takes the detection; weak-born hypotheses may share one (their confirmation decides).
      track_taken[p.track] = 1;
      (p.rank == 3 ? weak_track_took : det_taken)[p.det] = 1;
      live_[p.track].hits.push_back({detections[p.det], time_s, next_uid_ + std::int64_t(p.det), push});
      live_[p.track].missed = 0;
    } else {
      // A single detection is a hypothesis for every unclaimed detection in its gate: each pair starts a
      // two-detection track, and the straight line decides later which (if any) was the mover.
      State s = live_[p.track];
      s.id = next_id_++;
      s.hits.push_back({detections[p.det], time_s, next_uid_ + std::int64_t(p.det), push});
      s.missed = 0;
      spawned.push_back(std::move(s));
    }
  }
  // Every detection no established track took also starts a track of its own (a weak one a weak-born
  // track, unless a weak-born track took it).
  for (std::size_t j = 0; j < detections.size(); ++j)
    if (!det_taken[j] && (!detections[j].weak || (options_.weak_confirm_hits > 0 && !weak_track_took[j] && detections[j].for_track < 0))) {
      State s;
      s.id = next_id_++;
      s.weak_born = detections[j].weak;
      s.hits.push_back({detections[j], time_s, next_uid_ + std::int64_t(j), push});
      spawned.push_back(std::move(s));
    }
  {
    std::vector<Hit> frame;
    for (std::size_t j = 0; j < detections.size(); ++j) frame.push_back({detections[j], time_s, next_uid_ + std::int64_t(j), push});
    recent_.push_back(std::move(frame));
    recent_frames_.emplace_back(frame_id, time_s);
    // As far back as a confirmation reports (MaxReportDelayFrames).
    if (int(recent_.size()) > MaxReportDelayFrames(options_)) recent_.erase(recent_.begin()), recent_frames_.erase(recent_frames_.begin());
  }
  next_uid_ += std::int64_t(detections.size());
  for (std::size_t i = 0; i < live_.size(); ++i)
    if (!track_taken[i]) ++live_[i].missed;
  for (State& s : spawned) live_.push_back(std::move(s));
  LearnStructures(time_s);

  // Confirmation; a confirmed track's detections are its own, so hypotheses sharing any of them end.
  std::set<std::int64_t> claimed;
  std::vector<std::size_t> order(live_.size());
  for (std::size_t i = 0; i < order.size(); ++i) order[i] = i;
  // Longest tracks first: they win the detections they share with shorter hypotheses.
  std::stable_sort(order.begin(), order.end(), [&](std::size_t a, std::size_t b) {
    if (live_[a].confirmed != live_[b].confirmed) return live_[a].confirmed;
    if (live_[a].weak_born != live_[b].weak_born) return !live_[a].weak_born;
    return live_[a].hits.size() > live_[b].hits.size();
  });
  std::vector<char> drop(live_.size(), 0);
  for (std::size_t i : order) {
    State& s = live_[i];
    const bool shares = std::any_of(s.hits.begin(), s.hits.end(), [&](const Hit& h) { return claimed.count(h.uid) > 0; });
    if (shares && !s.confirmed) {
      drop[i] = 1;
      continue;
    }
    const bool updated = s.missed == 0 && s.hits.back().time_s == time_s;
    // A fast track may have missed one of its confirming frames: a chance line through clutter at that
    // speed is rare, and fast cars lose blobs (merged with a neighbour's, under a tree's edge).
    int slack = 0;  // only a track that may be confirmed now needs it
    if (!s.confirmed && updated && options_.fast_slack_mps > 0 && int(s.hits.size()) >= options_.confirm_hits) {
      Eigen::Vector2d v;
      Predict(s, s.hits.back().time_s, &v);
      slack = v.norm() >= options_.fast_slack_mps;
    }
    // On the stream's last frame a fast track one detection short has no later frame to complete its run
    // (a car that came into view, or out from behind a building, in the last seconds).
    int need = options_.confirm_hits;
    if (ending_ && !s.weak_born && int(s.hits.size()) >= options_.end_confirm_hits &&
        FitLine(s.hits, std::size_t(options_.end_confirm_hits)).b.norm() >= options_.end_min_speed_mps)
      need = options_.end_confirm_hits;
    const bool dense = s.weak_born ? LongWeakRun(s, push)
                                   : int(s.hits.size()) >= need &&
                                         push - s.hits[s.hits.size() - std::size_t(need)].push < options_.confirm_frames + slack;
    std::pair<std::ptrdiff_t, std::ptrdiff_t> continued{-1, -1};
    if (!s.confirmed && !s.weak_born && updated && !dense && int(s.hits.size()) >= options_.continue_hits &&
        push - s.hits[s.hits.size() - std::size_t(options_.continue_hits)].push < options_.continue_hits)
      continued = Continued(s);
    const bool continues = continued.first >= 0 || continued.second >= 0;
    if (!s.confirmed && updated && (dense || continues) && Moving(s) && !Clipped(s)) {
      s.confirmed = true;
      const State* continued_from = nullptr;  // stays in live_ or ended_confirmed_ until this Push ends
      if (continues) {
        // One track for the mover: the one it continues hands over its id and path.
        State& before = continued.first >= 0 ? live_[std::size_t(continued.first)] : ended_confirmed_[std::size_t(continued.second)];
        continued_from = &before;
        s.id = before.id;
        s.past = before.past;
        for (const Hit& h : before.hits) AppendToPath(&s.past, h.det, h.time_s), claimed.insert(h.uid);
        before.handed_over = true;  // ends this frame
      }
      const std::string cls = ClassOf(s);
      // Its earlier positions are reported as far back as the motion test passes, the window slid back
      // one detection at a time (a long stationary past is a parked car's, not this mover's; a track
      // confirmed late, its dense run broken by a missed frame, still reports its first detections),
      // and no further back than one window's span of frames (MaxReportDelayFrames).
      const std::size_t window = std::size_t(std::max(options_.fit_hits, kMotionHits));
      std::size_t start = s.hits.size() - std::min(s.hits.size(), window);
      const std::int64_t oldest = push - std::int64_t(window) * (options_.max_missed_frames + 1);
      while (start > 0 && s.hits[start - 1].push >= oldest) {
        State earlier;
        earlier.hits.assign(s.hits.begin() + std::ptrdiff_t(start - 1), s.hits.begin() + std::ptrdiff_t(std::min(s.hits.size(), start - 1 + window)));
        if (!Moving(earlier)) break;
        --start;
      }
      // Before that, the frames on which a mover pulling away from a stop already advanced.
      if (options_.report_onset) start -= OnsetHits(s, start, oldest);
      std::vector<Hit> report(s.hits.begin() + std::ptrdiff_t(start), s.hits.end());
      // A track broken by a jump of the mover's blob (a shadow, an occlusion) is taken back in, as far
      // back as its own motion was tested (the same rule).
      if (const std::ptrdiff_t before = Predecessor(s, claimed); before >= 0) {
        const std::vector<Hit>& prior = ended_unconfirmed_[std::size_t(before)].hits;
        std::vector<Hit> earlier;
        for (auto it = prior.end() - std::ptrdiff_t(std::min(prior.size(), window)); it != prior.end(); ++it)
          if (std::none_of(s.hits.begin(), s.hits.end(), [&](const Hit& x) { return x.uid == it->uid; })) earlier.push_back(*it);
        s.hits.insert(s.hits.begin(), earlier.begin(), earlier.end());
        report.insert(report.begin(), earlier.begin(), earlier.end());
        ended_unconfirmed_.erase(ended_unconfirmed_.begin() + before);  // continued once only
      }
      // Nor does it take what a long unconfirmed track holds: a change that stands (a stopped car, which
      // may yet move off), not a rival hypothesis of a few detections.
      std::set<std::int64_t> held = claimed;
      for (std::size_t j = 0; j < live_.size(); ++j)
        if (j != i && !live_[j].confirmed && !live_[j].weak_born && int(live_[j].hits.size()) >= options_.confirm_hits)
          for (const Hit& h : live_[j].hits) held.insert(h.uid);
      const std::vector<Hit> along = Retrodicted(s, held);
      report.insert(report.end(), along.begin(), along.end());
      s.hits.insert(s.hits.end(), along.begin(), along.end());
      std::stable_sort(s.hits.begin(), s.hits.end(), [](const Hit& a, const Hit& b) { return a.push < b.push; });
      // Nor its latest frames if it no longer advances there (a car confirmed only as it comes to a stop at
      // a light, its blob's jumps while it braked having passed for motion): they are reported if it moves
      // off again, as for a track confirmed long ago.
      if (options_.recent_hits > 0) {
        State upto;
        upto.hits = s.hits;
        while (upto.hits.size() > 1 && !RecentlyMoving(upto)) upto.hits.pop_back();
        const std::int64_t last_push = upto.hits.back().push;
        std::erase_if(report, [&](const Hit& h) { return h.push > last_push; });
      }
      const std::vector<Detection> r = Report(&s, report, cls, continued_from);
      reported.insert(reported.end(), r.begin(), r.end());
      // A track that continues a stopped one (the car's blob lagged on the stop's change until it jumped
      // onto the car): the stopped track's detections since the car left.
      if (continued_from && options_.pull_away && options_.report_onset && !Moving(*continued_from)) {
        const std::vector<Hit>& b = continued_from->hits;
        for (std::size_t j = SinceDeparture(b, b.size(), push - MaxReportDelayFrames(options_) + 1, s); j < b.size(); ++j)
          if (b[j].push < s.hits.front().push) {
            Detection d = b[j].det;
            d.track = s.id, d.cls = cls;
            reported.push_back(d);
          }
      }
    } else if (s.confirmed && updated && (Moving(s) || EndsPullingAway(s)) && RecentlyMoving(s)) {
      // A stopped mover is no moving target until it moves again (nor is the change it may drift onto);
      // when it moves off, the frames on which it already advanced are reported with this one.
      std::vector<Hit> report{s.hits.back()};
      const std::size_t last = s.hits.size() - 1;
      if (options_.report_onset && last > 0 && !s.hits[last - 1].reported) {
        const std::size_t n = OnsetHits(s, last, push - MaxReportDelayFrames(options_) + 1);
        report.insert(report.begin(), s.hits.begin() + std::ptrdiff_t(last - n), s.hits.begin() + std::ptrdiff_t(last));
      }
      const std::vector<Detection> r = Report(&s, report, ClassOf(s));
      reported.insert(reported.end(), r.begin(), r.end());
    }
    if (s.confirmed)
      for (const Hit& h : s.hits) claimed.insert(h.uid);
  }
  // Memory stays bounded however long a parked car's change or a mover lasts.
  for (State& s : live_)
    while (s.hits.size() > kKeptHits) {
      if (s.confirmed) {
        const Hit& h = s.hits.front();
        AppendToPath(&s.past, h.det, h.time_s);
      }
      s.hits.erase(s.hits.begin());
    }
  std::erase_if(ended_confirmed_, [](const State& s) { return s.handed_over; });
  // End tracks that missed too long, and the hypotheses that lost their detections.
  std::vector<State> keep;
  for (std::size_t i = 0; i < live_.size(); ++i) {
    State& s = live_[i];
    if (drop[i] || s.handed_over) continue;
    // A single detection only waits for its partner while the partner can still be in reach.
    const int max_missed = s.hits.size() == 1 ? std::min(options_.max_missed_frames, 1) : options_.max_missed_frames;
    if (s.missed > max_missed) {
      if (s.confirmed) ended_confirmed_.push_back(std::move(s));
      else if (s.hits.size() >= 3 && !s.weak_born && Moving(s)) ended_unconfirmed_.push_back(std::move(s));
      continue;
    }
    keep.push_back(std::move(s));
  }
  live_ = std::move(keep);
  // A broken track waits as long as its continuation needs to be confirmed.
  std::erase_if(ended_unconfirmed_, [&](const State& s) {
    return push - s.hits.back().push > std::int64_t(options_.confirm_frames + 2 * (options_.max_missed_frames + 1));
  });
  std::sort(reported.begin(), reported.end(), [](const Detection& a, const Detection& b) { return a.frame < b.frame; });
  return reported;
}

std::ptrdiff_t MoverTracker::Predecessor(const State& s, const std::set<std::int64_t>& claimed) const {
  const Hit& first = s.hits.front();
  Eigen::Vector2d v;
  Predict(s, first.time_s, &v);
  std::ptrdiff_t best = -1;
  double best_dist = 0;
  for (std::size_t i = 0; i < ended_unconfirmed_.size(); ++i) {
    const State& e = ended_unconfirmed_[i];
    if (std::any_of(e.hits.begin(), e.hits.end(), [&](const Hit& h) { return claimed.count(h.uid) > 0; })) continue;
    const std::int64_t gap = first.push - e.hits.back().push;
    if (gap < 1 || gap > options_.max_missed_frames + 1) continue;
    Eigen::Vector2d ve;
    const Eigen::Vector2d p = Predict(e, first.time_s, &ve);
    // The same motion: the line reaches the new track's start within two gates, at a similar velocity.
    double dist = (p - first.det.world.head<2>()).norm();
    if (dist > 2 * Gate(s) || (ve - v).norm() > 0.5 * std::max(v.norm(), 1.0)) {
      // Or a turn (a car's track broken where it turned, before either part was confirmed): a similar
      // speed, and the new start within the ground that speed covers in between (plus a gate) of the
      // ended track's last detection. A line that goes on wins over a turn.
      const double gap_m = (first.det.world - e.hits.back().det.world).head<2>().norm();
      if (!SimilarSpeeds(ve.norm(), v.norm(), 0) || ve.norm() < options_.min_speed_mps ||
          gap_m > std::max(ve.norm(), v.norm()) * (first.time_s - e.hits.back().time_s) + Gate(s))
        continue;
      dist = kTurnPenaltyM + gap_m;
    }
    if (best < 0 || dist < best_dist) best = std::ptrdiff_t(i), best_dist = dist;
  }
  return best;
}

std::pair<std::ptrdiff_t, std::ptrdiff_t> MoverTracker::Continued(const State& s) const {
  const Hit& first = s.hits.front();
  Eigen::Vector2d v;
  Predict(s, s.hits.back().time_s, &v);
  const std::string cls = ClassOf(s);
  // Its velocity where it starts, for a track lost longer (below): it may turn at the corner it reached meanwhile.
  const std::size_t start_hits = std::min<std::size_t>(s.hits.size(), std::size_t(options_.fit_hits));
  const Eigen::Vector2d v_start =
      FitLine(
          start_hits, [&](std::size_t i) { return s.hits[i].time_s; }, [&](std::size_t i) -> Eigen::Vector2d { return s.hits[i].det.world.head<2>(); })
          .b;
  double best_dist = 0;
  std::pair<std::ptrdiff_t, std::ptrdiff_t> best{-1, -1};
  auto consider = [&](const State& c, std::pair<std::ptrdiff_t, std::ptrdiff_t> where) {
    const Hit& last = c.hits.back();
    const std::int64_t gap = first.push - last.push;
    if (c.handed_over || gap < 1 || ClassOf(c) != cls) return;
    if (gap > options_.max_missed_frames + kContinueExtraFrames) {
      // Lost longer (a walker through a building's shadow): the new track must start on the lost one's
      // straight line at its velocity. The line through its latest positions, or through its last few
      // (fit_hits) if it turned at a corner just before it was lost.
      if (cls != "dismount" || first.time_s - last.time_s > options_.reacquire_s) return;
      for (const std::size_t n : {kReacquireFitHits, std::size_t(options_.fit_hits)}) {
        const LineFit f = FitLine(c.hits, n);
        const double speed = f.b.norm();
        if (speed < options_.min_speed_mps || (v_start - f.b).norm() > 0.5 * std::max(speed, 1.0)) continue;
        const double dist = (f.a + f.b * (first.time_s - f.t0) - first.det.world.head<2>()).norm();
        if (dist > 2 * Gate(c) + kReacquireSlack * speed * (first.time_s - last.time_s)) continue;
        if ((best.first < 0 && best.second < 0) || dist < best_dist) best = where, best_dist = dist;
      }
      return;
    }
    Eigen::Vector2d vc;
    Predict(c, last.time_s, &vc);
    // A car pulling away from a light may have gained what it can since (a standing car's blob that a fast
    // track lands on may not pass for its slowing down).
    const double gained = v.norm() > vc.norm() ? kMaxAccelMps2 * (s.hits.back().time_s - last.time_s) : 0.0;
    if (vc.norm() < options_.min_speed_mps || !SimilarSpeeds(vc.norm(), v.norm(), gained)) return;
    const double dist = (first.det.world.head<2>() - last.det.world.head<2>()).norm();
    if (dist > std::max(vc.norm(), v.norm()) * (first.time_s - last.time_s) + 2 * Gate(c)) return;
    if ((best.first < 0 && best.second < 0) || dist < best_dist) best = where, best_dist = dist;
  };
  for (std::size_t i = 0; i < live_.size(); ++i)
    if (live_[i].confirmed) consider(live_[i], {std::ptrdiff_t(i), -1});
  // Ended tracks are in the order they ended, which is that of their last detections: the recent ones
  // are at the back.
  for (std::size_t i = ended_confirmed_.size(); i-- > 0;) {
    const Hit& last = ended_confirmed_[i].hits.back();
    if (first.push - last.push > options_.max_missed_frames + kContinueExtraFrames && first.time_s - last.time_s > options_.reacquire_s) break;
    consider(ended_confirmed_[i], {-1, std::ptrdiff_t(i)});
  }
  return best;
}

std::vector<TrackPrediction> MoverTracker::Predictions(double time_s) const {
  std::vector<TrackPrediction> out;
  if (options_.guided_snr <= 0) return out;
  for (const State& s : live_) {
    if (!s.confirmed || s.hits.size() < 2 || s.handed_over || !Moving(s)) continue;
    int run = 0;
    for (auto it = s.hits.rbegin(); it != s.hits.rend() && it->det.for_track >= 0; ++it) ++run;
    if (run >= options_.guided_max_run) continue;
    TrackPrediction p;
    p.track = s.id, p.cls = ClassOf(s);
    const Eigen::Vector2d at = Predict(s, time_s, &p.velocity);
    p.world = Eigen::Vector3d(at.x(), at.y(), s.hits.back().det.world.z());
    p.gate_m = PairingGate(s, p.velocity, time_s - s.hits.back().time_s);
    out.push_back(p);
  }
  return out;
}

bool MoverTracker::LongWeakRun(const State& s, std::int64_t push) const {
  const int k = options_.weak_confirm_hits;
  if (k == 0 || int(s.hits.size()) < k || push - s.hits[s.hits.size() - std::size_t(k)].push != k - 1) return false;
  // A car's faint blobs that creep (a parked car coming out from behind a building as the camera moves, an
  // unmodelled structure's slow parallax) are not its; a walker's are all faint.
  const double speed = FitLine(s.hits, std::size_t(k)).b.norm();
  if (ClassOf(s) != "dismount" && speed < options_.weak_min_speed_mps) return false;
  // A slow line through faint changes wanders over parked and standing cars.
  if (speed < options_.faint_min_speed_mps && std::any_of(s.hits.end() - k, s.hits.end(), [](const Hit& h) { return h.det.faint; }))
    return false;
  // Most of them at an occluding edge: a change the camera's motion uncovers (on the orbit model of seed 7's
  // city, 22 false alarms more without this test; docs/benchmarks.md, "Weak-born tracks").
  const auto at_occluder = std::count_if(s.hits.end() - k, s.hits.end(), [](const Hit& h) { return h.det.at_occluder; });
  return 2 * at_occluder < k;
}

std::vector<MoverTracker::Hit> MoverTracker::Retrodicted(const State& s, const std::set<std::int64_t>& claimed) const {
  std::vector<Hit> out;
  const std::size_t window = std::min(s.hits.size(), std::size_t(std::max(options_.fit_hits, kMotionHits)));
  const LineFit f = FitLine(s.hits, window);
  const double gate = Gate(s), floor = options_.weak_factor * thresholds_.For(ClassOf(s));
  std::set<std::int64_t> have;
  for (const Hit& h : s.hits) have.insert(h.push);
  const std::int64_t first = s.hits[s.hits.size() - window].push - (options_.max_missed_frames + 1);
  for (const std::vector<Hit>& frame : recent_) {
    if (frame.empty() || frame.front().push < first || have.count(frame.front().push)) continue;
    const Hit* best = nullptr;
    double best_dist = gate;
    for (const Hit& h : frame) {
      // A weak blob as for a confirmed track (a faint change for a fast one); never another track's guided detection.
      if (claimed.count(h.uid) || h.det.for_track >= 0) continue;
      if (h.det.faint ? f.b.norm() < options_.faint_min_speed_mps : h.det.score < floor) continue;
      const double d = (h.det.world.head<2>() - f.a - f.b * (h.time_s - f.t0)).norm();
      if (d <= best_dist) best = &h, best_dist = d;
    }
    if (best) out.push_back(*best);
  }
  return out;
}

std::size_t MoverTracker::OnsetHits(const State& s, std::size_t end, std::int64_t oldest_push) const {
  // The way: the track's latest velocity (it moves now).
  Eigen::Vector2d velocity;
  Predict(s, s.hits.back().time_s, &velocity);
  if (velocity.norm() < options_.min_speed_mps) return 0;
  const Eigen::Vector2d way = velocity.normalized();
  std::size_t count = 0;
  for (std::size_t j = end; j-- > 0;) {
    const Hit& h = s.hits[j];
    const Hit& next = s.hits[j + 1];
    if (h.reported || h.push < oldest_push) break;
    const double ahead = (next.det.world - h.det.world).head<2>().dot(way);
    // The next hit is ahead by a step of at least the slowest mover's: on this hit it was already moving.
    if (ahead < options_.min_speed_mps * (next.time_s - h.time_s)) break;
    ++count;
  }
  // A car leaving a stop lags its blob on the stop's change for its first metres (the blob barely advances):
  // every hit since it left, by the time a car from rest at a constant acceleration takes to get where it
  // is now at its speed now. Only once its blob has made a mover's step (one hit above): a blob that only
  // creeps (a parked car uncovered at an occluding edge, a parallax band near one) is no car that left
  // (seed 1's orbit model: 2 false alarms more without this).
  if (options_.pull_away && count > 0) count = std::max(count, end - SinceDeparture(s.hits, end, oldest_push, s));
  return count;
}

std::size_t MoverTracker::SinceDeparture(const std::vector<Hit>& hits, std::size_t end, std::int64_t oldest_push, const State& moving) const {
  // The stretch: the unreported hits before hits[end], back to oldest_push.
  std::size_t first = end;
  while (first > 0 && !hits[first - 1].reported && hits[first - 1].push >= oldest_push) --first;
  // Its speed now: the straight line through its latest positions, whose slope is the speed at their mean
  // time (mid) when it accelerates evenly.
  const LineFit f = FitLine(moving.hits, std::size_t(options_.fit_hits));
  const double speed = f.b.norm();
  if (end <= first || speed < 2 * options_.min_speed_mps) return end;
  // Where it stood: the median of the stretch's positions (most of them standing).
  std::vector<double> xs, ys;
  for (std::size_t i = first; i < end; ++i) xs.push_back(hits[i].det.world.x()), ys.push_back(hits[i].det.world.y());
  const Eigen::Vector2d stood(Median(xs), Median(ys));
  const Hit& now = moving.hits.back();
  const Eigen::Vector2d way = f.b / speed, gone = now.det.world.head<2>() - stood;
  const double ahead = gone.dot(way), lag = now.time_s - f.t0;
  if (ahead <= 0 || (gone - ahead * way).norm() > options_.vehicle_gate_m) return end;
  // From rest at a constant acceleration a, T seconds ago: ahead = a T^2 / 2 and speed = a (T - lag).
  const double discriminant = ahead * ahead - 2 * speed * ahead * lag;
  if (discriminant < 0) return end;
  const double took = (ahead + std::sqrt(discriminant)) / speed;
  if (took > kMaxPullAwayS || speed / (took - lag) > 2 * kMaxAccelMps2) return end;
  const double left = now.time_s - took;
  std::size_t since = end;
  while (since > first && hits[since - 1].time_s > left) --since;
  return since;
}

std::vector<Detection> MoverTracker::Report(State* s, const std::vector<Hit>& report, const std::string& cls, const State* before) const {
  std::set<std::int64_t> uids;
  for (const Hit& h : report) uids.insert(h.uid);
  std::vector<Detection> out;
  const std::int64_t push = pushes_ - 1;
  for (std::size_t i = 0; i < s->hits.size(); ++i) {
    Hit& h = s->hits[i];
    if (!uids.count(h.uid) || h.reported) continue;
    h.reported = true;
    Detection d = h.det;
    d.track = s->id, d.cls = cls;
    out.push_back(d);
    // The frames missed since the track's previous reported detection (that of the track it continues,
    // before its first), on the straight line between the two.
    const Hit* previous = i > 0 ? &s->hits[i - 1] : before ? &before->hits.back() : nullptr;
    if (!options_.fill_gaps || !previous || !previous->reported) continue;
    const Hit& prev = *previous;
    // A continuation (i == 0) starts up to max_missed_frames + kContinueExtraFrames after the track it
    // continues (Continued): the car hidden by a building on the frames between.
    const int longest = i == 0 ? options_.max_missed_frames + kContinueExtraFrames : options_.max_missed_frames + 1;
    if (h.push - prev.push < 2 || h.push - prev.push > longest) continue;
    // Over more than one missed frame the line must keep to the way the track went before (a chord
    // across a turn cuts the corner by metres); one missed frame's midpoint stays within a gate.
    if (h.push - prev.push > 2) {
      Eigen::Vector2d way;
      if (i == 0) {
        Predict(*before, prev.time_s, &way);
      } else {
        const std::size_t n = std::min(i, std::size_t(options_.fit_hits));
        way = FitLine(
                  n, [&](std::size_t k) { return s->hits[i - n + k].time_s; },
                  [&](std::size_t k) -> Eigen::Vector2d { return s->hits[i - n + k].det.world.head<2>(); })
                  .b;
      }
      const Eigen::Vector2d chord = (h.det.world - prev.det.world).head<2>();
      if (!(way.norm() > 0 && chord.norm() > 0 && way.dot(chord) >= std::cos(kMaxChordTurn) * way.norm() * chord.norm())) continue;
    }
    for (std::int64_t q = prev.push + 1; q < h.push; ++q) {
      const std::int64_t k = std::int64_t(recent_frames_.size()) - 1 - (push - q);
      if (k < 0) continue;
      const auto [frame, t] = recent_frames_[std::size_t(k)];
      const double a = (t - prev.time_s) / (h.time_s - prev.time_s);
      if (!(a > 0 && a < 1)) continue;
      Detection g = h.det;
      const Detection& p = prev.det;
      g.frame = frame;
      g.u = p.u + a * (h.det.u - p.u), g.v = p.v + a * (h.det.v - p.v);
      g.world = p.world + a * (h.det.world - p.world), g.eye = p.eye + a * (h.det.eye - p.eye);
      g.area_m2 = p.area_m2 + a * (h.det.area_m2 - p.area_m2), g.length_m = p.length_m + a * (h.det.length_m - p.length_m);
      g.width_m = p.width_m + a * (h.det.width_m - p.width_m);
      g.score = std::min(p.score, h.det.score), g.pixels = 0, g.clipped = false, g.weak = false, g.faint = false, g.interpolated = true;
      g.for_track = -1;  // the track's position on a frame it missed, not a guided search's find (h may be one)
      g.track = s->id, g.cls = cls;
      out.push_back(g);
    }
  }
  return out;
}

double MoverTracker::PairingGate(const State& s, const Eigen::Vector2d& velocity, double dt) const {
  if (s.hits.size() == 1) {
    const double max_speed = s.hits.back().det.cls == "dismount" ? options_.dismount_max_speed_mps : options_.vehicle_max_speed_mps;
    return Gate(s) + max_speed * dt;
  }
  return Gate(s) + (s.confirmed ? options_.gate_per_step * velocity.norm() * dt : 0.0);
}

double MoverTracker::Gate(const State& s) const {
  return ClassOf(s) == "dismount" ? options_.dismount_gate_m : options_.vehicle_gate_m;
}

int MoverTracker::MaxReportDelayFrames(const TrackOptions& options) {
  if (!options.enabled) return 0;
  // At confirmation: the track's reported window and, before a gap of up to max_missed_frames + 1
  // frames, that of the track it takes back in; each window's positions up to max_missed_frames + 1
  // frames apart.
  const int window = std::max(options.confirm_frames, std::max(options.fit_hits, kMotionHits));
  return 2 * window * (options.max_missed_frames + 1);
}

std::vector<Track> MoverTracker::ConfirmedTracks() const {
  std::vector<Track> out;
  auto add = [&](const State& s) {
    Track t = s.past;
    t.id = s.id;
    t.cls = ClassOf(s);
    for (const Hit& h : s.hits) AppendToPath(&t, h.det, h.time_s);
    t.mean_score /= double(t.frames.size());
    const LineFit f = FitLine(
        t.frames.size(), [&](std::size_t i) { return t.times_s[i]; }, [&](std::size_t i) -> Eigen::Vector2d { return t.points[i].head<2>(); });
    t.speed_mps = f.b.norm();
    t.heading_deg = std::fmod(std::atan2(f.b.x(), f.b.y()) * 180.0 / M_PI + 360.0, 360.0);
    out.push_back(std::move(t));
  };
  for (const State& s : ended_confirmed_) add(s);
  for (const State& s : live_)
    if (s.confirmed) add(s);
  std::sort(out.begin(), out.end(), [](const Track& a, const Track& b) { return a.id < b.id; });
  return out;
}

}  // namespace wami
