#include "wami/io/ply.h"

#include <gtest/gtest.h>

#include <random>

#include "wami/core/error.h"
#include "wami/core/testing.h"

namespace wami {
namespace {

using testing::TempDir;

PointCloud SmallCloud() {
  PointCloud c;
  for (int i = 0; i < 50; ++i) {
    c.xyz.emplace_back(329000.125 + i, 4429000.5 - i, 250.25 + 0.5 * i);
    c.intensity.push_back(std::uint16_t(100 * i));
    c.classification.push_back(std::uint8_t(i % 7));
    c.rgb.push_back({std::uint16_t(i * 1000), 7, 65535});
  }
  c.scalars.push_back({"uncertainty", std::vector<float>(50, 0.25f)});
  c.crs_wkt = "PROJCRS[\"WGS 84 / UTM zone 17N\",\n  ID[\"EPSG\",32617]]";
  return c;
}

TriangleMesh SmallMesh() {
  TriangleMesh m;
  m.vertices = {{0, 0, 0}, {1, 0, 0}, {1, 1, 0.5}, {0, 1, 0.25}};
  m.faces = {{0, 1, 2}, {0, 2, 3}};
  m.vertex_normals = {{0, 0, 1}, {0, 0, 1}, {0, 0, 1}, {0, 0, 1}};
  m.vertex_scalars.push_back({"uncertainty", {0.1f, 0.2f, 0.3f, 0.4f}});
  return m;
}

TEST(Ply, PointCloudRoundTripsInBinaryAndAscii) {
  TempDir dir;
  const PointCloud c = SmallCloud();
  for (bool binary : {true, false}) {
    PlyWriteOptions o;
    o.binary = binary;
    WritePlyPointCloud(dir / "c.ply", c, o);
    const PointCloud b = ReadPlyPointCloud(dir / "c.ply");
    ASSERT_EQ(b.size(), c.size());
    for (std::size_t i = 0; i < c.size(); ++i) EXPECT_EQ(b.xyz[i], c.xyz[i]);
    EXPECT_EQ(b.intensity, c.intensity);
    EXPECT_EQ(b.classification, c.classification);
    EXPECT_EQ(b.rgb, c.rgb);
    ASSERT_NE(b.FindScalar("uncertainty"), nullptr);
    EXPECT_EQ(b.FindScalar("uncertainty")->values, c.scalars[0].values);
    EXPECT_NE(b.crs_wkt.find("EPSG\",32617"), std::string::npos) << b.crs_wkt;
    EXPECT_EQ(ReadPlyHeader(dir / "c.ply").format, binary ? "binary_little_endian" : "ascii");
  }
}

TEST(Ply, Float32WithOffsetKeepsUtmPrecision) {
  TempDir dir;
  const PointCloud c = SmallCloud();
  PlyWriteOptions o;
  o.float32 = true;
  o.offset = Eigen::Vector3d(329000, 4429000, 0);
  WritePlyPointCloud(dir / "c.ply", c, o);
  const PointCloud b = ReadPlyPointCloud(dir / "c.ply");
  for (std::size_t i = 0; i < c.size(); ++i) EXPECT_LT((b.xyz[i] - c.xyz[i]).norm(), 1e-4);
}

TEST(Ply, MeshRoundTripsAndCountsArea) {
  TempDir dir;
  const TriangleMesh m = SmallMesh();
  for (bool binary : {true, false}) {
    PlyWriteOptions o;
    o.binary = binary;
    WritePlyMesh(dir / "m.ply", m, o);
    const TriangleMesh b = ReadPlyMesh(dir / "m.ply");
    EXPECT_EQ(b.vertices, m.vertices);
    EXPECT_EQ(b.faces, m.faces);
    EXPECT_EQ(b.vertex_normals.size(), 4u);
    EXPECT_EQ(b.vertex_scalars.at(0).values, m.vertex_scalars[0].values);
  }
  EXPECT_NEAR(m.SurfaceArea(), 0.5 * std::sqrt(1.25) + 0.5 * std::sqrt(1 + 0.0625 + 0.0625 * 0) * 1.0, 0.2);
  // Point-cloud files are not meshes.
  WritePlyPointCloud(dir / "c.ply", SmallCloud());
  EXPECT_THROW(ReadPlyMesh(dir / "c.ply"), FileError);
}

TEST(Ply, ReadsBigEndianAndQuadsFromOtherTools) {
  TempDir dir;
  std::string body;
  auto be_float = [&](float f) {
    std::uint32_t u;
    std::memcpy(&u, &f, 4);
    for (int k = 3; k >= 0; --k) body.push_back(char((u >> (8 * k)) & 0xFF));
  };
  auto be_int = [&](std::int32_t v) {
    for (int k = 3; k >= 0; --k) body.push_back(char((std::uint32_t(v) >> (8 * k)) & 0xFF));
  };
  const float v[4][3] = {{0, 0, 0}, {2, 0, 0}, {2, 3, 0}, {0, 3, 0}};
  for (auto& p : v)
    for (float x : p) be_float(x);
  body.push_back(4);
  for (int i = 0; i < 4; ++i) be_int(i);
  testing::WriteBytes(dir / "q.ply", "ply\nformat binary_big_endian 1.0\nelement vertex 4\nproperty float x\nproperty float y\n"
                                     "property float z\nelement face 1\nproperty list uchar int vertex_index\nend_header\n" + body);
  const TriangleMesh m = ReadPlyMesh(dir / "q.ply");
  EXPECT_EQ(m.faces.size(), 2u);
  EXPECT_NEAR(m.SurfaceArea(), 6.0, 1e-12);
  EXPECT_EQ(m.vertices[2], Eigen::Vector3d(2, 3, 0));
}

class PlyMalformed : public ::testing::Test {
 protected:
  void ExpectError(const std::string& bytes, const std::string& needle, bool mesh = false) {
    const auto path = dir_ / "bad.ply";
    testing::WriteBytes(path, bytes);
    try {
      if (mesh) ReadPlyMesh(path);
      else ReadPlyPointCloud(path);
      FAIL() << "expected an error containing '" << needle << "'";
    } catch (const FileError& e) {
      const std::string what = e.what();
      EXPECT_EQ(what.rfind(path.string(), 0), 0u) << what;
      EXPECT_NE(what.find(needle), std::string::npos) << what;
      EXPECT_EQ(what.find('\n'), std::string::npos) << what;
    }
  }
  TempDir dir_;
  const std::string ascii_header_ = "ply\nformat ascii 1.0\nelement vertex 2\nproperty double x\nproperty double y\nproperty double z\n";
};

TEST_F(PlyMalformed, WrongMagic) { ExpectError("plx\nformat ascii 1.0\nend_header\n", "wrong magic"); }
TEST_F(PlyMalformed, NoEndHeader) { ExpectError("ply\nformat ascii 1.0\nelement vertex 2\n", "end_header"); }
TEST_F(PlyMalformed, UnknownType) { ExpectError("ply\nformat ascii 1.0\nelement vertex 1\nproperty quad x\nend_header\n1\n", "bad property"); }
TEST_F(PlyMalformed, AsciiCountThatLies) { ExpectError(ascii_header_ + "end_header\n1 2 3\n", "truncated"); }
TEST_F(PlyMalformed, AsciiNotANumber) { ExpectError(ascii_header_ + "end_header\n1 2 3\n4 five 6\n", "not a number"); }
TEST_F(PlyMalformed, NanCoordinate) { ExpectError(ascii_header_ + "end_header\n1 2 3\nnan 5 6\n", "non-finite"); }
TEST_F(PlyMalformed, HugeBinaryCount) {
  ExpectError("ply\nformat binary_little_endian 1.0\nelement vertex 999999999999\nproperty float x\nproperty float y\n"
              "property float z\nend_header\n" + std::string(24, '\0'), "header says 999999999999");
}
TEST_F(PlyMalformed, FaceIndexOutOfRange) {
  ExpectError(ascii_header_ + "element face 1\nproperty list uchar int vertex_indices\nend_header\n0 0 0\n1 1 1\n3 0 1 7\n",
              "references vertex 7 but there are only 2", true);
}
TEST_F(PlyMalformed, NoVertexElement) { ExpectError("ply\nformat ascii 1.0\nelement point 1\nproperty float x\nend_header\n1\n", "no 'vertex'"); }

TEST_F(PlyMalformed, RandomCorruptionNeverCrashes) {
  WritePlyMesh(dir_ / "good.ply", SmallMesh());
  const std::string good = testing::ReadBytes(dir_ / "good.ply");
  std::mt19937 rng(9);
  for (int i = 0; i < 300; ++i) {
    std::string b = good;
    for (int k = 0; k < 3; ++k) b[rng() % b.size()] = char(rng());
    if (rng() % 3 == 0) b.resize(rng() % b.size());
    testing::WriteBytes(dir_ / "fuzz.ply", b);
    try {
      ReadPlyMesh(dir_ / "fuzz.ply");
    } catch (const FileError&) {
    }
  }
}

TEST(PlyReal, MaptkLandmarks) {
  WAMI_REQUIRE_SHARED_DATA("clif2007/maptk_reference/ba_output/landmarks.ply");
  const PointCloud c = ReadPlyPointCloud(testing::SharedData() / "clif2007/maptk_reference/ba_output/landmarks.ply");
  EXPECT_EQ(c.size(), 4280u);
  ASSERT_NE(c.FindScalar("track_id"), nullptr);
  EXPECT_LT((c.xyz[0] - Eigen::Vector3d(-384.602, -266.175, 100.656)).norm(), 1e-9) << c.xyz[0].transpose();
}

}  // namespace
}  // namespace wami
