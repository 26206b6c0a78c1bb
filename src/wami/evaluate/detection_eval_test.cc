#include "wami/evaluate/detection_eval.h"

#include <gtest/gtest.h>

#include "wami/core/error.h"
#include "wami/core/file_util.h"
#include "wami/core/testing.h"

namespace wami {
namespace {

// A nadir camera 1000 m above flat ground with a 1000 px focal length: 1 m a pixel, 1 km^2 a frame.
CameraSet NadirCameras(int frames) {
  CameraSet cams;
  cams.intrinsics = Camera::Pinhole(1000, 1000, 1000, 499.5, 499.5);
  const Eigen::Matrix3d down = Eigen::Vector3d(1, -1, -1).asDiagonal();  // camera z along world -z
  for (int k = 0; k < frames; ++k) cams.cam_from_world[k] = Rigid3d(down, Eigen::Vector3d(0, 0, 1000));
  return cams;
}

TruthMover Mover(std::int64_t frame, int id, const char* cls, double u, double v, bool moving, double visible, double speed) {
  TruthMover m;
  m.frame = frame, m.id = id, m.cls = cls, m.u = u, m.v = v, m.moving = moving, m.visible = visible, m.speed_mps = speed;
  m.xyz = Eigen::Vector3d(u - 499.5, 499.5 - v, 0);
  return m;
}

Detection Blob(std::int64_t frame, double u, double v, double score, const char* cls = "vehicle") {
  Detection d;
  d.frame = frame, d.u = u, d.v = v, d.score = score, d.cls = cls;
  return d;
}

const nlohmann::ordered_json& Roc(const nlohmann::ordered_json& s, double threshold) {
  for (const auto& row : s["roc"])
    if (row["threshold"].get<double>() == threshold) return row;
  throw std::runtime_error("no ROC row");
}

// Two frames: a car at 10 m/s found on the first and missed on the second, a walker found on both (the
// second time weakly), a stopped car and a mostly hidden one that are no targets, the car's second blob
// and one clutter blob.
TEST(ScoreDetections, HitsMissesExtraBlobsAndFalseAlarmsOverTheRoc) {
  const std::vector<TruthMover> movers = {
      Mover(0, 1, "vehicle", 500, 500, true, 1.0, 10), Mover(1, 1, "vehicle", 505, 500, true, 1.0, 10),
      Mover(0, 2, "dismount", 200, 200, true, 1.0, 1.5), Mover(1, 2, "dismount", 201, 200, true, 0.9, 1.5),
      Mover(0, 3, "vehicle", 800, 800, false, 1.0, 0), Mover(0, 4, "vehicle", 300, 700, true, 0.3, 2.5)};
  const std::vector<Detection> dets = {
      Blob(0, 502, 500, 30),               // the car, 2 m off: within its 3 m
      Blob(0, 500, 505, 25),               // its shadow, 5 m off: an extra blob, no false alarm
      Blob(0, 201, 200, 20, "dismount"),  // the walker
      Blob(0, 800, 801, 40),               // the stopped car: ignored
      Blob(0, 300, 702, 40),               // the hidden car: ignored
      Blob(0, 100, 900, 10),               // clutter
      Blob(1, 201, 201, 8, "dismount")};  // the walker, weakly
  const nlohmann::ordered_json s = ScoreDetections(dets, movers, NadirCameras(2), Dataset{}, {0, 1}, Raster{});
  EXPECT_EQ(s["vehicle_targets"], 2);
  EXPECT_EQ(s["dismount_targets"], 2);
  EXPECT_DOUBLE_EQ(s["pd_vehicle"].get<double>(), 0.5);
  EXPECT_DOUBLE_EQ(s["pd_dismount"].get<double>(), 1.0);
  EXPECT_EQ(s["false_alarms"], 1);
  EXPECT_EQ(s["extra_blobs_near_movers"], 1);
  EXPECT_DOUBLE_EQ(s["false_alarms_per_frame"].get<double>(), 0.5);
  EXPECT_NEAR(s["mean_footprint_km2"].get<double>(), 1.0, 1e-6);
  EXPECT_NEAR(s["false_alarms_per_frame_per_km2"].get<double>(), 0.5, 1e-6);
  EXPECT_DOUBLE_EQ(s["precision"].get<double>(), 0.75);  // 3 hits, 1 false alarm
  EXPECT_EQ(s["confusion"]["dismount"]["dismount"], 2);
  // Over the threshold: the weak walker goes at 10, the clutter at 15.
  EXPECT_DOUBLE_EQ(Roc(s, 10)["pd_dismount"].get<double>(), 0.5);
  EXPECT_EQ(Roc(s, 10)["false_alarms"], 1);
  EXPECT_EQ(Roc(s, 15)["false_alarms"], 0);
  EXPECT_DOUBLE_EQ(Roc(s, 15)["pd_vehicle"].get<double>(), 0.5);
  // Pd against speed, per class: only the bins that hold targets.
  const auto& by_speed = s["pd_by_speed"];
  ASSERT_EQ(by_speed.size(), 2u);
  EXPECT_EQ(by_speed[0]["class"], "vehicle");
  EXPECT_EQ(by_speed[0]["min_speed_mps"], 10);
  EXPECT_FALSE(by_speed[0].contains("max_speed_mps"));
  EXPECT_EQ(by_speed[0]["targets"], 2);
  EXPECT_DOUBLE_EQ(by_speed[0]["pd"].get<double>(), 0.5);
  EXPECT_EQ(by_speed[1]["class"], "dismount");
  EXPECT_EQ(by_speed[1]["min_speed_mps"], 1);
  EXPECT_EQ(by_speed[1]["max_speed_mps"], 2);
  EXPECT_DOUBLE_EQ(by_speed[1]["pd"].get<double>(), 1.0);
  // One detection matches one mover: a second blob as close to the walker is an extra blob.
  std::vector<Detection> twice = dets;
  twice.push_back(Blob(0, 200, 201, 20, "dismount"));
  EXPECT_EQ(ScoreDetections(twice, movers, NadirCameras(2), Dataset{}, {0, 1}, Raster{})["extra_blobs_near_movers"], 2);
  // The car's missed frame reported by its track (interpolated): a hit, counted apart as well.
  EXPECT_EQ(s["hits_interpolated"], 0);
  std::vector<Detection> filled = dets;
  filled.push_back(Blob(1, 505, 501, 30));
  filled.back().interpolated = true;
  const nlohmann::ordered_json f = ScoreDetections(filled, movers, NadirCameras(2), Dataset{}, {0, 1}, Raster{});
  EXPECT_DOUBLE_EQ(f["pd_vehicle"].get<double>(), 1.0);
  EXPECT_EQ(f["hits_interpolated"], 1);
}

// Where the hits put their targets against where they are: per class, over the hits only.
TEST(ScoreDetections, GeolocationOfTheHitsAgainstTheirMoversPositions) {
  const std::vector<TruthMover> movers = {Mover(0, 1, "vehicle", 500, 500, true, 1.0, 10), Mover(1, 1, "vehicle", 505, 500, true, 1.0, 10),
                                          Mover(0, 2, "dismount", 200, 200, true, 1.0, 1.5)};
  std::vector<Detection> dets = {Blob(0, 501, 500, 30), Blob(1, 505, 501, 30), Blob(0, 200, 200, 20, "dismount"), Blob(0, 900, 100, 30)};
  dets[0].world = movers[0].xyz + Eigen::Vector3d(1.0, 0, 0.75);   // 1 m east, 0.75 m high
  dets[1].world = movers[1].xyz + Eigen::Vector3d(0, -3.0, -0.25);  // 3 m south
  dets[2].world = movers[2].xyz + Eigen::Vector3d(0.3, 0.4, 0);     // 0.5 m
  dets[3].world = Eigen::Vector3d(1e4, 0, 0);                       // a false alarm: not counted
  const auto g = ScoreDetections(dets, movers, NadirCameras(2), Dataset{}, {0, 1}, Raster{})["geolocation"];
  ASSERT_TRUE(g.contains("vehicle") && g.contains("dismount")) << g.dump(1);
  EXPECT_EQ(g["vehicle"]["horizontal_m"]["count"], 2);
  EXPECT_NEAR(g["vehicle"]["horizontal_m"]["max_m"].get<double>(), 3.0, 1e-9);
  EXPECT_NEAR(g["vehicle"]["horizontal_m"]["mean_m"].get<double>(), 2.0, 1e-9);
  EXPECT_NEAR(g["vehicle"]["vertical_abs_m"]["mean_m"].get<double>(), 0.5, 1e-9);
  EXPECT_NEAR(g["dismount"]["horizontal_m"]["max_m"].get<double>(), 0.5, 1e-9);
}

// A parked car, a car stopped at a light for the whole 10 s and one that stopped 1 s before the frame
// scored (frames 0.5 s apart), each with a detection on it: reported as movers, the first two are false
// alarms (counted apart as on standing movers too); the third, just stopping, is ignored.
TEST(ScoreDetections, ADetectionOnAParkedOrStandingMoverIsAFalseAlarm) {
  Dataset ds;
  for (int k = 0; k < 21; ++k) ds.frames.push_back({k, "", 0.5 * k, 0, {}});
  std::vector<TruthMover> movers;
  for (int k = 0; k < 21; ++k) {
    movers.push_back(Mover(k, 1, "vehicle", 100, 100, false, 1.0, 0));
    movers.back().parked = true;
    movers.push_back(Mover(k, 2, "vehicle", 300, 300, false, 1.0, 0));
    movers.push_back(Mover(k, 3, "vehicle", 600, 600, k < 8, 1.0, k < 8 ? 5 : 0));
  }
  const std::vector<Detection> dets = {Blob(10, 100, 101, 30), Blob(10, 301, 300, 30), Blob(10, 600, 601, 30)};
  const nlohmann::ordered_json s = ScoreDetections(dets, movers, NadirCameras(21), ds, {10}, Raster{});
  EXPECT_EQ(s["false_alarms"], 2);
  EXPECT_EQ(s["false_alarms_on_standing"], 2);
  EXPECT_EQ(s["extra_blobs_near_movers"], 0);
  // 3 s after its stop (a 2 s window) the third car stands too.
  const std::vector<Detection> later = {Blob(13, 600, 601, 30)};
  EXPECT_EQ(ScoreDetections(later, movers, NadirCameras(21), ds, {13}, Raster{})["false_alarms_on_standing"], 1);
  // Without frame times only the parked car stands.
  EXPECT_EQ(ScoreDetections(dets, movers, NadirCameras(21), Dataset{}, {10}, Raster{})["false_alarms"], 1);
}

TEST(ScoreDetections, ABlobBetweenAMovingCarAndAStandingOneIsTheMovingCarsHit) {
  // A car at 10 m/s passing a parked one 4 m away (1 m a pixel; the match radius 3 px): the blob, merged,
  // lies 2.5 px from the moving car and 1.5 px from the parked one.
  Dataset ds;
  ds.frames.push_back({0, "", 0.0, 0, {}});
  std::vector<TruthMover> movers = {Mover(0, 1, "vehicle", 500, 500, true, 1.0, 10), Mover(0, 2, "vehicle", 504, 500, false, 1.0, 0)};
  movers[1].parked = true;
  const std::vector<Detection> dets = {Blob(0, 502.5, 500, 30)};
  const nlohmann::ordered_json s = ScoreDetections(dets, movers, NadirCameras(1), ds, {0}, Raster{});
  EXPECT_EQ(s["pd_vehicle"], 1.0);
  EXPECT_EQ(s["false_alarms"], 0);
  EXPECT_TRUE(s["targets_first"].get<bool>());
  // Nearest first over all movers (the scoring before): a false alarm on the parked car, the mover missed.
  DetectionScoreOptions nearest;
  nearest.targets_first = false;
  const nlohmann::ordered_json before = ScoreDetections(dets, movers, NadirCameras(1), ds, {0}, Raster{}, nearest);
  EXPECT_EQ(before["pd_vehicle"], 0.0);
  EXPECT_EQ(before["false_alarms_on_standing"], 1);
  // A second blob on the parked car is still its false alarm.
  const std::vector<Detection> two = {Blob(0, 502.5, 500, 30), Blob(0, 504, 500.5, 30)};
  std::vector<DetectionOutcome> outcomes;
  const nlohmann::ordered_json both = ScoreDetections(two, movers, NadirCameras(1), ds, {0}, Raster{}, {}, &outcomes);
  EXPECT_EQ(both["pd_vehicle"], 1.0);
  EXPECT_EQ(both["false_alarms_on_standing"], 1);
  // Each detection's outcome, as the counts have them, and as CSV.
  ASSERT_EQ(outcomes.size(), 2u);
  EXPECT_EQ(outcomes[0].detection, &two[0]);
  EXPECT_EQ(outcomes[0].outcome, "hit");
  EXPECT_EQ(outcomes[0].mover, 1);
  EXPECT_EQ(outcomes[1].outcome, "false_alarm");
  EXPECT_EQ(outcomes[1].mover, 2);
  EXPECT_TRUE(outcomes[1].on_standing);
  EXPECT_FALSE(outcomes[1].near_tall);
  EXPECT_EQ(DetectionOutcomesCsv(outcomes),
            "frame,u,v,score,class,track,outcome,mover,near_tall,on_standing\n"
            "0,502.50,500.00,30.00,vehicle,-1,hit,1,0,0\n"
            "0,504.00,500.50,30.00,vehicle,-1,false_alarm,2,0,1\n");
  // A blob within twice the radius of a mover it does not match is an extra blob; one far from all, a false alarm.
  const std::vector<Detection> three = {Blob(0, 500, 500, 30), Blob(0, 497, 500, 30), Blob(0, 100, 100, 30)};
  ScoreDetections(three, movers, NadirCameras(1), ds, {0}, Raster{}, {}, &outcomes);
  ASSERT_EQ(outcomes.size(), 3u);
  EXPECT_EQ(outcomes[0].outcome, "hit");
  EXPECT_EQ(outcomes[1].outcome, "extra");
  EXPECT_EQ(outcomes[2].outcome, "false_alarm");
  EXPECT_EQ(outcomes[2].mover, -1);
  EXPECT_FALSE(outcomes[2].on_standing);
}

// A moving car whose centre is just beyond the image's right edge, most of it in view, is no target (Pd
// counts only centres in the image): the blob on its visible part is ignored, neither a hit that no
// target holds nor a false alarm. The same car 2 px inside is a target, and the blob its hit.
TEST(ScoreDetections, ABlobOnAMoverWhoseCentreIsOutsideTheImageIsIgnored) {
  Dataset ds;
  ds.frames.push_back({0, "", 0.0, 0, {}});
  for (const double u : {1000.5, 998.0}) {
    const std::vector<TruthMover> movers = {Mover(0, 1, "vehicle", u, 500, true, 0.8, 10)};
    const std::vector<Detection> dets = {Blob(0, 998.5, 500, 30)};
    std::vector<DetectionOutcome> outcomes;
    const nlohmann::ordered_json s = ScoreDetections(dets, movers, NadirCameras(1), ds, {0}, Raster{}, {}, &outcomes);
    ASSERT_EQ(outcomes.size(), 1u);
    EXPECT_EQ(s["false_alarms"], 0);
    if (u > 1000) {
      EXPECT_EQ(s["vehicle_targets"], 0);
      EXPECT_EQ(outcomes[0].outcome, "ignored");
      EXPECT_EQ(s["precision"], 0.0);  // no hit, no false alarm
    } else {
      EXPECT_EQ(s["vehicle_targets"], 1);
      EXPECT_EQ(outcomes[0].outcome, "hit");
      EXPECT_EQ(s["precision"], 1.0);
    }
  }
}

TEST(ScoreDetections, ReadsTheSimulatorsMoversWithTheirSpeedAndNamesTheFileOnABadRow) {
  testing::TempDir dir;
  const std::string header = "frame,id,class,x,y,z,u,v,visible_fraction,moving,parked,heading_deg,speed_mps,length_m,width_m,height_m\n";
  WriteFileAtomic(dir / "movers.csv", header + "3,7,vehicle,10.5,20,1,400.5,300,0.750,1,0,90.00,12.250,4.50,1.80,1.50\n");
  const std::vector<TruthMover> m = ReadMoversCsv(dir / "movers.csv");
  ASSERT_EQ(m.size(), 1u);
  EXPECT_EQ(m[0].frame, 3);
  EXPECT_EQ(m[0].id, 7);
  EXPECT_TRUE(m[0].moving);
  EXPECT_DOUBLE_EQ(m[0].visible, 0.75);
  EXPECT_DOUBLE_EQ(m[0].speed_mps, 12.25);
  WriteFileAtomic(dir / "bad.csv", header + "3,7,vehicle,x,20,1,400.5,300,0.750,1,0,90.00,12.250,4.50,1.80,1.50\n");
  try {
    ReadMoversCsv(dir / "bad.csv");
    FAIL() << "a bad row was read";
  } catch (const FileError& e) {
    EXPECT_NE(std::string(e.what()).find("bad.csv"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("row 2"), std::string::npos) << e.what();
  }
}

}  // namespace
}  // namespace wami
