#include "wami/detect/track.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <map>
#include <random>
#include <set>

#include "wami/core/error.h"
#include "wami/detect/detect.h"

namespace wami {
namespace {

Detection At(std::int64_t frame, double x, double y, const char* cls = "vehicle", double score = 20) {
  Detection d;
  d.frame = frame, d.world = Eigen::Vector3d(x, y, 0), d.cls = cls, d.score = score;
  return d;
}

// 2 Hz frames over a 300 m square: a car at 10 m/s (its blobs sized like dismounts every other frame,
// and missed on frame 5), a walker at 1.2 m/s, a parked car's change jittering by 0.3 m, and 60 clutter
// blobs a frame at random places.
struct Scene {
  std::vector<Detection> detections;
  std::map<std::int64_t, double> times;
  static constexpr int kFrames = 12;
  Scene() {
    std::mt19937 rng(7);
    std::uniform_real_distribution<double> where(0, 300), jitter(-0.3, 0.3);
    for (int k = 0; k < kFrames; ++k) {
      const double t = 100 + 0.5 * k;
      times[k] = t;
      if (k != 5) detections.push_back(At(k, 20 + 10 * (t - 100) + jitter(rng), 150 + jitter(rng), k % 2 ? "dismount" : "vehicle"));
      detections.push_back(At(k, 200 + jitter(rng) * 0.3, 50 + 1.2 * (t - 100) + jitter(rng) * 0.3, "dismount"));
      detections.push_back(At(k, 250 + jitter(rng), 250 + jitter(rng)));
      for (int n = 0; n < 60; ++n) detections.push_back(At(k, where(rng), where(rng), n % 2 ? "vehicle" : "dismount", 12));
    }
  }
};

bool IsCar(const Detection& d) { return std::abs(d.world.y() - 150) < 1 && d.world.x() < 150; }
bool IsWalker(const Detection& d) { return std::abs(d.world.x() - 200) < 1 && d.world.y() > 49 && d.world.y() < 58; }

TEST(Track, ConfirmsTheMoversAndNothingElse) {
  const Scene s;
  std::vector<Track> tracks;
  DetectOptions o;
  o.stationary_lookback_s = 0;  // the tracker alone
  const std::vector<Detection> out = ConfirmMovers(o, s.detections, s.times, &tracks);
  int car = 0, walker = 0, other = 0;
  std::set<std::int64_t> car_tracks;
  for (const Detection& d : out) {
    if (IsCar(d)) {
      ++car, car_tracks.insert(d.track);
      EXPECT_EQ(d.cls, "vehicle");  // 10 m/s: no dismount, whatever its blobs look like
    } else if (IsWalker(d)) {
      ++walker;
      EXPECT_EQ(d.cls, "dismount");
    } else {
      ++other;
    }
    EXPECT_GE(d.track, 0);
  }
  // Every detection of both, the first ones included (reported when their track is confirmed), and the
  // car's missed frame, interpolated; no parked car, and of the 720 clutter blobs at most about 1 % on a
  // chance straight line (this seed makes one such track, of 4 blobs 1 s apart).
  EXPECT_EQ(car, Scene::kFrames);
  EXPECT_EQ(walker, Scene::kFrames);
  EXPECT_EQ(car_tracks.size(), 1u);
  EXPECT_LE(other, 8);
  ASSERT_GE(tracks.size(), 2u);
  bool found_car = false;
  for (const Track& t : tracks)
    if (t.id == *car_tracks.begin()) {
      found_car = true;
      EXPECT_NEAR(t.speed_mps, 10, 0.3);
      EXPECT_NEAR(t.heading_deg, 90, 2);  // east
      EXPECT_EQ(t.frames.size(), std::size_t(Scene::kFrames - 1));  // its detections, not the interpolated frame
    }
  EXPECT_TRUE(found_car);
}

TEST(Track, StreamingReportsAMoverOnceItsTrackIsConfirmed) {
  MoverTracker tracker({});
  std::size_t reported = 0;
  for (int k = 0; k < 7; ++k) {
    const std::vector<Detection> r = tracker.Push(k, 0.5 * k, {At(k, 10.0 * k, 0)});
    if (k < 4) {
      EXPECT_TRUE(r.empty()) << k;
    } else if (k == 4) {
      EXPECT_EQ(r.size(), 5u);  // frames 0 to 4 at once
    } else {
      EXPECT_EQ(r.size(), 1u);
    }
    reported += r.size();
  }
  EXPECT_EQ(reported, 7u);
}

TEST(Track, ATrackConfirmedLateReportsItsFirstDetections) {
  // A car at 10 m/s missed on frame 4: no five detections in five frames until frame 9, when the
  // latest eight reach back to frame 1 only. Frame 0 moves with them, so it is reported too. (Without
  // the slack a fast track has, which would confirm it on frame 5.)
  TrackOptions no_slack;
  no_slack.fast_slack_mps = 0;
  MoverTracker tracker(no_slack);
  std::set<std::int64_t> frames;
  for (int k = 0; k < 12; ++k) {
    if (k == 4) {
      EXPECT_TRUE(tracker.Push(k, 0.5 * k, {}).empty());
      continue;
    }
    const std::vector<Detection> r = tracker.Push(k, 0.5 * k, {At(k, 5.0 * k, 0)});
    EXPECT_EQ(r.empty(), k < 9) << k;
    for (const Detection& d : r) {
      EXPECT_LE(k - d.frame, MoverTracker::MaxReportDelayFrames(no_slack)) << d.frame;
      frames.insert(d.frame);
    }
  }
  EXPECT_EQ(frames.size(), 12u);  // frame 4 too: interpolated (track.fill_gaps)
  EXPECT_EQ(frames.count(0), 1u);
  // A car that stood for eight frames before it drove off: its standing detections are no mover's.
  MoverTracker parked({});
  std::set<std::int64_t> reported;
  for (int k = 0; k < 16; ++k)
    for (const Detection& d : parked.Push(k, 0.5 * k, {At(k, k < 8 ? 0.0 : 5.0 * (k - 7), 0)})) reported.insert(d.frame);
  ASSERT_FALSE(reported.empty());
  EXPECT_GE(*reported.begin(), 7);
}

// A car at 10 m/s whose blob is missed on frames 7 and 8 (max_missed_frames): its track reports those
// frames on the straight line between its detections on frames 6 and 9, marked interpolated, with
// pixels interpolated too; not with fill_gaps off. Missed on frames 7-9 its track ends, and the track that
// continues it from frame 10 fills them the same way; missed on 7-11 (a new track, too late to continue
// it), nothing is filled.
TEST(Track, AConfirmedTrackReportsTheFramesItMissedOnItsLine) {
  auto run = [](const TrackOptions& o, std::set<std::int64_t> missed) {
    MoverTracker tracker(o);
    std::map<std::int64_t, Detection> out;
    for (int k = 0; k < 14; ++k) {
      Detection d = At(k, 5.0 * k, 0, "vehicle", 20 + k);
      d.u = 100 + 8.0 * k, d.v = 50;
      for (const Detection& r : tracker.Push(k, 0.5 * k, missed.count(k) ? std::vector<Detection>{} : std::vector<Detection>{d})) {
        EXPECT_TRUE(out.emplace(r.frame, r).second) << "frame " << r.frame << " reported twice";
        EXPECT_LE(k - r.frame, MoverTracker::MaxReportDelayFrames(o)) << r.frame;
      }
    }
    return out;
  };
  const std::map<std::int64_t, Detection> filled = run({}, {7, 8});
  ASSERT_EQ(filled.size(), 14u);
  for (const auto& [frame, d] : filled) {
    EXPECT_EQ(d.interpolated, frame == 7 || frame == 8) << frame;
    EXPECT_NEAR(d.world.x(), 5.0 * double(frame), 1e-9) << frame;
    EXPECT_NEAR(d.u, 100 + 8.0 * double(frame), 1e-9) << frame;
    EXPECT_EQ(d.track, filled.at(0).track);
  }
  EXPECT_DOUBLE_EQ(filled.at(7).score, 26);  // the weaker of the two detections it lies between
  TrackOptions off;
  off.fill_gaps = false;
  const std::map<std::int64_t, Detection> plain = run(off, {7, 8});
  EXPECT_EQ(plain.size(), 12u);
  EXPECT_FALSE(plain.count(7) || plain.count(8));
  const std::map<std::int64_t, Detection> continued = run({}, {7, 8, 9});
  ASSERT_EQ(continued.size(), 14u);
  for (const auto& [frame, d] : continued) {
    EXPECT_EQ(d.interpolated, frame >= 7 && frame <= 9) << frame;
    EXPECT_NEAR(d.world.x(), 5.0 * double(frame), 1e-9) << frame;
    EXPECT_EQ(d.track, continued.at(0).track);
  }
  for (const auto& [frame, d] : run({}, {7, 8, 9, 10, 11})) EXPECT_FALSE(d.interpolated) << frame;
}

// A car at 10 m/s east turns north at (50, 0) on frame 10. Missed there, its track cannot follow the
// turn, and a new track continues it from frame 11 (track.continue_hits) under the same id: frame 10 is
// reported at the midpoint between the two tracks' detections. Missed on frames 10 and 11 it is not: a
// chord across a turn over two frames cuts the corner by metres.
TEST(Track, AMissedFrameAtATurnIsFilledAcrossTheContinuationButTwoAreNot) {
  auto where = [](int k) { return k <= 10 ? Eigen::Vector2d(5.0 * k, 0) : Eigen::Vector2d(50, 5.0 * (k - 10)); };
  auto run = [&](std::set<int> missed) {
    MoverTracker tracker({});
    std::map<std::int64_t, Detection> out;
    for (int k = 0; k < 18; ++k) {
      std::vector<Detection> frame;
      if (!missed.count(k)) frame.push_back(At(k, where(k).x(), where(k).y()));
      for (const Detection& r : tracker.Push(k, 0.5 * k, frame)) EXPECT_TRUE(out.emplace(r.frame, r).second) << r.frame;
    }
    return out;
  };
  const std::map<std::int64_t, Detection> one = run({10});
  ASSERT_EQ(one.size(), 18u);
  ASSERT_TRUE(one.at(10).interpolated);
  EXPECT_NEAR(one.at(10).world.x(), 47.5, 1e-9);
  EXPECT_NEAR(one.at(10).world.y(), 2.5, 1e-9);
  for (const auto& [frame, d] : one) EXPECT_EQ(d.track, one.at(0).track) << frame;
  const std::map<std::int64_t, Detection> two = run({10, 11});
  EXPECT_EQ(two.size(), 16u);
  EXPECT_FALSE(two.count(10) || two.count(11));
}

// A car at 5 m/s stops dead on frame 9, stands until frame 24 and pulls away at 2 m/s^2 from t = 12.1 s
// (between frames 24 and 25). Standing, it is not reported (after the moving test's lag); pulling away,
// the frames before the moving test passes again on which it had already advanced are reported too:
// from frame 25 (0.16 m out, 0.65 m behind frame 26), not frame 24 (0.16 m behind frame 25, under
// min_speed_mps x 0.5 s).
TEST(Track, AMoverPullingAwayFromAStopReportsTheFramesItAdvancedOn) {
  auto where = [](int k) {
    const double t = 0.5 * k;
    if (k <= 9) return 2.5 * k;
    return 22.5 + (t > 12.1 ? (t - 12.1) * (t - 12.1) : 0.0);
  };
  auto run = [&](const TrackOptions& o) {
    MoverTracker tracker(o);
    std::set<std::int64_t> frames, tracks;
    for (int k = 0; k < 40; ++k)
      for (const Detection& r : tracker.Push(k, 0.5 * k, {At(k, where(k), 0)})) frames.insert(r.frame), tracks.insert(r.track);
    EXPECT_EQ(tracks.size(), 1u);
    return frames;
  };
  const std::set<std::int64_t> onset = run({});
  for (int k = 15; k <= 24; ++k) EXPECT_EQ(onset.count(k), 0u) << k;
  for (int k = 25; k < 40; ++k) EXPECT_EQ(onset.count(k), 1u) << k;
  TrackOptions off;
  off.report_onset = false;
  const std::set<std::int64_t> late = run(off);
  EXPECT_EQ(late.count(25), 0u);
  EXPECT_EQ(late.count(26), 0u);
  EXPECT_EQ(late.count(39), 1u);
}

// A car at 12 m/s east, missed on frame 4, passes 1.5 m from a stopped car, which pulls away north just
// as the passing car's track is confirmed (frame 9). The confirmation looks for the passing car's frame 4
// along its line and must not take the stopped car's detection there: that would end the stopped car's
// track (it would share a mover's detection) and its pull-away would start a new track, its standing
// past lost.
TEST(Track, AConfirmationDoesNotTakeALongStandingTracksDetection) {
  MoverTracker tracker({});
  std::vector<Detection> reported;
  for (int k = 0; k < 20; ++k) {
    const double t = 0.5 * k;
    std::vector<Detection> frame;
    if (k != 4) frame.push_back(At(k, 6.0 * (k - 4), 0));
    frame.push_back(At(k, 0, 1.5 + (t > 4.45 ? (t - 4.45) * (t - 4.45) : 0.0)));
    for (const Detection& r : tracker.Push(k, t, frame)) reported.push_back(r);
  }
  bool standing_past = false;
  for (const Track& tr : tracker.ConfirmedTracks())
    if (std::abs(tr.points.front().x()) < 1e-9 && tr.points.back().y() > 10) standing_past = tr.frames.front() <= 8;
  EXPECT_TRUE(standing_past);
  // The passing car's frame 4: its interpolated position on its line, not the stopped car's blob.
  const auto at4 = std::find_if(reported.begin(), reported.end(), [](const Detection& d) { return d.frame == 4 && d.world.y() < 1; });
  ASSERT_NE(at4, reported.end());
  EXPECT_TRUE(at4->interpolated);
}

TEST(Track, AWeakBlobExtendsAConfirmedTrackAndStartsOneOnlyForALongRun) {
  // A car at 10 m/s whose blob scores under the threshold on frames 6-9 (marked weak by the detector):
  // its track carries on through them and reports them.
  MoverTracker tracker({});
  std::set<std::int64_t> frames, tracks;
  for (int k = 0; k < 14; ++k) {
    Detection d = At(k, 5.0 * k, 0);
    d.weak = k >= 6 && k <= 9;
    for (const Detection& r : tracker.Push(k, 0.5 * k, {d})) frames.insert(r.frame), tracks.insert(r.track);
  }
  EXPECT_EQ(frames.size(), 14u);
  EXPECT_EQ(tracks.size(), 1u);
  // Without the weak blobs the track breaks for 4 frames, more than max_missed_frames: its continuation
  // reports them only as interpolated positions.
  MoverTracker without({});
  std::set<std::int64_t> kept;
  for (int k = 0; k < 14; ++k)
    for (const Detection& r : without.Push(k, 0.5 * k, k >= 6 && k <= 9 ? std::vector<Detection>{} : std::vector<Detection>{At(k, 5.0 * k, 0)}))
      if (!r.interpolated) kept.insert(r.frame);
  EXPECT_EQ(kept.size(), 10u);
  // A car seen only by weak blobs (a faint car on a road of its own grey) is reported once its track has
  // weak_confirm_hits (8) of them on consecutive frames, from its first; not with that off, nor untracked.
  const auto weak_run = [](const TrackOptions& o, double speed_mps, const char* cls, int gap_every) {
    MoverTracker t(o);
    std::map<std::int64_t, std::int64_t> reported_on;  // frame -> the frame that reported it
    for (int k = 0; k < 14; ++k) {
      if (gap_every > 0 && k % gap_every == gap_every - 1) {
        t.Push(k, 0.5 * k, {});
        continue;
      }
      Detection d = At(k, 0.5 * speed_mps * k, 0, cls);
      d.weak = true;
      for (const Detection& r : t.Push(k, 0.5 * k, {d})) reported_on[r.frame] = k;
    }
    return reported_on;
  };
  const std::map<std::int64_t, std::int64_t> car = weak_run({}, 10, "vehicle", 0);
  ASSERT_EQ(car.size(), 14u);
  for (const auto& [frame, on] : car) EXPECT_EQ(on, std::max<std::int64_t>(frame, 7)) << frame;
  TrackOptions off;
  off.weak_confirm_hits = 0;
  EXPECT_TRUE(weak_run(off, 10, "vehicle", 0).empty());
  TrackOptions untracked;
  untracked.enabled = false;
  EXPECT_TRUE(weak_run(untracked, 10, "vehicle", 0).empty());
  // A missed frame every 7: never 8 in a row.
  EXPECT_TRUE(weak_run({}, 10, "vehicle", 7).empty());
  // A car's weak track slower than weak_min_speed_mps (the creeping change of a car coming out from behind
  // a building, an unmodelled structure's slow parallax) is not reported; a walker's at walking speed is.
  EXPECT_TRUE(weak_run({}, 1.5, "vehicle", 0).empty());
  EXPECT_EQ(weak_run({}, 1.5, "dismount", 0).size(), 14u);
}

// With a lower dismount threshold (12 against 20), a dismount's blob scoring 14 is no weak detection, but
// it is for a car's track: it neither confirms one nor, under the car's weak floor (10), extends one.
TEST(Track, ADismountsBlobUnderTheVehicleThresholdIsWeakForACarsTrack) {
  const ClassThresholds thresholds{20, 12};
  const auto car = [](int k, double score) { return At(k, 5.0 * k, 0, score < 20 ? "dismount" : "vehicle", score); };
  // A car at 10 m/s whose blobs on frames 2 and 3 are dismount-sized, scoring 14: its five confirming
  // frames hold only three car-strong blobs.
  const auto frames = [&](const ClassThresholds& t, double faint) {
    MoverTracker tracker({}, t);
    std::set<std::int64_t> out;
    for (int k = 0; k < 5; ++k)
      for (const Detection& r : tracker.Push(k, 0.5 * k, {car(k, k == 2 || k == 3 ? faint : 40)})) out.insert(r.frame);
    return out.size();
  };
  EXPECT_EQ(frames({}, 14), 5u);  // thresholds unknown: confirmed on frame 4
  EXPECT_EQ(frames(thresholds, 14), 0u);
  EXPECT_EQ(frames(thresholds, 20), 5u);
  // Once confirmed, the car's track takes a 14 on frames 6-9 (weak for it, above its weak floor of 10),
  // but not an 8 (above the dismount's weak floor of 6, under the car's): it ends there, and its
  // continuation from frame 10 on does not take them back either (it fills those frames with
  // interpolated positions only).
  const auto later = [&](double faint) {
    MoverTracker tracker({}, thresholds);
    std::set<std::int64_t> out;
    for (int k = 0; k < 14; ++k) {
      Detection d = car(k, k >= 6 && k <= 9 ? faint : 40);
      d.weak = d.score < 12;
      for (const Detection& r : tracker.Push(k, 0.5 * k, {d}))
        if (!r.interpolated) out.insert(r.frame);
    }
    return out;
  };
  EXPECT_EQ(later(14).size(), 14u);
  const std::set<std::int64_t> broken = later(8);
  EXPECT_FALSE(broken.count(6) || broken.count(7) || broken.count(8) || broken.count(9));
}

TEST(Track, AGuidedDetectionExtendsItsOwnConfirmedTrackOnly) {
  // A car at 10 m/s, confirmed on frame 4; from frame 6 on it has no blob, only what a guided search found
  // where its track expected it (weak, scoring 7: under the weak floor of a blob). Its own track takes
  // that; one made for another track is not taken, nor does one start a track.
  TrackOptions o;
  o.guided_max_run = 3;
  MoverTracker tracker(o, ClassThresholds{20, 20});
  const auto guided = [](int k, double x, std::int64_t for_track) {
    Detection d = At(k, x, 0, "vehicle", 7);
    d.weak = true, d.for_track = for_track;
    return d;
  };
  std::set<std::int64_t> frames;
  std::int64_t id = -1;
  for (int k = 0; k < 6; ++k)
    for (const Detection& r : tracker.Push(k, 0.5 * k, {At(k, 5.0 * k, 0, "vehicle", 40)})) frames.insert(r.frame), id = r.track;
  ASSERT_EQ(frames.size(), 6u);
  std::vector<TrackPrediction> p = tracker.Predictions(3.0);
  ASSERT_EQ(p.size(), 1u);
  EXPECT_EQ(p[0].track, id);
  EXPECT_EQ(p[0].cls, "vehicle");
  EXPECT_NEAR(p[0].world.x(), 30.0, 0.2);
  EXPECT_NEAR(p[0].velocity.x(), 10.0, 0.2);
  EXPECT_GT(p[0].gate_m, o.vehicle_gate_m);  // grown by its step
  // Another track's guided detection on the car's line, and one for a track that does not exist.
  std::vector<Detection> r = tracker.Push(6, 3.0, {guided(6, 30.2, id + 1000), At(6, 200, 200, "vehicle", 7)});
  EXPECT_TRUE(r.empty());
  r = tracker.Push(7, 3.5, {guided(7, 35.1, id)});
  // The car's own: taken, and the missed frame 6 between it and frame 5 is filled.
  ASSERT_EQ(r.size(), 2u);
  for (const Detection& d : r) EXPECT_EQ(d.track, id);
  EXPECT_TRUE(std::any_of(r.begin(), r.end(), [](const Detection& d) { return d.frame == 7 && d.for_track >= 0 && !d.interpolated; }));
  // The filled frame 6 is the track's interpolation, not a guided detection of its own.
  EXPECT_TRUE(std::any_of(r.begin(), r.end(), [](const Detection& d) { return d.frame == 6 && d.interpolated && d.for_track < 0; }));
  // At most guided_max_run guided detections in a row: then the track is no longer searched for.
  for (int k = 8; k < 10; ++k) {
    ASSERT_EQ(tracker.Predictions(0.5 * k).size(), 1u) << k;
    EXPECT_EQ(tracker.Push(k, 0.5 * k, {guided(k, 5.0 * k, id)}).size(), 1u) << k;
  }
  EXPECT_TRUE(tracker.Predictions(5.0).empty());
  TrackOptions off;
  off.guided_snr = 0;
  MoverTracker quiet(off);
  for (int k = 0; k < 6; ++k) quiet.Push(k, 0.5 * k, {At(k, 5.0 * k, 0, "vehicle", 40)});
  EXPECT_TRUE(quiet.Predictions(3.0).empty());
}

TEST(Track, AFastTrackOneDetectionShortIsConfirmedOnTheStreamsLastFrame) {
  // A car comes into view on the stream's frame 6 of 10: four detections when the data ends. Told that
  // frame 9 is the last, the tracker confirms it there (end_confirm_hits 4) and reports all four; a walker
  // likewise seen (1.5 m/s, under end_min_speed_mps) is not, nor is the car when the end is not announced
  // or with the rule off (end_confirm_hits = confirm_hits).
  const auto run = [](const TrackOptions& o, double speed_mps, bool announce) {
    MoverTracker t(o);
    std::set<std::int64_t> frames;
    for (int k = 0; k < 10; ++k) {
      if (announce && k == 9) t.StreamEndsWithNextPush();
      std::vector<Detection> d;
      if (k >= 6) d.push_back(At(k, 0.5 * speed_mps * k, 0));
      for (const Detection& r : t.Push(k, 0.5 * k, d)) frames.insert(r.frame);
    }
    return frames;
  };
  EXPECT_EQ(run({}, 12, true), (std::set<std::int64_t>{6, 7, 8, 9}));
  EXPECT_TRUE(run({}, 12, false).empty());
  EXPECT_TRUE(run({}, 1.5, true).empty());
  TrackOptions off;
  off.end_confirm_hits = off.confirm_hits;
  EXPECT_TRUE(run(off, 12, true).empty());
}

TEST(Track, ACarMovingOffOnTheStreamsLastFramesIsReported) {
  // A car at 8 m/s brakes at 2 m/s^2 from t = 2 s to a stop at x = 32 (t = 6 s), stands until t = 13 s, and
  // moves off at 2 m/s^2 on the stream's last three frames (t = 13.5-14.5 s: 0.25, 1, 2.25 m on). Its window
  // of 8 positions never passes the moving test again, but told the end, its latest 4 advancing at over
  // end_standing_mps, it reports them; not when the end is not announced, nor with the rule off, nor for a
  // car whose blob only jitters by 0.2 m where it stands.
  const auto run = [](const TrackOptions& o, bool announce, bool moves_off) {
    MoverTracker t(o);
    std::set<std::int64_t> frames;
    for (int k = 0; k < 30; ++k) {
      if (announce && k == 29) t.StreamEndsWithNextPush();
      const double time = 0.5 * k;
      double x = time < 2 ? 8 * time : time < 6 ? 16 + 8 * (time - 2) - (time - 2) * (time - 2) : 32;
      if (moves_off && time > 13) x += (time - 13) * (time - 13);
      if (!moves_off && k >= 26) x += k % 2 ? 0.2 : -0.2;
      for (const Detection& r : t.Push(k, time, {At(k, x, 0, "vehicle", 60)})) frames.insert(r.frame);
    }
    return frames;
  };
  const std::set<std::int64_t> ends = run({}, true, true);
  EXPECT_TRUE(ends.count(29) && ends.count(28)) << ends.size();
  EXPECT_FALSE(ends.count(20));  // where it stood
  EXPECT_FALSE(run({}, false, true).count(29));
  TrackOptions off;
  off.end_standing_mps = 0;
  EXPECT_FALSE(run(off, true, true).count(29));
  EXPECT_FALSE(run({}, true, false).count(29));
  TrackOptions bad;
  bad.end_standing_mps = -1;
  EXPECT_THROW(bad.Check(), InvalidOption);
}

TEST(Track, ACarLeavingAStopReportsEveryFrameSinceItLeftThoughItsBlobLagged) {
  // A car at 8 m/s brakes at 2 m/s^2 from t = 2 s to a stop at x = 32 (t = 6 s), stands, and leaves at
  // t = 10 s at 1 m/s^2. For its first three frames off the stop (t = 10.5-11.5 s: 0.125, 0.5 and 1.125 m
  // on) its blob stays on the stop's change; then it is on the car. With pull_away all three are reported,
  // from the time a constant acceleration from rest puts its departure at; without, only the last (its blob
  // jumped on from there); none of those it stood on (t = 7-10 s) either way.
  const auto position = [](double t) {
    if (t <= 2) return 8 * t;
    if (t <= 6) return 16 + 8 * (t - 2) - (t - 2) * (t - 2);
    if (t <= 10) return 32.0;
    return 32 + 0.5 * (t - 10) * (t - 10);
  };
  const auto run = [&](const TrackOptions& o) {
    MoverTracker t(o);
    std::set<std::int64_t> frames;
    for (int k = 0; k < 36; ++k) {
      const double time = 0.5 * k;
      const double blob = k >= 21 && k <= 23 ? 32 : position(time);
      for (const Detection& r : t.Push(k, time, {At(k, blob, 0)})) frames.insert(r.frame);
    }
    return frames;
  };
  const std::set<std::int64_t> with = run({});
  for (int k : {21, 22, 23}) EXPECT_TRUE(with.count(k)) << k;
  for (int k = 14; k <= 20; ++k) EXPECT_FALSE(with.count(k)) << k;
  TrackOptions off;
  off.pull_away = false;
  const std::set<std::int64_t> without = run(off);
  EXPECT_FALSE(without.count(21) || without.count(22));  // (23: its blob jumped onto the car from there)
  for (int k = 14; k <= 20; ++k) EXPECT_FALSE(without.count(k)) << k;
}

TEST(Track, ALongTrackKeepsItsWholePath) {
  MoverTracker tracker({});
  std::size_t reported = 0;
  for (int k = 0; k < 500; ++k) reported += tracker.Push(k, 0.5 * k, {At(k, 2.0 * k, 0, "dismount"), At(k, -50, -50)}).size();
  EXPECT_EQ(reported, 500u);
  const std::vector<Track> tracks = tracker.ConfirmedTracks();
  ASSERT_EQ(tracks.size(), 1u);
  EXPECT_EQ(tracks[0].frames.size(), 500u);
  EXPECT_EQ(tracks[0].frames.front(), 0);
  EXPECT_EQ(tracks[0].frames.back(), 499);
  EXPECT_NEAR(tracks[0].speed_mps, 4.0, 1e-9);
  EXPECT_EQ(tracks[0].cls, "vehicle");  // 4 m/s: faster than anyone walks
  EXPECT_NEAR(tracks[0].mean_score, 20, 1e-9);
}

TEST(Track, ATrackBrokenByAJumpOfTheBlobIsTakenBackIn) {
  // A car at 4 m/s whose blob jumps 4.5 m ahead from frame 4 on (its shadow, an occlusion): the first
  // track ends unconfirmed after 4 frames, the second is confirmed and takes the first back in.
  MoverTracker tracker({});
  std::vector<Detection> all;
  for (int k = 0; k < 12; ++k) {
    const std::vector<Detection> r = tracker.Push(k, 0.5 * k, {At(k, 2.0 * k + (k >= 4 ? 4.5 : 0.0), 0)});
    for (const Detection& d : r) EXPECT_LE(k - d.frame, MoverTracker::MaxReportDelayFrames({})) << d.frame;
    all.insert(all.end(), r.begin(), r.end());
  }
  ASSERT_EQ(all.size(), 12u);
  std::set<std::int64_t> frames, tracks;
  for (const Detection& d : all) frames.insert(d.frame), tracks.insert(d.track);
  EXPECT_EQ(frames.size(), 12u);
  EXPECT_EQ(tracks.size(), 1u);
}

// A car at 10 m/s turns from north to east after four frames, before its track is confirmed: the
// track breaks there (the first frame east is 7 m off its line), and the track east, once confirmed,
// takes the four frames north back in.
TEST(Track, ATrackBrokenAtATurnBeforeItsConfirmationIsTakenBackIn) {
  MoverTracker tracker({});
  std::set<std::int64_t> frames, tracks;
  for (int k = 0; k < 12; ++k) {
    const Detection d = k < 4 ? At(k, 0, 5.0 * k) : At(k, 5.0 * (k - 3), 15);
    for (const Detection& r : tracker.Push(k, 0.5 * k, {d})) frames.insert(r.frame), tracks.insert(r.track);
  }
  EXPECT_EQ(frames.size(), 12u);
  EXPECT_EQ(tracks.size(), 1u);
}

// A car pulling away from a light at 5 m/s, its blob merged with a neighbour's on frame 10 (3 m off its
// line, out of the gate), goes on at 9.5 m/s (4.75 m a frame) for the four frames before it leaves the
// view: its continuation doubles the speed the confirmed track had, and is still the same car.
TEST(Track, ACarThatSpedUpContinuesItsTrack) {
  MoverTracker tracker({});
  std::set<std::int64_t> frames, tracks;
  for (int k = 0; k < 14; ++k) {
    const Detection d = k < 10 ? At(k, 2.5 * k, 0) : k == 10 ? At(k, 25, 3) : At(k, 25 + 4.75 * (k - 10), 0);
    for (const Detection& r : tracker.Push(k, 0.5 * k, {d}))
      if (r.frame != 10) frames.insert(r.frame), tracks.insert(r.track);
  }
  EXPECT_EQ(frames.size(), 13u);
  EXPECT_EQ(tracks.size(), 1u);
  // Pulling away it goes from 1.5 to 8 m/s by the time its track after the merge is continued (2 s
  // later), more than half the faster speed: what a car can gain in that time.
  const auto continued = [](double before, double after) {  // m/s before and after frame 10
    MoverTracker tracker({});
    std::set<std::int64_t> tracks;
    std::size_t n = 0;
    for (int k = 0; k < 14; ++k) {
      const double x = k < 10 ? 0.5 * before * k : 5.0 * before + 0.5 * after * (k - 10);
      for (const Detection& r : tracker.Push(k, 0.5 * k, {k == 10 ? At(k, x, 4) : At(k, x, 0)}))
        if (r.frame != 10) ++n, tracks.insert(r.track);
    }
    return std::make_pair(n, tracks.size());
  };
  EXPECT_EQ(continued(1.5, 8), std::make_pair(std::size_t(13), std::size_t(1)));
}

TEST(Track, ATurnContinuesTheTrackAfterContinueHits) {
  // A car at 12 m/s east turns north at frame 10 (its first step after the turn is 6 m off the line, out
  // of the gate), and the stream ends 4 frames later: too few for a new track's 5 hits, enough for a
  // track that continues a confirmed one. A second car that appears 60 m away at the same time, for as
  // long, is out of reach of the first and stays unconfirmed.
  auto run = [](const TrackOptions& o, std::set<std::int64_t>* tracks) {
    MoverTracker tracker(o);
    std::vector<Detection> all;
    for (int k = 0; k < 14; ++k) {
      std::vector<Detection> frame;
      if (k < 10) frame.push_back(At(k, 6.0 * k, 0));
      else frame.push_back(At(k, 60, 6.0 * (k - 9))), frame.push_back(At(k, 60, 60 + 6.0 * (k - 9)));
      const std::vector<Detection> r = tracker.Push(k, 0.5 * k, frame);
      for (const Detection& d : r) EXPECT_LE(k - d.frame, MoverTracker::MaxReportDelayFrames(o)) << d.frame;
      all.insert(all.end(), r.begin(), r.end());
    }
    for (const Detection& d : all) {
      EXPECT_LT(d.world.y(), 50) << "the far car, frame " << d.frame;
      if (tracks) tracks->insert(d.track);
    }
    if (tracks) {
      const std::vector<Track> confirmed = tracker.ConfirmedTracks();
      EXPECT_EQ(confirmed.size(), 1u);
      if (!confirmed.empty()) {
        EXPECT_EQ(confirmed[0].frames.size(), 14u);
      }
    }
    return all.size();
  };
  std::set<std::int64_t> tracks;
  EXPECT_EQ(run({}, &tracks), 14u);
  EXPECT_EQ(tracks.size(), 1u);  // one track through the turn
  TrackOptions without;
  without.continue_hits = without.confirm_hits;
  EXPECT_EQ(run(without, nullptr), 10u);
}

TEST(Track, AConfirmedTrackReportsItsFirstDetectionThatARivalHypothesisHeld) {
  // A car at 10 m/s whose first two blobs are 1.5 m behind and ahead of it: the pair they make predicts
  // the third 4.5 m off (out of the gate), so the track that is confirmed starts at frame 1, and the pair
  // that held frame 0 ends with it. Frame 0 lies 1.5 m from the confirmed track's line: reported too.
  MoverTracker tracker({});
  std::set<std::int64_t> frames;
  for (int k = 0; k < 10; ++k) {
    const double x = 5.0 * k + (k == 0 ? -1.5 : k == 1 ? 1.5 : 0.0);
    for (const Detection& d : tracker.Push(k, 0.5 * k, {At(k, x, 0), At(k, 200, 200)})) {
      EXPECT_LT(d.world.x(), 100) << d.frame;
      EXPECT_LE(k - d.frame, MoverTracker::MaxReportDelayFrames({})) << d.frame;
      frames.insert(d.frame);
    }
  }
  EXPECT_EQ(frames.size(), 10u);
  EXPECT_EQ(frames.count(0), 1u);
}

TEST(Track, AStraightLineWithGapsIsNoMover) {
  // What a chance alignment of clutter looks like: on a line, but found on only some frames.
  const std::set<int> found = {0, 2, 3, 5, 6, 8, 9, 11, 12, 14};
  auto frame = [&](int k) { return found.count(k) ? std::vector<Detection>{At(k, 10.0 * k, 0)} : std::vector<Detection>{}; };
  MoverTracker tracker({});
  for (int k = 0; k < 15; ++k) EXPECT_TRUE(tracker.Push(k, 0.5 * k, frame(k)).empty()) << k;
  TrackOptions lenient;
  lenient.confirm_frames = 8;  // 5 detections in 8 frames is enough for this one
  MoverTracker lenient_tracker(lenient);
  std::size_t reported = 0;
  for (int k = 0; k < 15; ++k) reported += lenient_tracker.Push(k, 0.5 * k, frame(k)).size();
  EXPECT_GT(reported, 0u);
}

TEST(Track, AStationaryChangeIsNoMover) {
  MoverTracker tracker({});
  std::mt19937 rng(3);
  std::normal_distribution<double> jitter(0, 0.25);
  for (int k = 0; k < 40; ++k) EXPECT_TRUE(tracker.Push(k, 0.5 * k, {At(k, 5 + jitter(rng), 5 + jitter(rng))}).empty()) << k;
}

TEST(Track, DisabledReportsEveryDetection) {
  DetectOptions o;
  o.track.enabled = false, o.stationary_lookback_s = 0;
  const Scene s;
  EXPECT_EQ(ConfirmMovers(o, s.detections, s.times).size(), s.detections.size());
}

// A walker at 1.5 m/s north, seen on frames 0-19, walks through a building's shadow (frames 20-39) and
// is seen again on frames 40-43 only: too few for a new track's 5 hits, enough for a track that starts on
// the lost one's line at its velocity (track.reacquire_s), under its id. Another walker at the same speed
// seen on those frames 5 m beside the line is not taken for it, nor is one there at twice the speed. A
// second walker that turned east at a corner on its last three frames before a shadow is taken back on its
// new line.
TEST(Track, AWalkerSeenAgainAfterAShadowOnItsLineContinuesItsTrack) {
  auto run = [](const TrackOptions& o) {
    MoverTracker tracker(o);
    std::map<std::int64_t, std::vector<Detection>> out;  // by track
    auto north = [](int k) { return Eigen::Vector2d(0, 0.75 * k); };
    auto turned = [](int k) { return k <= 16 ? Eigen::Vector2d(100, 0.75 * k) : Eigen::Vector2d(100 + 0.75 * (k - 16), 12); };
    for (int k = 0; k < 50; ++k) {
      std::vector<Detection> frame;
      const bool seen = k < 20 || (k >= 40 && k < 44);
      if (seen) {
        frame.push_back(At(k, north(k).x(), north(k).y(), "dismount"));
        frame.push_back(At(k, turned(k).x(), turned(k).y(), "dismount"));
      }
      if (k >= 40 && k < 44) {
        frame.push_back(At(k, 5, 0.75 * k, "dismount"));        // beside the line
        frame.push_back(At(k, -30, 30 + 1.5 * k, "dismount"));  // off it, and faster
      }
      for (const Detection& d : tracker.Push(k, 0.5 * k, frame)) out[d.track].push_back(d);
    }
    return out;
  };
  auto frames_at = [](const std::map<std::int64_t, std::vector<Detection>>& out, double x0, double x1) {
    std::map<std::int64_t, std::set<std::int64_t>> by_track;
    for (const auto& [track, ds] : out)
      for (const Detection& d : ds)
        if (d.world.x() >= x0 && d.world.x() <= x1) by_track[track].insert(d.frame);
    return by_track;
  };
  const auto out = run({});
  const auto walker = frames_at(out, -0.5, 0.5);
  ASSERT_EQ(walker.size(), 1u);  // one track, before and after the shadow
  const std::set<std::int64_t>& f = walker.begin()->second;
  EXPECT_EQ(f.size(), 24u);
  for (int k = 40; k < 44; ++k) EXPECT_EQ(f.count(k), 1u) << k;
  EXPECT_TRUE(frames_at(out, 4.5, 5.5).empty());
  EXPECT_TRUE(frames_at(out, -31, -29).empty());
  const auto corner = frames_at(out, 99.5, 200);
  ASSERT_EQ(corner.size(), 1u);
  EXPECT_EQ(corner.begin()->second.size(), 24u);
  TrackOptions off;
  off.reacquire_s = 0;
  const auto without = run(off);
  for (const auto& [track, ds] : without)
    for (const Detection& d : ds) EXPECT_LT(d.frame, 20) << d.world.transpose();
  // Lost for 10.5 s (frames 19 to 40), longer than reacquire_s: not taken back.
  TrackOptions short_memory;
  short_memory.reacquire_s = 9;
  for (const auto& [track, ds] : run(short_memory))
    for (const Detection& d : ds) EXPECT_LT(d.frame, 20) << d.world.transpose();
}

TEST(Track, EachBoundIsChecked) {
  auto bad = [](auto set) {
    TrackOptions o;
    set(o);
    EXPECT_THROW(o.Check(), InvalidOption);
  };
  EXPECT_NO_THROW(TrackOptions{}.Check());
  bad([](TrackOptions& o) { o.confirm_hits = 1; });
  bad([](TrackOptions& o) { o.max_missed_frames = -1; });
  bad([](TrackOptions& o) { o.confirm_frames = 3; });
  bad([](TrackOptions& o) { o.vehicle_gate_m = 0; });
  bad([](TrackOptions& o) { o.dismount_gate_m = 0; });
  bad([](TrackOptions& o) { o.vehicle_max_speed_mps = 0; });
  bad([](TrackOptions& o) { o.dismount_max_speed_mps = 40; });
  bad([](TrackOptions& o) { o.min_speed_mps = 5; });
  bad([](TrackOptions& o) { o.min_travel_m = -1; });
  bad([](TrackOptions& o) { o.fit_hits = 1; });
  bad([](TrackOptions& o) { o.continue_hits = 1; });
  bad([](TrackOptions& o) { o.continue_hits = 6; });
  bad([](TrackOptions& o) { o.reacquire_s = -1; });
  bad([](TrackOptions& o) { o.max_frame_interval_s = 0; });
  bad([](TrackOptions& o) { o.parallax_tolerance_m = -1; });
  bad([](TrackOptions& o) { o.parallax_min_height_m = 300; });
  bad([](TrackOptions& o) { o.parallax_min_area_m2 = -1; });
  bad([](TrackOptions& o) { o.parallax_ground_m = -1; });
  bad([](TrackOptions& o) { o.structure_tolerance_m = -1; });
  bad([](TrackOptions& o) { o.structure_radius_m = 0; });
  bad([](TrackOptions& o) { o.structure_height_gap_m = -1; });
  bad([](TrackOptions& o) { o.structure_min_tracks = 1; });
  bad([](TrackOptions& o) { o.structure_min_hits = 2; });
  bad([](TrackOptions& o) { o.weak_factor = 0; });
  bad([](TrackOptions& o) { o.weak_factor = 1.5; });
  bad([](TrackOptions& o) { o.fast_slack_mps = -1; });
  bad([](TrackOptions& o) { o.gate_per_step = -0.1; });
  bad([](TrackOptions& o) { o.gate_per_step = 1.5; });
  bad([](TrackOptions& o) { o.score_weight_m = -0.1; });
  bad([](TrackOptions& o) { o.recent_hits = 1; });
  bad([](TrackOptions& o) { o.recent_hits = 9; });
  TrackOptions off;
  off.recent_hits = 0;
  EXPECT_NO_THROW(off.Check());
}

// A blob cut by the image border moves with the border: a track of such blobs alone is not confirmed;
// one that enters the frame is, once a blob clears the border, with its earlier positions.
TEST(Track, ATrackOfBlobsCutByTheImageBorderIsConfirmedOnlyOnceOneClearsIt) {
  const auto run = [](const TrackOptions& o, int clipped_frames) {
    MoverTracker tracker(o);
    std::set<std::int64_t> frames;
    for (int k = 0; k < 10; ++k) {
      Detection d = At(k, 10.0 + 4.0 * k, 0);
      d.clipped = k < clipped_frames;
      for (const Detection& r : tracker.Push(k, 0.5 * k, {d})) frames.insert(r.frame);
    }
    return frames;
  };
  EXPECT_TRUE(run({}, 10).empty());  // along the border the whole time
  TrackOptions off;
  off.border_confirm = false;
  EXPECT_EQ(run(off, 10).size(), 10u);
  EXPECT_EQ(run({}, 6).size(), 10u);  // clears the border on frame 6: confirmed then, with frames 0-5
  EXPECT_EQ(run({}, 9).size(), 10u);  // on frame 9: its whole moving past with it
}

// A camera 2000 m up flying east at 40 m/s (2 Hz) sees, through each frame's ray, where a point hits
// the ground z = 0: the top of an unmodelled 100 m stack slides over the ground at about 2 m/s (a
// mover's speed), on the line of the camera's motion, and all its rays pass through the stack's top.
// A car at that speed across the camera's motion does not fit one static point; one along it at 10 m/s
// would need a structure 400 m tall.
TEST(Track, AnUnmodelledTallStructuresParallaxIsNoMover) {
  const auto eye = [](int k) { return Eigen::Vector3d(-600 + 20.0 * k, -1500, 2000); };
  const auto seen = [&](int k, const Eigen::Vector3d& p, const char* cls, bool with_eye) {
    const Eigen::Vector3d c = eye(k), d = p - c;
    Detection det = At(k, 0, 0, cls);
    det.area_m2 = std::string(cls) == "vehicle" ? 12 : 2.5;  // a walker's blob with its shadow: under parallax_min_area_m2
    det.world = c + (-c.z() / d.z()) * d;  // the ray's hit on the ground
    if (with_eye) det.eye = c;
    return det;
  };
  const auto run = [&](const TrackOptions& o, const auto& where, const char* cls, bool with_eye = true) {
    MoverTracker tracker(o);
    std::size_t reported = 0;
    for (int k = 0; k < 12; ++k) reported += tracker.Push(k, 0.5 * k, {seen(k, where(k), cls, with_eye)}).size();
    return reported;
  };
  const auto stack_top = [](int) { return Eigen::Vector3d(100, 50, 100); };
  TrackOptions off;
  off.parallax_tolerance_m = 0;
  ASSERT_GT(run(off, stack_top, "vehicle"), 0u);  // without the rule it passes for a mover
  EXPECT_EQ(run({}, stack_top, "vehicle"), 0u);
  // Small blobs are not tested: a walker along the camera's motion fits a static point as well.
  EXPECT_GT(run({}, stack_top, "dismount"), 0u);
  const auto across = [](int k) { return Eigen::Vector3d(100, 50 + 1.0 * k, 0); };  // 2 m/s north
  EXPECT_GT(run({}, across, "vehicle"), 0u);
  const auto along = [](int k) { return Eigen::Vector3d(100 + 5.0 * k, 50, 0); };  // 10 m/s east
  EXPECT_GT(run({}, along, "vehicle"), 0u);
  // Without camera centres (detections read back from a CSV) nothing is tested.
  EXPECT_GT(run({}, stack_top, "vehicle", false), 0u);
}

// A model surface standing 40 m above the ground where there is none (a roof edge the reconstruction
// fattened over the street): a static mark on the ground is seen where its ray meets that surface, and
// slides over it at about 1.4 m/s as the camera moves, a walker's speed and size. Its rays meet at the
// ground plane. A walker on the roof, walking the other way, fits a point far below the ground; so does
// one on the street walking against the camera's motion (and it stands at the ground, not 40 m above it).
TEST(Track, TheGroundSeenThroughAModelSurfaceThatIsNotThereIsNoMover) {
  const auto eye = [](int k) { return Eigen::Vector3d(-600 + 35.0 * k, -1500, 2000); };  // 70 m/s
  const auto on_surface = [&](int k, const Eigen::Vector3d& p, double surface_z, double ground_z) {
    const Eigen::Vector3d c = eye(k), d = p - c;
    Detection det = At(k, 0, 0, "dismount");
    det.area_m2 = 1;
    det.world = c + ((surface_z - c.z()) / d.z()) * d;  // the ray's hit on the surface
    det.eye = c, det.ground_z = ground_z;
    return det;
  };
  const auto run = [&](const TrackOptions& o, const auto& detection) {
    MoverTracker tracker(o);
    std::size_t reported = 0;
    for (int k = 0; k < 12; ++k) reported += tracker.Push(k, 0.5 * k, {detection(k)}).size();
    return reported;
  };
  const auto mark = [&](int k) { return on_surface(k, Eigen::Vector3d(100, 50, 0), 40, 0); };
  TrackOptions off;
  off.parallax_ground_m = 0;
  ASSERT_GT(run(off, mark), 0u);  // without the rule it passes for a walker
  EXPECT_EQ(run({}, mark), 0u);
  // The ground plane unknown (NaN), or the surface at the ground: nothing is tested.
  EXPECT_GT(run({}, [&](int k) { return on_surface(k, Eigen::Vector3d(100, 50, 0), 40, NAN); }), 0u);
  // A walker on the roof at 1.5 m/s west: its rays meet about 90 m below the ground.
  EXPECT_GT(run({}, [&](int k) { return on_surface(k, Eigen::Vector3d(100 - 0.75 * k, 50, 40), 40, 0); }), 0u);
  // A walker on the street at 1.5 m/s west: it fits a point about 40 m below the ground, but stands on it.
  EXPECT_GT(run({}, [&](int k) { return on_surface(k, Eigen::Vector3d(100 - 0.75 * k, 50, 0), 0, 0); }), 0u);
}

// The same camera sees three bands of an unmodelled stack, 30, 60 and 90 m up, as walker-sized blobs
// (under parallax_min_area_m2, so each alone passes the static-point test unseen): three tracks whose
// rays meet at three points on one vertical line, which is a structure, not three movers. A walker moving along
// the camera's motion at the parallax speed of a point 60 m up fits a static point too; the two
// fragments of its track (the walker hidden for three frames) meet at one height, and stay movers.
TEST(Track, FeaturesAtDifferentHeightsOnOneVerticalLineAreAStructuresParallax) {
  const auto eye = [](int k) { return Eigen::Vector3d(-600 + 20.0 * k, -1500, 2000); };
  const auto seen = [&](int k, const Eigen::Vector3d& p) {
    const Eigen::Vector3d c = eye(k), d = p - c;
    Detection det = At(k, 0, 0, "dismount");
    det.area_m2 = 2.5;
    det.world = c + (-c.z() / d.z()) * d;
    det.eye = c;
    return det;
  };
  const auto run = [&](const TrackOptions& o, const std::vector<Eigen::Vector3d>& points, const std::set<int>& hidden = {}) {
    MoverTracker tracker(o);
    std::size_t reported = 0;
    for (int k = 0; k < 16; ++k) {
      std::vector<Detection> dets;
      if (!hidden.count(k))
        for (const Eigen::Vector3d& p : points) dets.push_back(seen(k, p));
      reported += tracker.Push(k, 0.5 * k, dets).size();
    }
    return reported;
  };
  const std::vector<Eigen::Vector3d> bands = {{100, 50, 30}, {100, 50, 60}, {100, 50, 90}};
  TrackOptions off;
  off.structure_tolerance_m = 0;
  ASSERT_GE(run(off, bands), 30u);  // without the rule all three pass for walkers
  EXPECT_EQ(run({}, bands), 0u);
  {
    // Where it stands, from how many features, and at what heights.
    MoverTracker tracker({});
    for (int k = 0; k < 16; ++k) {
      std::vector<Detection> dets;
      for (const Eigen::Vector3d& p : bands) dets.push_back(seen(k, p));
      tracker.Push(k, 0.5 * k, dets);
    }
    const std::vector<UnmodelledStructure> found = tracker.Structures();
    ASSERT_EQ(found.size(), 1u);
    EXPECT_LT((found[0].at - Eigen::Vector2d(100, 50)).norm(), 0.5);
    EXPECT_EQ(found[0].features, 3);
    EXPECT_NEAR(found[0].min_height_m, 30, 1);
    EXPECT_NEAR(found[0].max_height_m, 90, 1);
    MoverTracker none(off);
    for (int k = 0; k < 16; ++k) none.Push(k, 0.5 * k, {seen(k, bands[0]), seen(k, bands[1]), seen(k, bands[2])});
    EXPECT_TRUE(none.Structures().empty());
  }
  {
    // A structure known from an earlier run takes out even one band, and counts its features on.
    UnmodelledStructure known;
    known.at = {100.5, 49.5}, known.features = 5, known.min_height_m = 40, known.max_height_m = 80;
    MoverTracker tracker({});
    tracker.AddKnownStructure(known);
    std::size_t reported = 0;
    for (int k = 0; k < 16; ++k) reported += tracker.Push(k, 0.5 * k, {seen(k, bands[0])}).size();
    EXPECT_EQ(reported, 0u);
    ASSERT_EQ(tracker.Structures().size(), 1u);
    EXPECT_EQ(tracker.Structures()[0].at, known.at);
    EXPECT_EQ(tracker.Structures()[0].features, 5);  // one band pairs with nothing: no feature added
    EXPECT_DOUBLE_EQ(tracker.Structures()[0].max_height_m, 80);
    // Elsewhere it changes nothing: a walker 300 m away is reported as without it.
    MoverTracker far({});
    known.at = {400, 50};
    far.AddKnownStructure(known);
    reported = 0;
    for (int k = 0; k < 16; ++k) reported += far.Push(k, 0.5 * k, {seen(k, bands[0])}).size();
    EXPECT_GE(reported, 10u);
  }
  // Two bands are not enough (structure_min_tracks 3: two walkers on parallel pavements pair by chance) ...
  const std::vector<Eigen::Vector3d> two = {bands[0], bands[2]};
  EXPECT_GE(run({}, two), 20u);
  TrackOptions pairs;
  pairs.structure_min_tracks = 2;
  EXPECT_EQ(run(pairs, two), 0u);  // ... unless asked
  // One band alone is not a structure.
  EXPECT_GE(run(pairs, {bands[0]}), 10u);
  // Nor are the two fragments of one walker's track (frames 0-5 and 9-15), which meet at one height.
  const std::size_t walker = run({}, {{100, 50, 60}}, {6, 7, 8});
  EXPECT_EQ(walker, run(off, {{100, 50, 60}}, {6, 7, 8}));
  EXPECT_GE(walker, 10u);
  EXPECT_EQ(run(pairs, {{100, 50, 60}}, {6, 7, 8}), walker);
  // Bands closer in height than structure_height_gap_m are not either.
  EXPECT_GE(run(pairs, {{100, 50, 40}, {100, 50, 45}}), 20u);
}

// A parked car's change 4.2 m long stands still for four frames, then the blob jumps 2.5 m onto its
// other half (its shadow, its body) as the segment ends. A least-squares line through the five makes
// that 1.1 m/s over 2 s (2.2 m, past half the blob's length); the median of the pairwise slopes sees
// it standing.
TEST(Track, AStandingChangeThatJumpsOnceIsNotAMover) {
  const double y[] = {-106.32, -106.23, -105.79, -106.18, -103.65};
  std::vector<Detection> dets;
  std::map<std::int64_t, double> times;
  for (int k = 0; k < 5; ++k) {
    times[k] = 0.5 * k;
    Detection d = At(k, 35.2, y[k]);
    d.length_m = 4.2;
    dets.push_back(d);
  }
  DetectOptions o;
  EXPECT_TRUE(ConfirmMovers(o, dets, times).empty());
  // The same blobs on a car that drives 2.5 m a frame are reported.
  for (Detection& d : dets) d.world.x() += 2.5 * double(d.frame);
  EXPECT_EQ(ConfirmMovers(o, dets, times).size(), dets.size());
}

// A parked car's blob stands for five frames, merges with its neighbour's for one (half-way) and then
// sits on the neighbour, 3 m on, for seven; another flickers between a car and its shadow 2.9 m apart.
// Within the 8-frame motion window the pairwise slopes across the jump outnumber those on either side,
// so the median slope moves; the spots are still. A car creeping at 0.6 m/s with the same jitter, and
// one pulling away from a stop, are movers.
TEST(Track, ABlobThatJumpsBetweenStillSpotsIsNotAMover) {
  auto run = [](const TrackOptions& o, auto where) {
    MoverTracker tracker(o);
    std::mt19937 rng(3);
    std::uniform_real_distribution<double> jitter(-0.1, 0.1);
    std::size_t n = 0;
    for (int k = 0; k < 16; ++k) n += tracker.Push(k, 0.5 * k, {At(k, where(k) + jitter(rng), jitter(rng))}).size();
    return n;
  };
  const auto jump = [](int k) { return k < 5 ? 0.0 : k == 5 ? 1.5 : 3.0; };
  const auto flicker = [](int k) { return (k % 3 == 1 || k > 10) ? 2.9 : 0.0; };
  const auto creep = [](int k) { return 0.3 * k; };
  const auto pull_away = [](int k) { return k < 6 ? 0.0 : 0.5 * (k - 5) * (k - 5) * 0.25 * 2; };  // 2 m/s^2 from frame 5
  TrackOptions off;
  off.reject_spots = false;
  EXPECT_EQ(run({}, jump), 0u);
  EXPECT_GT(run(off, jump), 0u);  // the rule is what rejects it
  EXPECT_EQ(run({}, flicker), 0u);
  EXPECT_GT(run(off, flicker), 0u);
  EXPECT_EQ(run({}, creep), run(off, creep));
  EXPECT_GE(run({}, creep), 10u);
  EXPECT_EQ(run({}, pull_away), run(off, pull_away));
  EXPECT_GE(run({}, pull_away), 8u);
}

// A car at 5 m/s stops dead on frame 9 and stands. Its track reports it while its latest recent_hits
// positions still advance (to frame 11), not for as long as the 8-frame motion window still holds
// some of its motion (to frame 14).
TEST(Track, AStoppedCarIsNoLongerReportedOnceItsLatestPositionsStandStill) {
  auto last = [](const TrackOptions& o) {
    MoverTracker tracker(o);
    std::int64_t last = -1;
    for (int k = 0; k < 30; ++k)
      for (const Detection& r : tracker.Push(k, 0.5 * k, {At(k, 2.5 * std::min(k, 9), 0)})) last = std::max(last, r.frame);
    return last;
  };
  EXPECT_EQ(last({}), 11);
  TrackOptions off;
  off.recent_hits = 0;
  EXPECT_GE(last(off), 13);
}

// A car enters the view at 5 m/s, its blobs cut by the image border (so its track waits), and stops dead
// on frame 4; on frame 8 a blob clears the border and the track is confirmed. Its earlier positions are
// reported, but not the frames on which it already stood beyond those a track confirmed long ago would
// report (to frame 6, as in the test above): it is no mover there.
TEST(Track, ATrackConfirmedAfterItsCarStoppedReportsOnlyTheFramesItAdvancedOn) {
  auto frames = [](const TrackOptions& o) {
    MoverTracker tracker(o);
    std::set<std::int64_t> reported;
    for (int k = 0; k < 16; ++k) {
      Detection d = At(k, 2.5 * std::min(k, 4), 0);
      d.clipped = k < 8;
      for (const Detection& r : tracker.Push(k, 0.5 * k, {d})) reported.insert(r.frame);
    }
    return reported;
  };
  EXPECT_EQ(frames({}), (std::set<std::int64_t>{0, 1, 2, 3, 4, 5, 6}));
  TrackOptions off;
  off.recent_hits = 0;
  EXPECT_EQ(frames(off), (std::set<std::int64_t>{0, 1, 2, 3, 4, 5, 6, 7, 8}));
}

// A car at 12.5 m/s east meets a car that drove up from the south and has stood at a light since frame 10
// (its track confirmed) on frame 24, where the two make one blob nearer the stopped car's position than
// the mover's line, and turns north there. Given the blob, the mover's track has its five detections and
// is confirmed; without, it ends at four and the turn starts another track (which takes the four back
// in once confirmed, but not the blob the stopped car's track holds).
TEST(Track, AMoverPassingOverAStoppedCarsBlobKeepsIt) {
  auto reported = [](const TrackOptions& o) {
    MoverTracker tracker(o);
    std::set<std::int64_t> frames;  // the mover's, before its turn
    for (int k = 0; k < 32; ++k) {
      std::vector<Detection> frame;
      if (k != 24) frame.push_back(At(k, 50, -25 + 2.5 * std::min(k, 10)));  // the stopped car, from the south
      if (k >= 20 && k < 24) frame.push_back(At(k, 50 - 6.25 * (24 - k), 0.3));
      if (k == 24) frame.push_back(At(k, 49.6, 0.1));  // the two as one blob
      if (k > 24) frame.push_back(At(k, 50.3, 0.3 + 6.25 * (k - 24)));
      for (const Detection& r : tracker.Push(k, 0.5 * k, frame))
        if (r.world.y() < 1 && r.world.x() < 49.9 && r.frame >= 20) frames.insert(r.frame);
    }
    return frames;
  };
  EXPECT_EQ(reported({}), (std::set<std::int64_t>{20, 21, 22, 23, 24}));
  TrackOptions off;
  off.stopped_yield = false;
  EXPECT_EQ(reported(off), (std::set<std::int64_t>{20, 21, 22, 23}));
}

// A parked car comes out from behind a building as the camera moves (mover 13 of the 60 s demo
// segment): over 9 frames its blob, at the building's occluding edge, grows from 1.8 m to its full
// 4.5 m from its hidden end and its centroid creeps at 0.6 m/s, while the far end moves at half that.
// A car driving at 0.8 m/s with its whole length in view is a mover; so is the same growing blob on open
// ground (a car pulling away from where the texture model holds it parked: the change is the car and
// the road it uncovers).
TEST(Track, AParkedCarComingOutFromBehindABuildingIsNotAMover) {
  auto run = [](const TrackOptions& o, bool uncovered, bool at_occluder = true) {
    MoverTracker tracker(o);
    std::size_t n = 0;
    for (int k = 0; k < 20; ++k) {
      const double length = uncovered ? 1.8 + 0.3 * std::min(k, 9) : 4.5;
      const double centroid = uncovered ? 0.3 * std::min(k, 9) : 0.4 * k;  // 0.6 and 0.8 m/s at 2 Hz
      Detection d = At(k, centroid, 0);
      d.length_m = length, d.area_m2 = 1.8 * length, d.at_occluder = at_occluder;
      n += tracker.Push(k, 0.5 * k, {d}).size();
    }
    return n;
  };
  TrackOptions off;
  off.reject_uncovering = false;
  EXPECT_EQ(run({}, true), 0u);
  EXPECT_GT(run(off, true), 0u);
  EXPECT_EQ(run({}, false), run(off, false));
  EXPECT_GE(run({}, false), 10u);
  EXPECT_EQ(run({}, true, false), run(off, true, false));
  EXPECT_GT(run({}, true, false), 0u);
}

// A car at 13.7 m/s, its track confirmed, is hidden by a building on frames 11-13 and seen again on
// frames 14-17 before the next one hides it; on frame 14 only its front is out, so that blob lags by
// 3.5 m, and the hypothesis it starts overshoots frame 16. The track through frames 15-17 continues
// the hidden car's (its first detection 5 frames after the car's last) and reports them (the lagging
// blob is off its line, beyond the gate), and the four frames between the two, on the straight line
// between them (interpolated).
TEST(Track, ACarSeenFourFramesBetweenBuildingsContinuesItsTrack) {
  MoverTracker tracker({});
  std::map<std::int64_t, Detection> reported;
  for (int k = 0; k < 22; ++k) {
    std::vector<Detection> frame;
    if (k <= 10 || (k >= 14 && k <= 17)) frame.push_back(At(k, 6.85 * k - (k == 14 ? 3.5 : 0.0), 0));
    for (const Detection& r : tracker.Push(k, 0.5 * k, frame)) EXPECT_TRUE(reported.emplace(r.frame, r).second) << r.frame;
  }
  for (int k = 15; k <= 17; ++k) EXPECT_EQ(reported.count(k), 1u) << k;
  for (int k = 11; k <= 14; ++k) {
    ASSERT_EQ(reported.count(k), 1u) << k;
    EXPECT_TRUE(reported.at(k).interpolated) << k;
    EXPECT_NEAR(reported.at(k).world.x(), 6.85 * k, 1e-9) << k;
  }
  EXPECT_EQ(tracker.ConfirmedTracks().size(), 1u);
}

// A car at 20 m/s whose blob is lost on every fourth frame (mover 1 of the second demo city, seed 7)
// never has 5 detections on 5 consecutive frames; at that speed one missed frame among them is allowed,
// and it is reported (its missed frames filled in). A walker-speed line with the same gaps is not.
TEST(Track, AFastCarMissingEveryFourthFrameIsConfirmed) {
  auto reported = [](const TrackOptions& o, double speed) {
    MoverTracker tracker(o);
    std::size_t n = 0;
    for (int k = 0; k < 10; ++k)
      n += tracker.Push(k, 0.5 * k, k % 4 == 3 ? std::vector<Detection>{} : std::vector<Detection>{At(k, 0.5 * speed * k, 0)}).size();
    return n;
  };
  EXPECT_GE(reported({}, 20), 8u);
  TrackOptions off;
  off.fast_slack_mps = 0;
  EXPECT_EQ(reported(off, 20), 0u);
  EXPECT_EQ(reported({}, 3), 0u);
}

// A 19 m/s car (9.5 m a frame at 2 Hz) whose blob lags 3.5 m behind its line on one frame (a blob
// partly hidden): the gate grown with the step (gate_per_step) keeps that blob on the track; the fixed
// 3 m gate loses it (the frame is then only interpolated).
TEST(Track, AFastCarsGateGrowsWithItsStep) {
  auto blob_reported_on_frame_8 = [](double gate_per_step) {
    TrackOptions o;
    o.gate_per_step = gate_per_step;
    MoverTracker tracker(o);
    bool found = false;
    for (int k = 0; k < 14; ++k) {
      const double x = 9.5 * k - (k == 8 ? 3.5 : 0);
      for (const Detection& d : tracker.Push(k, 0.5 * k, {At(k, x, 0)})) found |= d.frame == 8 && !d.interpolated;
    }
    return found;
  };
  EXPECT_FALSE(blob_reported_on_frame_8(0));
  EXPECT_TRUE(blob_reported_on_frame_8(0.1));
}

// A car braking behind its track's prediction: its strong blob there, a faint fragment ahead nearer the
// prediction. The track keeps the strong one, and with distance alone takes the fragment.
TEST(Track, AConfirmedTrackPrefersTheStrongBlobToAFaintOneALittleNearer) {
  const auto x_reported_on_frame_8 = [](double score_weight_m) {
    TrackOptions o;
    o.score_weight_m = score_weight_m;
    MoverTracker tracker(o, ClassThresholds{20, 20});
    double x = NAN;
    for (int k = 0; k < 10; ++k) {
      std::vector<Detection> frame;
      if (k < 8) frame.push_back(At(k, 5.0 * k, 0, "vehicle", 150));
      if (k == 8) frame = {At(k, 38.6, 0, "vehicle", 160), At(k, 40.6, 0, "vehicle", 21)};  // predicted at 40
      if (k == 9) frame.push_back(At(k, 42.6, 0, "vehicle", 150));
      for (const Detection& d : tracker.Push(k, 0.5 * k, frame))
        if (d.frame == 8) x = d.world.x();
    }
    return x;
  };
  EXPECT_NEAR(x_reported_on_frame_8(TrackOptions{}.score_weight_m), 38.6, 1e-9);
  EXPECT_NEAR(x_reported_on_frame_8(0), 40.6, 1e-9);
}

TEST(Track, AFaintCandidateExtendsOnlyAFastTrack) {
  // A car confirmed on its blobs, then seen only as faint candidates (no blob) for 3 frames, then a blob
  // again: at 10 m/s its track takes them and reports those frames; at 3 m/s (a car slowing to a stop,
  // a line wandering over parked cars' faint changes) it does not.
  const auto faint_frames_reported = [](double speed_mps) {
    MoverTracker tracker(TrackOptions{}, ClassThresholds{20, 20});
    int reported = 0;
    for (int k = 0; k < 12; ++k) {
      Detection d = At(k, 0.5 * speed_mps * k, 0, "vehicle", 80);
      if (k >= 6 && k <= 8) d.score = 9, d.weak = true, d.faint = true;
      for (const Detection& r : tracker.Push(k, 0.5 * k, {d})) reported += r.faint;
    }
    return reported;
  };
  EXPECT_EQ(faint_frames_reported(10), 3);
  EXPECT_EQ(faint_frames_reported(3), 0);
  // A line of faint candidates alone confirms a weak-born track only as fast: 8 at 10 m/s are a car; at
  // 3 m/s (over the weak-born minimum of 2 m/s) they are not.
  const auto faint_line_reported = [](double speed_mps) {
    MoverTracker tracker(TrackOptions{}, ClassThresholds{20, 20});
    std::size_t reported = 0;
    for (int k = 0; k < 12; ++k) {
      Detection d = At(k, 0.5 * speed_mps * k, 0, "vehicle", 9);
      d.weak = true, d.faint = true;
      reported += tracker.Push(k, 0.5 * k, {d}).size();
    }
    return reported;
  };
  EXPECT_GE(faint_line_reported(10), 8u);
  EXPECT_EQ(faint_line_reported(3), 0u);
  TrackOptions bad;
  bad.faint_min_speed_mps = -1;
  EXPECT_THROW(bad.Check(), InvalidOption);
}

}  // namespace
}  // namespace wami
