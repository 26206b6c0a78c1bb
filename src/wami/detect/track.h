// Tracking of detections across frames, and the confirmation of movers: a change becomes a reported
// mover only once it has been found on `confirm_hits` of the latest `confirm_frames` frames along a
// straight constant-velocity path at a speed of at least `min_speed_mps`. Noise, misregistered edges
// and glints rarely line up along such a path on consecutive frames, and parked or stopped cars
// (changes since the model learned the scene) do not move, so most false alarms of the per-frame
// detector die here; a real mover's earlier detections are reported when its track is confirmed (a
// latency of about confirm_frames - 1 frames).
//
// Association, per frame: every live track predicts where it is now (its last position, or a straight
// line fitted to its recent positions over time); detections within the gate of a prediction are
// assigned one to one, tracks with a velocity before new ones, nearest first (a confirmed track's strongest
// blobs a little nearer, score_weight_m); a lone detection pairs
// with every detection in its reach (each pair a hypothesis), and the others start tracks. A track that
// ended unconfirmed is taken back in by a confirmed track that continues its line (a blob that jumped).
// A new track that starts where a confirmed track lost its line, within its reach at a similar speed (the
// mover turned, or came out from behind a building), continues it after `continue_hits` detections.
// When a track is confirmed, detections along its line on the frames it has none of are reported with it.
// A weak blob (under the threshold, from weak_factor of it) extends a confirmed track, or starts a
// weak-born track, which takes what the others leave and is confirmed only by a long unbroken run
// (weak_confirm_hits): a faint car that never once scores the threshold.
//
// Frames and units: ground positions are Detection::world (x, y: metres in the dataset's world frame);
// times are the frames' time_s, seconds. Every frame must be pushed, with or without detections.
#pragma once

#include <Eigen/Core>
#include <cstddef>
#include <cstdint>
#include <set>
#include <string>
#include <utility>
#include <vector>

#include "wami/detect/change.h"

