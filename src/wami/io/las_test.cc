#include "wami/io/las.h"

#include <gtest/gtest.h>

#include <cstring>
#include <random>

#include "wami/core/error.h"
#include "wami/core/testing.h"
#include "wami/sensor/geodesy.h"

namespace wami {
namespace {

using testing::TempDir;

PointCloud RandomCloud(std::size_t n, bool gps, bool rgb, bool scalars, std::uint32_t seed = 1) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> e(329000, 330000), nn(4429000, 4430000), z(200, 320);
  PointCloud c;
  for (std::size_t i = 0; i < n; ++i) {
    c.xyz.emplace_back(std::round(e(rng) * 1000) / 1000, std::round(nn(rng) * 1000) / 1000, std::round(z(rng) * 1000) / 1000);
    c.intensity.push_back(std::uint16_t(rng()));
    c.classification.push_back(std::uint8_t(rng() % 19));
    const int nret = 1 + rng() % 5;
    c.number_of_returns.push_back(std::uint8_t(nret));
    c.return_number.push_back(std::uint8_t(1 + rng() % nret));
    c.point_source_id.push_back(std::uint16_t(rng()));
    if (gps) c.gps_time.push_back(245000.0 + i * 1e-4);
    if (rgb) c.rgb.push_back({std::uint16_t(rng()), std::uint16_t(rng()), std::uint16_t(rng())});
  }
  if (scalars) {
    ScalarField u{"uncertainty", {}};
    for (std::size_t i = 0; i < n; ++i) u.values.push_back(float(i) * 0.01f);
    c.scalars.push_back(u);
  }
  c.crs_wkt = ProjectedCrs("EPSG:32617").wkt();
  return c;
}

void ExpectSameCloud(const PointCloud& a, const PointCloud& b, bool gps, bool rgb) {
  ASSERT_EQ(a.size(), b.size());
  for (std::size_t i = 0; i < a.size(); ++i) {
    ASSERT_LT((a.xyz[i] - b.xyz[i]).cwiseAbs().maxCoeff(), 0.0005 + 1e-9) << i;
    ASSERT_EQ(a.intensity[i], b.intensity[i]);
    ASSERT_EQ(a.return_number[i], b.return_number[i]);
    ASSERT_EQ(a.number_of_returns[i], b.number_of_returns[i]);
    ASSERT_EQ(a.point_source_id[i], b.point_source_id[i]);
    if (gps) {
      ASSERT_EQ(a.gps_time[i], b.gps_time[i]);
    }
    if (rgb) {
      ASSERT_EQ(a.rgb[i], b.rgb[i]);
    }
  }
}

struct FormatCase {
  int minor, format;
  bool gps, rgb;
};

TEST(Las, RoundTripsEveryWritableFormat) {
  TempDir dir;
  for (FormatCase fc : {FormatCase{2, 0, false, false}, {2, 1, true, false}, {2, 2, false, true}, {2, 3, true, true},
                        {4, 6, true, false}, {4, 7, true, true}, {4, 8, true, true}, {4, 3, true, true}}) {
    SCOPED_TRACE(::testing::Message() << "LAS 1." << fc.minor << " format " << fc.format);
    const PointCloud cloud = RandomCloud(5000, fc.gps, fc.rgb, fc.format >= 6);
    LasWriteOptions o;
    o.version_minor = fc.minor;
    o.point_format = fc.format;
    const auto path = dir / "c.las";
    WriteLas(path, cloud, o);
    LasHeaderInfo h;
    const PointCloud back = ReadLas(path, {}, &h);
    EXPECT_EQ(h.version_minor, fc.minor);
    EXPECT_EQ(h.point_format, fc.format);
    EXPECT_EQ(h.point_count, 5000u);
    ExpectSameCloud(cloud, back, fc.gps, fc.rgb);
    // Classes above 31 do not exist in formats 0-5; ours stay below 19.
    EXPECT_EQ(back.classification, cloud.classification);
    EXPECT_FALSE(back.crs_wkt.empty());
    EXPECT_EQ(ProjectedCrs(back.crs_wkt).epsg(), 32617);
    EXPECT_EQ(h.crs_source, fc.minor == 2 ? "geotiff-keys" : "wkt");
    if (fc.format >= 6) {
      ASSERT_NE(back.FindScalar("uncertainty"), nullptr);
      EXPECT_EQ(back.FindScalar("uncertainty")->values, cloud.scalars[0].values);
    }
    std::uint64_t sum = 0;
    for (auto c : h.points_by_return) sum += c;
    EXPECT_EQ(sum, 5000u);
  }
}

TEST(Las, XyzOnlyReadSkipsAttributes) {
  TempDir dir;
  WriteLas(dir / "c.las", RandomCloud(100, true, true, false));
  LasReadOptions o;
  o.xyz_only = true;
  const PointCloud c = ReadLas(dir / "c.las", o);
  EXPECT_EQ(c.size(), 100u);
  EXPECT_TRUE(c.intensity.empty());
  EXPECT_TRUE(c.gps_time.empty());
}

TEST(Las, RejectsCoordinatesOutsideTheIntegerRange) {
  TempDir dir;
  PointCloud c;
  c.xyz = {{0, 0, 0}, {1e7, 0, 0}};
  LasWriteOptions o;
  o.scale = Eigen::Vector3d::Constant(0.001);
  try {
    WriteLas(dir / "wide.las", c, o);
    FAIL() << "expected an error";
  } catch (const InvalidOption& e) {
    EXPECT_NE(std::string(e.what()).find("too wide"), std::string::npos) << e.what();
  }
  EXPECT_FALSE(std::filesystem::exists(dir / "wide.las"));
  o.point_format = 6;
  o.version_minor = 2;
  EXPECT_THROW(o.Check(), InvalidOption);
}

class LasMalformed : public ::testing::Test {
 protected:
  void SetUp() override {
    WriteLas(dir_ / "good.las", RandomCloud(1000, true, true, false));
    good_ = testing::ReadBytes(dir_ / "good.las");
  }
  // Writes `bytes` and expects ReadLas to throw a FileError naming the file and containing `needle`.
  void ExpectError(const std::string& bytes, const std::string& needle) {
    const auto path = dir_ / "bad.las";
    testing::WriteBytes(path, bytes);
    try {
      ReadLas(path);
      FAIL() << "expected an error containing '" << needle << "'";
    } catch (const FileError& e) {
      const std::string what = e.what();
      EXPECT_EQ(what.rfind(path.string(), 0), 0u) << what;
      EXPECT_NE(what.find(needle), std::string::npos) << what;
      EXPECT_EQ(what.find('\n'), std::string::npos) << "one line: " << what;
    }
  }
  template <typename T>
  std::string Patched(std::size_t at, T value) const {
    std::string b = good_;
    std::memcpy(&b[at], &value, sizeof(T));
    return b;
  }
  TempDir dir_;
  std::string good_;
};

TEST_F(LasMalformed, WrongMagic) { ExpectError("LASX" + good_.substr(4), "wrong magic"); }
TEST_F(LasMalformed, Empty) { ExpectError("", "too short"); }
TEST_F(LasMalformed, TruncatedHeader) { ExpectError(good_.substr(0, 100), "truncated LAS header"); }
TEST_F(LasMalformed, TruncatedPoints) { ExpectError(good_.substr(0, good_.size() - 10), "header says 1000 points"); }
TEST_F(LasMalformed, CountThatLies) { ExpectError(Patched<std::uint64_t>(247, 1ull << 40), "header says 1099511627776 points"); }
TEST_F(LasMalformed, UnsupportedVersion) { ExpectError(Patched<std::uint8_t>(25, 9), "unsupported LAS version 1.9"); }
TEST_F(LasMalformed, CompressedLaz) { ExpectError(Patched<std::uint8_t>(104, 0x80 | 7), "LAZ"); }
TEST_F(LasMalformed, WaveformFormat) { ExpectError(Patched<std::uint8_t>(104, 4), "point data format 4 is not supported"); }
TEST_F(LasMalformed, ShortRecord) { ExpectError(Patched<std::uint16_t>(105, 20), "shorter than"); }
TEST_F(LasMalformed, ZeroScale) { ExpectError(Patched<double>(131, 0.0), "scale factor"); }
TEST_F(LasMalformed, NanOffset) { ExpectError(Patched<double>(163, std::nan("")), "offset"); }
TEST_F(LasMalformed, PointOffsetPastTheEnd) { ExpectError(Patched<std::uint32_t>(96, 1u << 30), "offset to point data"); }
TEST_F(LasMalformed, VlrCountThatLies) { ExpectError(Patched<std::uint32_t>(100, 50), "runs past the start of the point data"); }
TEST_F(LasMalformed, HeaderSizeBelowVersion) { ExpectError(Patched<std::uint16_t>(94, 200), "header size 200"); }

TEST_F(LasMalformed, RandomCorruptionNeverCrashes) {
  std::mt19937 rng(5);
  for (int i = 0; i < 300; ++i) {
    std::string b = good_;
    for (int k = 0; k < 4; ++k) b[rng() % 400] = char(rng());
    if (rng() % 3 == 0) b.resize(rng() % b.size());
    testing::WriteBytes(dir_ / "fuzz.las", b);
    try {
      const PointCloud c = ReadLas(dir_ / "fuzz.las");
      EXPECT_LE(c.size() * 20, b.size());
    } catch (const FileError&) {
    }
  }
}

TEST(LasReal, AutzenFormats3And7AgreeAndTheirCrsIsOregonLambertFeet) {
  WAMI_REQUIRE_SHARED_DATA("lidar/autzen_trim.las");
  LasHeaderInfo h3, h7;
  const PointCloud a = ReadLas(testing::SharedData() / "lidar/autzen_trim.las", {}, &h3);
  const PointCloud b = ReadLas(testing::SharedData() / "lidar/autzen_trim_7.las", {}, &h7);
  EXPECT_EQ(h3.point_format, 3);
  EXPECT_EQ(h7.point_format, 7);
  EXPECT_EQ(h7.version_minor, 4);
  ASSERT_EQ(a.size(), 110000u);
  ASSERT_EQ(b.size(), 110000u);
  for (std::size_t i = 0; i < a.size(); i += 97) {
    ASSERT_EQ(a.xyz[i], b.xyz[i]);
    ASSERT_EQ(a.intensity[i], b.intensity[i]);
    ASSERT_EQ(a.rgb[i], b.rgb[i]);
  }
  const auto box = a.Bounds();
  EXPECT_NEAR(box.min().x(), 636001.76, 1e-6);
  EXPECT_NEAR(box.max().z(), 520.51, 1e-6);
  const ProjectedCrs crs(a.crs_wkt);
  EXPECT_NEAR(crs.metres_per_unit(), 0.3048, 1e-12);
  // The same CRS read through the GeoTIFF keys (GDAL's interpretation) places a point identically.
  LasReadOptions keys;
  keys.prefer_geotiff_keys = true;
  const LasHeaderInfo hk = ReadLasHeader(testing::SharedData() / "lidar/autzen_trim.las", keys);
  EXPECT_EQ(hk.crs_source, "geotiff-keys");
  const ProjectedCrs from_keys(hk.crs_wkt);
  const Geodetic g = crs.GeodeticFromProjected(a.xyz[0]);
  EXPECT_LT((from_keys.ProjectedFromGeodetic(g) - a.xyz[0]).norm(), 0.01);
  // Eugene, Oregon.
  EXPECT_NEAR(g.lat * 180 / M_PI, 44.05, 0.05);
  EXPECT_NEAR(g.lon * 180 / M_PI, -123.07, 0.05);
}

TEST(LasReal, RewritingARealFileKeepsItsPointsAndCrs) {
  WAMI_REQUIRE_SHARED_DATA("lidar/autzen_trim.las");
  TempDir dir;
  const PointCloud a = ReadLas(testing::SharedData() / "lidar/autzen_trim.las");
  LasWriteOptions o;
  o.scale = Eigen::Vector3d::Constant(0.01);
  WriteLas(dir / "copy.las", a, o);
  const PointCloud b = ReadLas(dir / "copy.las");
  ExpectSameCloud(a, b, true, true);
  EXPECT_EQ(ProjectedCrs(b.crs_wkt).metres_per_unit(), 0.3048);
}

}  // namespace
}  // namespace wami
