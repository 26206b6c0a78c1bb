#include "wami/sensor/geodesy.h"

#include <gtest/gtest.h>

#include <numbers>
#include <random>

#include "wami/core/error.h"
#include "wami/sensor/attitude.h"

namespace wami {
namespace {

constexpr double kDeg = std::numbers::pi / 180.0;

// Distance in metres between two geodetic points, through ECEF.
double Metres(const LocalFrame& f, const Geodetic& a, const Geodetic& b) {
  return (f.EcefFromGeodetic(a) - f.EcefFromGeodetic(b)).norm();
}

TEST(Geodesy, KnownEcefValues) {
  const LocalFrame f(Geodetic{});
  const Eigen::Vector3d e = f.EcefFromGeodetic(Geodetic{0, 0, 0});
  EXPECT_NEAR(e.x(), 6378137.0, 1e-6);
  const Eigen::Vector3d pole = f.EcefFromGeodetic(Geodetic::FromDegrees(90, 0, 0));
  EXPECT_NEAR(pole.z(), 6356752.314245, 1e-5);
}

TEST(Geodesy, GeodeticEcefEnuRoundTripsEverywhereProperty) {
  std::mt19937 rng(11);
  std::uniform_real_distribution<double> lat(-90, 90), lon(-180, 180), h(-100, 12000), d(-20000, 20000);
  std::vector<Geodetic> origins = {Geodetic::FromDegrees(0, 0, 0), Geodetic::FromDegrees(89.9999, 10, 100),
                                   Geodetic::FromDegrees(-90, 0, 0), Geodetic::FromDegrees(90, 0, 0),
                                   Geodetic::FromDegrees(40, -83, 250)};
  for (int i = 0; i < 50; ++i) origins.push_back(Geodetic::FromDegrees(lat(rng), lon(rng), h(rng)));
  for (const auto& o : origins) {
    const LocalFrame f(o);
    EXPECT_LT(f.EnuFromGeodetic(o).norm(), 1e-6);
    for (int i = 0; i < 20; ++i) {
      const Eigen::Vector3d enu(d(rng), d(rng), h(rng));
      const Geodetic g = f.GeodeticFromEnu(enu);
      EXPECT_LT((f.EnuFromGeodetic(g) - enu).norm(), 1e-3);
      EXPECT_LT(Metres(f, f.GeodeticFromEcef(f.EcefFromGeodetic(g)), g), 1e-3);
    }
  }
}

TEST(Geodesy, EnuAxesAgreeWithTheRotation) {
  const Geodetic o = Geodetic::FromDegrees(40, -83, 200);
  const LocalFrame f(o);
  const Eigen::Matrix3d r = EcefFromEnuRotation(o.lat, o.lon);
  const Eigen::Vector3d up = f.EcefFromEnu({0, 0, 1}) - f.EcefFromEnu({0, 0, 0});
  const Eigen::Vector3d east = f.EcefFromEnu({1, 0, 0}) - f.EcefFromEnu({0, 0, 0});
  EXPECT_LT((up - r.col(2)).norm(), 1e-6);
  EXPECT_LT((east - r.col(0)).norm(), 1e-6);
}

TEST(Geodesy, UtmRoundTripsIncludingZoneEdges) {
  std::mt19937 rng(12);
  std::uniform_real_distribution<double> lat(-79.5, 83.5), frac(0, 1);
  const LocalFrame f(Geodetic{});
  for (int zone = 1; zone <= 60; zone += 1) {
    for (bool north : {true, false}) {
      const ProjectedCrs utm = ProjectedCrs::Utm(zone, north);
      EXPECT_EQ(*utm.epsg(), (north ? 32600 : 32700) + zone);
      EXPECT_EQ(utm.metres_per_unit(), 1.0);
      const double west = -180.0 + 6.0 * (zone - 1);
      for (double edge_lon : {west - 0.2, west + 1e-7, west + 3.0, west + 6.0 - 1e-7, west + 6.2}) {
        const double la = north ? std::abs(lat(rng)) : -std::abs(lat(rng));
        const Geodetic g = Geodetic::FromDegrees(la, edge_lon, 300 * frac(rng));
        const Eigen::Vector3d xyz = utm.ProjectedFromGeodetic(g);
        EXPECT_NEAR(xyz.z(), g.height, 1e-6) << "heights pass through";
        EXPECT_LT(Metres(f, utm.GeodeticFromProjected(xyz), g), 1e-3) << "zone " << zone << " lon " << edge_lon;
      }
    }
  }
}

TEST(Geodesy, UtmZoneSelectionAndKnownCoordinate) {
  const Geodetic columbus = Geodetic::FromDegrees(40.0, -83.0, 250);
  const ProjectedCrs utm = ProjectedCrs::UtmFor(columbus);
  EXPECT_EQ(*utm.epsg(), 32617);
  // Independent check on the zone's central meridian (81 W): easting 500 km, northing k0 times the
  // meridian arc length (series to e^6, sub-millimetre at these latitudes).
  const Geodetic on_meridian = Geodetic::FromDegrees(40.0, -81.0, 250);
  const Eigen::Vector3d xyz = utm.ProjectedFromGeodetic(on_meridian);
  const double a = 6378137.0, f = 1 / 298.257223563, e2 = f * (2 - f), e4 = e2 * e2, e6 = e4 * e2;
  const double p = on_meridian.lat;
  const double arc = a * ((1 - e2 / 4 - 3 * e4 / 64 - 5 * e6 / 256) * p -
                          (3 * e2 / 8 + 3 * e4 / 32 + 45 * e6 / 1024) * std::sin(2 * p) +
                          (15 * e4 / 256 + 45 * e6 / 1024) * std::sin(4 * p) - (35 * e6 / 3072) * std::sin(6 * p));
  EXPECT_NEAR(xyz.x(), 500000.0, 1e-6);
  EXPECT_NEAR(xyz.y(), 0.9996 * arc, 2e-3);
  // West of the central meridian, easting below 500 km.
  EXPECT_LT(utm.ProjectedFromGeodetic(columbus).x(), 500000.0);
  EXPECT_EQ(*ProjectedCrs::UtmFor(Geodetic::FromDegrees(60, 5, 0)).epsg(), 32632);   // Norway
  EXPECT_EQ(*ProjectedCrs::UtmFor(Geodetic::FromDegrees(78, 15, 0)).epsg(), 32633);  // Svalbard 33N
  EXPECT_EQ(*ProjectedCrs::UtmFor(Geodetic::FromDegrees(-33.9, 18.4, 0)).epsg(), 32734);
  const GridFactors gf = utm.Factors(columbus);
  EXPECT_GT(gf.meridian_scale, 0.9996);
  EXPECT_NE(gf.meridian_convergence, 0.0);
}

TEST(Geodesy, UsFeetAndNationalGridsFromWkt) {
  // Oregon GIC Lambert, international feet, the CRS of the Autzen LIDAR.
  const ProjectedCrs oregon("EPSG:2994");
  EXPECT_NEAR(oregon.metres_per_unit(), 0.3048, 1e-12);
  const Geodetic g = Geodetic::FromDegrees(44.05, -123.07, 130);
  const Eigen::Vector3d xyz = oregon.ProjectedFromGeodetic(g);
  const LocalFrame f(g);
  EXPECT_LT(Metres(f, oregon.GeodeticFromProjected(xyz), g), 1e-3);
  // Same CRS from its WKT keeps its identity.
  const ProjectedCrs again(oregon.wkt());
  EXPECT_EQ(again.epsg(), 2994);
  EXPECT_LT((again.ProjectedFromGeodetic(g) - xyz).norm(), 1e-6);
  // National grids: Lambert-93 (RGF93, no datum shift) to 1 mm; the British National Grid goes through
  // a 7-parameter Helmert shift whose inverse PROJ applies approximately (~1 mm), hence 3 mm there.
  const ProjectedCrs lambert93("EPSG:2154");
  const Geodetic paris = Geodetic::FromDegrees(48.85, 2.35, 80);
  EXPECT_LT(Metres(f, lambert93.GeodeticFromProjected(lambert93.ProjectedFromGeodetic(paris)), paris), 1e-3);
  const ProjectedCrs bng("EPSG:27700");
  const Geodetic london = Geodetic::FromDegrees(51.5, -0.12, 50);
  EXPECT_LT(Metres(f, bng.GeodeticFromProjected(bng.ProjectedFromGeodetic(london)), london), 3e-3);
  const ProjectedCrs ohio("EPSG:3735");  // NAD83 / Ohio South (ftUS)
  EXPECT_NEAR(ohio.metres_per_unit(), 1200.0 / 3937.0, 1e-12);
  EXPECT_NE(ohio.unit_name().find("US survey foot"), std::string::npos) << ohio.unit_name();
}

TEST(Geodesy, RejectsWhatIsNotAProjectedCrs) {
  EXPECT_THROW(ProjectedCrs("EPSG:4326"), Error);
  EXPECT_THROW(ProjectedCrs("not a crs at all"), Error);
  EXPECT_THROW(ProjectedCrs::Utm(61, true), Error);
  const CrsDescription d = DescribeCrs("EPSG:4979");
  EXPECT_EQ(d.type, "geographic 3D");
  EXPECT_THROW(DescribeCrs("garbage"), Error);
}

}  // namespace
}  // namespace wami