namespace wami {

struct TrackOptions {
  bool enabled = true;                 // report only detections on confirmed, moving tracks (false: every detection)
  int confirm_hits = 5;                // detections a track needs before it is reported as a mover ...
  int confirm_frames = 5;              // ... within this many latest frames (a chance line through clutter has gaps)
  int max_missed_frames = 2;           // a track ends after this many frames in a row without a detection
  double fast_slack_mps = 10;          // a track at least this fast is confirmed with confirm_hits within confirm_frames + 1
                                       // frames: one missed frame allowed (0 = off)
  double vehicle_gate_m = 3.0;         // a detection joins a vehicle's track within this of its predicted position
  double dismount_gate_m = 1.5;        // the same for a dismount (a blob's centroid wanders less)
  double gate_per_step = 0.1;          // a confirmed track's gate grows by this fraction of its predicted step: a fast car's
                                       // blob strays further from a straight line (19 m/s: 3.95 m instead of 3; 0 = off)
  double score_weight_m = 0.5;         // a confirmed track pairs first with the detection of least distance from its prediction
                                       // less this times ln(score / its class's threshold): a car braking to a stop behind
                                       // its prediction keeps its strong blob over a faint fragment nearer it (0 = distance alone)
  double vehicle_max_speed_mps = 30;   // how far a track's second detection may be from its first
  double dismount_max_speed_mps = 3;   // the same when the first detection looks like a dismount
  double min_speed_mps = 0.5;          // slower tracks are stationary changes (parked cars, edges), not movers
  double min_travel_m = 1.0;           // ... and tracks whose motion over their last 8 positions covers less than this (or half the blob's length)
  int fit_hits = 3;                    // the velocity comes from a straight-line fit to this many latest positions
  int continue_hits = 3;               // a track that starts where a confirmed one lost its line (a turn, an
                                       // occlusion) is confirmed after this many detections on consecutive frames
  double reacquire_s = 30;             // ... and a dismount track that starts on the straight line of a confirmed one lost up to
                                       // this long ago, at its velocity (a walker through a building's shadow; 0 = off)
  double parallax_tolerance_m = 0.3;   // a track of large blobs whose rays (camera centre through each detection) meet
                                       // within this (RMS) at one static point between the two heights below, above where
                                       // they hit the model, is an unmodelled tall structure's parallax, not a mover (0 = off)
  double parallax_min_area_m2 = 4;     // ... large: the median blob at least this (a walker with its shadow is 2-3 m^2)
  double parallax_min_height_m = 10;
  double parallax_max_height_m = 150;  // (a 150 m point's parallax moves like a car at about 3 m/s at 2 km and 40 m/s)
  double parallax_ground_m = 5.0;      // a track parallax_min_height_m or more above the ground plane (Detection::ground_z)
                                       // whose rays meet within structure_tolerance_m (RMS) at a static point this near
                                       // that plane or nearer sees the ground through a model surface that is not there (a
                                       // roof edge the reconstruction fattened): parallax, not a mover (0 = off)
  double structure_tolerance_m = 2.0;  // a track of any blobs whose rays meet within this (RMS) at a static point between the
                                       // parallax heights is a candidate feature of a tall structure the model lacks; two
                                       // candidates of tracks seen together (updated within max_frame_interval_s) without a
                                       // shared detection, structure_radius_m apart or less horizontally and
                                       // structure_height_gap_m or more in height, are two features of one vertical structure
                                       // (a stack's bands), and once structure_min_tracks features make one every candidate
                                       // near it is its parallax (0 = off)
  double structure_radius_m = 6.0;
  double structure_height_gap_m = 8.0; // (the fragments of one mover's track, or two walkers side by side, meet at one height)
  int structure_min_hits = 4;          // a track is a candidate from this many detections on (fitted over its latest 8); one
                                       // before confirm_hits, so that a structure is found as its features' tracks confirm
  int structure_min_tracks = 3;        // a structure is such pairs among at least this many distinct tracks (two walkers on
                                       // parallel pavements can pair by chance; a stack shows its bands several at once)
  bool border_confirm = true;          // a track is not confirmed while its confirming blobs all touch the image border
  double weak_factor = 0.5;            // blobs scoring from this fraction of blobs.threshold up to it may extend a confirmed
                                       // track (hysteresis: a mover's weaker frames keep its track), and start only a weak-born
                                       // track (1 = off)
  int weak_confirm_hits = 8;           // a weak-born track (started on a weak blob: a faint car on a road of its own grey, a
                                       // walker) takes weak blobs too, and is confirmed only once it has this many detections on
                                       // consecutive frames (0 = off: weak blobs start no track). It yields to every other:
                                       // it takes what they leave, and they keep what they share with it
  double weak_min_speed_mps = 2;       // ... a vehicle's moving at least this fast along its straight line over them
  int end_confirm_hits = 4;            // on the stream's last frame (MoverTracker::StreamEndsWithNextPush) a track is confirmed
                                       // with this many detections within confirm_frames (confirm_hits = off) ...
  double end_min_speed_mps = 5;        // ... moving at least this fast over them (a chance line of clutter that long is rare)
  double end_standing_mps = 1.0;       // on the stream's last frame a confirmed track that stands (its moving test fails) but
                                       // whose latest recent_hits positions advance this fast is reported, with the frames
                                       // since it left (report_onset): a car pulling away in the last seconds (0 = off)
  bool pull_away = true;               // report_onset also reports every frame since the car left its stop, from rest at a
                                       // constant acceleration to where it is now at its speed now (its blob lags on the stop's
                                       // change meanwhile), and a track that continues a stopped one the stopped one's since then
  bool fill_gaps = true;               // a moving confirmed track's missed frames (up to max_missed_frames) between two of its
                                       // reported detections are reported at the interpolated position, marked interpolated
  bool report_onset = true;            // a confirmed track that moves off from a stop also reports the frames before the moving
                                       // test passed again on which it already advanced (min_speed_mps or more along its way)
  bool reject_spots = true;            // a track whose positions sit at up to three still spots (a blob that jumps from a parked
                                       // car to the next, or flickers between a car and its shadow) is standing, not moving
  bool reject_uncovering = true;       // a slow (under 2 x min_speed_mps) vehicle track at an occluding edge (most blobs
                                       // Detection::at_occluder) whose far end stands while its blob grows (a parked car coming
                                       // out from behind a building as the camera moves) is standing
  int recent_hits = 4;                 // a confirmed track reports a frame only while its latest this many positions advance at
                                       // min_speed_mps (Theil-Sen): a car that has just stopped is no longer a mover (0 = off)
  bool stopped_yield = true;           // a confirmed track that stands (a car at a light) gives its blob up to a moving track
                                       // that passes over it
  double guided_snr = 6;               // 3d: a confirmed moving track that no candidate continues is searched about its
                                       // prediction for a change of its class's size with this matched-filter SNR, |sum z| /
                                       // sqrt(pixels) (a car in a shadow, under a tree's edge: no pixel over the blobs' growth
                                       // threshold); only that track may take it (0 = off)
  double guided_radius_m = 1.0;        // ... within this of the prediction (a car that slows or stops falls behind it: its
                                       // track ends rather than follow what it left)
  int guided_max_run = 8;              // ... at most this many frames in a row
  double faint_min_speed_mps = 6;      // a faint candidate (Detection::faint, blobs.faint_snr) is taken, confirms a weak-born track
                                       // and is taken back in at confirmation only for a track at least this fast (a standing
                                       // car's faint change stands; a slow track through them wanders onto parked cars)
  double max_frame_interval_s = 1.5;   // frames further apart (median) than this are not tracked: every detection is
                                       // reported, with a warning (a mover's step outgrows the gates; WAMI runs at 1-2 Hz)
  void Check() const;                  // throws InvalidOption naming the field
};

// Where a confirmed track expects its mover on the next frame (MoverTracker::Predictions).
struct TrackPrediction {
  std::int64_t track = 0;                          // its id
  std::string cls;                                 // its class
  Eigen::Vector3d world = Eigen::Vector3d::Zero(); // x, y predicted; z of its latest detection
  Eigen::Vector2d velocity = Eigen::Vector2d::Zero();  // m/s
  double gate_m = 0;                               // a detection joins it within this
};

// A confirmed track, for tracks.geojson.
struct Track {
  std::int64_t id = 0;
  std::string cls;                     // "vehicle" or "dismount": a dismount cannot outrun dismount_max_speed_mps
  std::vector<std::int64_t> frames;    // frame ids of its detections, in order
  std::vector<Eigen::Vector3d> points; // their world positions
  std::vector<Eigen::Vector3d> eyes;   // the camera centre on each one's ray (Detection::eye)
  std::vector<double> times_s;
  double speed_mps = 0, heading_deg = 0;  // of the straight-line fit over its whole life; heading clockwise from north (+y)
  double mean_score = 0;
};

// A vertical structure the model lacks (a stack), found from the parallax of its features (the
// TrackOptions::structure_* rule): where to look for what the reconstruction missed.
struct UnmodelledStructure {
  Eigen::Vector2d at = Eigen::Vector2d::Zero();  // x, y (world frame, metres): the mean of its features' static points
  int features = 0;                                // distinct tracks seen on it
  double min_height_m = 0, max_height_m = 0;      // their heights above the model
};

// The blob score thresholds of the two classes (BlobOptions::ThresholdFor). A detection is weak for a
// track below the threshold of the track's class: it then extends a confirmed track only, and only from
// TrackOptions::weak_factor of that threshold up (a dismount's faint blob that a lower dismount threshold
// let through neither confirms nor extends a car's track). 0: unknown, Detection::weak decides.
struct ClassThresholds {
  double vehicle = 0, dismount = 0;
  double For(const std::string& cls) const { return cls == "dismount" ? dismount : vehicle; }
};

// Streaming (detect.h's ConfirmMovers is the batch form): Push each frame's detections in time order;
// it returns the detections it now reports (the frame's own detections on confirmed tracks, and the
// earlier detections of tracks confirmed by this frame), each with its track id and the track's class.
class MoverTracker {
 public:
  explicit MoverTracker(const TrackOptions& options, const ClassThresholds& thresholds = {});
  // `frame` names the frame (its detections carry the same id); interpolated detections take it.
  std::vector<Detection> Push(std::int64_t frame, double time_s, std::vector<Detection> detections);
  // At most how many frames after a detection's own frame it is reported (a confirmed track reports its
  // latest positions, up to 8, and those of the broken track it takes back in, which their gaps of up to
  // max_missed_frames spread out).
  static int MaxReportDelayFrames(const TrackOptions& options);
  // Every confirmed track so far (live and ended), ordered by id.
  std::vector<Track> ConfirmedTracks() const;
  // The vertical structures known (AddKnownStructure) and found so far (structure_min_tracks features or
  // more), in that order; a known one also counts the features found on it.
  std::vector<UnmodelledStructure> Structures() const;
  // A structure an earlier run found (its structures.geojson): candidates near it are its parallax from
  // the first frame, before three of its features have been tracked together again.
  void AddKnownStructure(const UnmodelledStructure& structure);
  int live_tracks() const { return int(live_.size()); }
  // The next Push is the stream's last: on it a fast track of end_confirm_hits detections is confirmed (it has
  // no later frame to complete its run).
  void StreamEndsWithNextPush() { ending_ = true; }
  // Of the live confirmed tracks that move and may take guided detections (track.guided_max_run), where each
  // expects its mover at time_s (the next frame's, before its Push).
  std::vector<TrackPrediction> Predictions(double time_s) const;

