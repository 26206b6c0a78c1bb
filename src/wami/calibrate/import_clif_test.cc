#include "wami/calibrate/import_clif.h"

#include <gtest/gtest.h>

#include <fmt/format.h>

#include "wami/core/error.h"
#include "wami/core/file_util.h"
#include "wami/core/testing.h"
#include "wami/io/dataset_io.h"
#include "wami/simulate/simulate.h"

namespace wami {
namespace {

namespace fs = std::filesystem;

// A simulated collection written out as CLIF-style folders: frames and POS records whose altitude is in
// `metres_per_unit` units and whose roll sign is `roll_sign`.
void WriteAsPos(const Dataset& ds, const fs::path& images, const fs::path& pos, double metres_per_unit, double roll_sign) {
  fs::create_directories(images);
  fs::create_directories(pos);
  for (const FrameRecord& f : ds.frames) {
    const std::string stem = fmt::format("000000-{:06d}", 100000 + f.id);
    fs::copy_file(ds.Resolve(f.image), images / (stem + ".png"));
    const GpsInsRecord& n = *f.gps_ins;
    WriteFileAtomic(pos / (stem + ".txt"),
                    fmt::format("{:.10f},{:.10f},{:.10f},{:.12f},{:.12f},{:.6f},{:.6f},1451,0,0,0\n",
                                RadToDeg(n.attitude.yaw), RadToDeg(n.attitude.pitch), roll_sign * RadToDeg(n.attitude.roll),
                                RadToDeg(n.position.lat), RadToDeg(n.position.lon), n.position.height / metres_per_unit,
                                f.time_s));
  }
}

class ImportSimulated : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    dir_ = new testing::TempDir;
    SimulateOptions o = SimulateOptions::Preset("test");
    o.orbit.frames = 8;
    o.orbit.frame_rate_hz = 0.1;  // 80 s of orbit
    Simulate(o, dir_->path() / "sim", 2, false);
  }
  static void TearDownTestSuite() { delete dir_; }
  static testing::TempDir* dir_;
};
testing::TempDir* ImportSimulated::dir_ = nullptr;

TEST_F(ImportSimulated, FindsTheUnitsAndSignsTheFilesWereWrittenIn) {
  const Dataset sim = ReadDataset(dir_->path() / "sim");
  struct Case {
    double metres;
    double roll_sign;
    const char* unit;
    const char* signs;
  };
  for (const Case c : {Case{0.3048, 1, "ft", "+roll+pitch"}, Case{1.0, 1, "m", "+roll+pitch"},
                       Case{0.3048, -1, "ft", "-roll+pitch"}}) {
    const fs::path root = dir_->path() / fmt::format("case_{}_{}", c.unit, c.signs);
    WriteAsPos(sim, root / "jpg", root / "pos", c.metres, c.roll_sign);
    ImportOptions o;
    o.images = (root / "jpg").string();
    o.pos = (root / "pos").string();
    o.focal_px = sim.cameras[0].intrinsics.fx();
    o.mount_roll_deg = RadToDeg(sim.cameras[0].mount.roll);
    o.mount_pitch_deg = RadToDeg(sim.cameras[0].mount.pitch);
    o.mount_yaw_deg = RadToDeg(sim.cameras[0].mount.yaw);
    o.attitude_signs = "+roll+pitch";  // the reading; the roll-reversed files must then look wrong
    const ImportReport r = ImportPosCollection(o, root / "dataset");
    EXPECT_EQ(r.frames, 8);
    EXPECT_EQ(r.chosen.altitude_unit, c.unit);
    EXPECT_EQ(r.chosen.attitude_signs, "+roll+pitch");
    EXPECT_FALSE(r.ambiguous);
    // Read with the signs they were written in, the axes meet within aim jitter + boresight + INS errors;
    // the wrong unit cannot put a plausible ground under them.
    const ImportHypothesis* as_written = nullptr;
    const ImportHypothesis* wrong_unit = nullptr;
    std::vector<const ImportHypothesis*> wrong_roll;
    for (const auto& h : r.hypotheses) {
      const bool same_unit = h.altitude_unit == std::string(c.unit);
      const bool same_roll = h.attitude_signs.substr(0, 5) == std::string(c.signs).substr(0, 5);
      if (h.attitude_signs == c.signs) (same_unit ? as_written : wrong_unit) = &h;
      if (same_unit && !same_roll) wrong_roll.push_back(&h);
    }
    ASSERT_TRUE(as_written && wrong_unit);
    EXPECT_LT(as_written->spread_m, 60.0);
    EXPECT_NEAR(as_written->ground_z, 200.0, 40.0);  // the simulated ground
    EXPECT_GT(wrong_unit->spread_m, 5 * as_written->spread_m);
    // A reversed roll either misses (wide spread) or meets at the wrong height: here the look angle is
    // in the mount, so a reversed bank only moves the point the axes meet up or down.
    for (const ImportHypothesis* h : wrong_roll)
      EXPECT_TRUE(h->spread_m > 5 * as_written->spread_m || std::abs(h->ground_z - 200.0) > 300.0)
          << h->attitude_signs << " spread " << h->spread_m << " ground " << h->ground_z;
    EXPECT_EQ(r.crs, "EPSG:32617");
    const Dataset ds = ReadDataset(root / "dataset");
    EXPECT_TRUE(ValidateDataset(ds).empty());
    ASSERT_EQ(ds.frames.size(), sim.frames.size());
    for (std::size_t k = 0; k < ds.frames.size(); ++k) {
      EXPECT_NEAR(ds.frames[k].gps_ins->position.height, sim.frames[k].gps_ins->position.height, 1e-4);
      EXPECT_NEAR(ds.frames[k].gps_ins->attitude.roll, c.roll_sign * sim.frames[k].gps_ins->attitude.roll, 1e-9);
      EXPECT_TRUE(fs::exists(ds.Resolve(ds.frames[k].image)));
    }
  }
}