namespace wami {
namespace {

TEST(GridFromEnu, MovesTrueNorthAndEastOntoTheGrid) {
  const ProjectedCrs utm("EPSG:32617");
  for (double lon_deg : {-83.0, -81.0, -79.5}) {
    const Geodetic g = Geodetic::FromDegrees(39.96, lon_deg, 200.0);
    const Eigen::Matrix3d grid_from_enu = utm.GridFromEnu(g);
    EXPECT_NEAR((grid_from_enu.transpose() * grid_from_enu - Eigen::Matrix3d::Identity()).norm(), 0, 1e-12);
    const LocalFrame local(g);
    const Eigen::Vector3d p0 = utm.ProjectedFromGeodetic(g);
    const double k = utm.Factors(g).meridian_scale;
    for (const Eigen::Vector3d& enu : {Eigen::Vector3d(0, 100, 0), Eigen::Vector3d(100, 0, 0)}) {
      const Eigen::Vector3d p = utm.ProjectedFromGeodetic(local.GeodeticFromEnu(enu));
      // 100 m at 200 m above the ellipsoid is 3 mm longer than on it (h / R): the grid is at sea level.
      EXPECT_NEAR(((p - p0).head<2>() - k * (grid_from_enu * enu).head<2>()).norm(), 0.0, 4e-3) << lon_deg;
    }
    // Meridians converge towards the pole: west of the central meridian (-81) true north points east of
    // grid north (a positive grid bearing, -(lon - lon0) sin(lat)); its magnitude is PROJ's convergence.
    const double bearing = std::atan2(grid_from_enu(0, 1), grid_from_enu(1, 1));
    EXPECT_NEAR(std::abs(bearing), std::abs(utm.Factors(g).meridian_convergence), 1e-7);
    EXPECT_NEAR(bearing, -DegToRad(lon_deg + 81.0) * std::sin(DegToRad(39.96)), 2e-4);
  }
}

}  // namespace
}  // namespace wami