 private:
  struct Hit {
    Detection det;
    double time_s = 0;
    std::int64_t uid = 0;  // which pushed detection (hypotheses may share one)
    std::int64_t push = 0;  // which Push call (frame) it came with
    bool reported = false;  // returned by Push as a mover's detection
  };
  struct State {
    std::int64_t id = 0;
    std::vector<Hit> hits;  // the latest detections
    int missed = 0;  // frames in a row without a detection
    bool confirmed = false;
    bool handed_over = false;  // a new track continues it (and ends it)
    bool weak_born = false;    // started on a weak blob: takes weak blobs, confirmed by weak_confirm_hits
    Track past;      // a confirmed track's path beyond the detections it keeps whole
  };
  Eigen::Vector2d Predict(const State& s, double time_s, Eigen::Vector2d* velocity = nullptr) const;
  std::string ClassOf(const State& s) const;
  bool Moving(const State& s) const;
  // Its hits from `first` on meet at a static point above the model: large blobs alone (parallax_*), or
  // any blobs near a vertical structure found or known (structure_*). One fit for both tests.
  bool Parallax(const State& s, std::size_t first) const;
  // The point nearest the rays of s's hits from `first` on (camera centre through each detection), its height
  // above where they meet the model and the rays' RMS distance from it; ok false when undetermined.
  struct StaticPoint {
    bool ok = false;
    Eigen::Vector3d point = Eigen::Vector3d::Zero();
    double height = 0, rms = 0;
  };
  StaticPoint FitStaticPoint(const State& s, std::size_t first) const;
  bool StructureCandidate(const StaticPoint& p) const;  // within structure_tolerance_m, between the parallax heights
  void LearnStructures(double time_s);  // the candidates among the tracks updated at time_s, and the structures they reveal
  // reject_spots: the hits at `along` (s's latest) sit at up to three still spots, explained far better
  // than by the straight line of residual line_residual2 (m^2) and Theil-Sen `velocity`.
  bool Spots(const State& s, const Eigen::Vector2d& velocity, std::vector<std::size_t> along, double line_residual2) const;
  bool EndsPullingAway(const State& s) const;  // the stream's last frame: a confirmed track that stood moves off
  double RecentSpeed(const State& s) const;   // m/s, Theil-Sen over its latest recent_hits positions (recent_hits > 0)
  bool RecentlyMoving(const State& s) const;  // recent_hits: its latest positions still advance
  // weak_confirm_hits: a weak-born track's latest detections, on consecutive frames up to Push `push`, make a run
  // long enough to confirm it (a car's at weak_min_speed_mps or more, most of them clear of occluding edges).
  bool LongWeakRun(const State& s, std::int64_t push) const;
  bool Clipped(const State& s) const;  // its confirming blobs all touch the image border
  double Gate(const State& s) const;  // its class's gate (a single detection's: its own class's)
  // How far from its prediction dt after its last detection a detection may join it: the gate, plus what the
  // fastest mover of its class covers for a single detection, or plus gate_per_step of its step once confirmed.
  double PairingGate(const State& s, const Eigen::Vector2d& velocity, double dt) const;
  // The ground plane's height under its hits from `first` on (median) when they stand parallax_min_height_m or
  // more above it, for the parallax_ground_m test; NaN when they do not, or the test is off.
  double ElevatedGround(const State& s, std::size_t first) const;
  TrackOptions options_;
  ClassThresholds thresholds_;
  std::int64_t next_id_ = 0, next_uid_ = 0, pushes_ = 0;
  bool ending_ = false;
  std::vector<State> live_;
  std::vector<std::vector<Hit>> recent_;  // the latest frames' detections, oldest first (one entry per Push)
  std::vector<std::pair<std::int64_t, double>> recent_frames_;  // those frames' ids and times
  std::vector<State> ended_confirmed_;
  struct Candidate {
    std::int64_t track = 0;
    double time_s = 0;               // when it was fitted last
    std::vector<std::int64_t> uids;  // its detections, sorted
    StaticPoint fit;
  };
  std::vector<Candidate> candidates_;       // the latest fit of each candidate track (the last 512)
  struct Cluster {
    Eigen::Vector2d at = Eigen::Vector2d::Zero();  // where the first two of its features met (x, y)
    std::vector<Candidate> features;                // the distinct tracks (no shared detection) paired there, the latest 64
    int known_features = 0;                         // AddKnownStructure: its features then (a structure from the start)
    double known_min_height_m = 0, known_max_height_m = 0;
    bool IsStructure(int min_tracks) const { return known_features > 0 || int(features.size()) >= min_tracks; }
  };
  std::vector<Cluster> clusters_;  // a vertical structure once it holds structure_min_tracks features (at most 256)
  std::vector<State> ended_unconfirmed_;  // recently ended, unconfirmed tracks of 3+ detections: a mover's
                                          // track broken by a jump of its blob, which a later confirmed track may continue
  // The recently ended track (index in ended_unconfirmed_) that `s` continues: its line reaches s's
  // first detection at a similar velocity (or, after a turn, its last detection is within the ground a
  // similar speed covers), and no confirmed track (`claimed` detections) holds any of its detections.
  // -1 when none.
  std::ptrdiff_t Predecessor(const State& s, const std::set<std::int64_t>& claimed) const;
  // The confirmed track that `s` continues after a turn or an occlusion: its last detection 1 to
  // max_missed_frames + 3 frames before s's first, s's start within the ground either could cover in
  // between (plus two gates), at a similar speed, of the same class. {live_ index, -1}, {-1,
  // ended_confirmed_ index}, or {-1, -1} when none.
  std::pair<std::ptrdiff_t, std::ptrdiff_t> Continued(const State& s) const;
  // At confirmation: for each recent frame on which `s` has no detection, from max_missed_frames + 1
  // frames before its first one on, the detection closest to s's fitted line within its gate that no
  // confirmed track (`claimed`) holds: a mover's first detections that a rival hypothesis took, or that
  // strayed from the line on the second frame.
  std::vector<Hit> Retrodicted(const State& s, const std::set<std::int64_t>& claimed) const;
  // How many of s's latest unreported hits before hits[end] it had already advanced on (report_onset):
  // walking back, each hit that the next one is min_speed_mps or more ahead of along the track's way.
  std::size_t OnsetHits(const State& s, std::size_t end, std::int64_t oldest_push) const;
  // pull_away: of the unreported hits before hits[end] (back to oldest_push), where a car stood (their median),
  // the first since it left its stop, from rest at a constant acceleration, to be where `moving`'s latest
  // detection is at the speed of its latest positions; `end` when that does not fit (behind its stop, off
  // its way, too slow, too long or hard a start).
  std::size_t SinceDeparture(const std::vector<Hit>& hits, std::size_t end, std::int64_t oldest_push, const State& moving) const;
  // Marks `report` (hits of s) reported and returns them as s's detections, each missed frame between two
  // of s's reported hits (fill_gaps) as an interpolated one, in frame order; `before`: the track s
  // continues (a turn, an occlusion), whose last detection is the one before s's first.
  std::vector<Detection> Report(State* s, const std::vector<Hit>& report, const std::string& cls, const State* before = nullptr) const;
};

}  // namespace wami