TEST_F(ImportSimulated, ReportsBadInput) {
  ImportOptions o;
  o.images = (dir_->path() / "nowhere").string();
  o.pos = (dir_->path() / "nowhere").string();
  EXPECT_THROW(ImportPosCollection(o, dir_->path() / "x"), FileError);
  o.altitude_unit = "furlongs";
  EXPECT_THROW(o.Check(), InvalidOption);
  // A POS folder whose records have no frames.
  const fs::path root = dir_->path() / "orphans";
  fs::create_directories(root / "pos");
  fs::create_directories(root / "jpg");
  WriteFileAtomic(root / "pos" / "a.txt", "1,2,3,40,-83,9000,100,1451\n");
  ImportOptions orphan;
  orphan.images = (root / "jpg").string();
  orphan.pos = (root / "pos").string();
  EXPECT_THROW(ImportPosCollection(orphan, root / "out"), FileError);
  EXPECT_FALSE(fs::exists(root / "out" / "dataset.json"));
}

TEST(ImportReal, Clif2007PosIsInFeetAndStaresAtOnePlace) {
  WAMI_REQUIRE_SHARED_DATA("clif2007/pos");
  testing::TempDir dir;
  ImportOptions o;
  o.images = (testing::SharedData() / "clif2007/jpg").string();
  o.pos = (testing::SharedData() / "clif2007/pos").string();
  const ImportReport r = ImportPosCollection(o, dir.path());
  EXPECT_EQ(r.frames, 250);
  EXPECT_EQ(r.skipped, 0);
  EXPECT_EQ(r.chosen.altitude_unit, "ft");
  EXPECT_FALSE(r.ambiguous);
  EXPECT_NEAR(r.mean_altitude_m, 2810, 100);
  EXPECT_NEAR(r.frame_rate_hz, 1.5, 0.3);
  EXPECT_EQ(r.crs, "EPSG:32617");
  // Report the evidence, so a reader of the test log sees how clear it was.
  for (const auto& h : r.hypotheses)
    std::printf("  %s %s: aim points spread %.0f m on the plane z = %.0f m\n", h.altitude_unit.c_str(),
                h.attitude_signs.c_str(), h.spread_m, h.ground_z);
  const Dataset ds = ReadDataset(dir.path());
  EXPECT_TRUE(ValidateDataset(ds).empty());
  EXPECT_EQ(ds.cameras[0].intrinsics.width, 668);
  EXPECT_EQ(ds.cameras[0].intrinsics.height, 1004);
}

}  // namespace
}  // namespace wami
