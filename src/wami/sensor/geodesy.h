// Geodesy through PROJ: WGS84 geodetic <-> ECEF <-> local ENU, and geodetic <-> any projected CRS
// (UTM in any zone, national grids, US-feet systems), with the EPSG code kept where there is one.
//
// Units: geodetic latitude/longitude in radians, ellipsoidal height in metres (WGS84); ECEF and ENU in
// metres; projected coordinates in the CRS's own linear unit (metres_per_unit() converts), heights passed
// through unchanged. Each object owns its PROJ context: use one object per thread (they are movable,
// not copyable).
#pragma once

#include <Eigen/Core>
#include <memory>
#include <optional>
#include <string>

namespace wami {

struct Geodetic {
  double lat = 0.0;     // radians, WGS84
  double lon = 0.0;     // radians, WGS84
  double height = 0.0;  // metres above the WGS84 ellipsoid
  static Geodetic FromDegrees(double lat_deg, double lon_deg, double height_m);
};

namespace detail {
struct ProjHandle;  // a PJ_CONTEXT and one PJ operation
}

// WGS84 geodetic <-> ECEF, and the local East-North-Up frame about `origin`.
class LocalFrame {
 public:
  explicit LocalFrame(const Geodetic& origin);
  ~LocalFrame();
  LocalFrame(LocalFrame&&) noexcept;
  LocalFrame& operator=(LocalFrame&&) noexcept;

  const Geodetic& origin() const { return origin_; }
  Eigen::Vector3d EcefFromGeodetic(const Geodetic& g) const;
  Geodetic GeodeticFromEcef(const Eigen::Vector3d& ecef) const;
  Eigen::Vector3d EnuFromGeodetic(const Geodetic& g) const;
  Geodetic GeodeticFromEnu(const Eigen::Vector3d& enu) const;
  Eigen::Vector3d EnuFromEcef(const Eigen::Vector3d& ecef) const;
  Eigen::Vector3d EcefFromEnu(const Eigen::Vector3d& enu) const;

 private:
  Geodetic origin_;
  std::unique_ptr<detail::ProjHandle> cart_;         // geodetic (radians) <-> ECEF
  std::unique_ptr<detail::ProjHandle> topocentric_;  // ECEF <-> ENU about origin
};

// Rotation taking ENU vectors at (lat, lon) to ECEF vectors (pure geometry, no PROJ needed).
Eigen::Matrix3d EcefFromEnuRotation(double lat, double lon);

// Scale and convergence of a projection at a point (PROJ's proj_factors).
struct GridFactors {
  double meridian_convergence = 0.0;  // radians: angle from grid north to true north, PROJ's sign
  double meridian_scale = 1.0;        // scale along the meridian
  double parallel_scale = 1.0;        // scale along the parallel
};

// A projected CRS, and the conversion from/to WGS84 geodetic coordinates.
class ProjectedCrs {
 public:
  // `definition`: "EPSG:32617", a WKT string, a PROJ string, or anything proj_create accepts.
  // Throws wami::Error if it is not a projected CRS PROJ knows.
  explicit ProjectedCrs(const std::string& definition);
  static ProjectedCrs Utm(int zone, bool north);  // WGS84 / UTM, EPSG 326zz / 327zz
  static ProjectedCrs UtmFor(const Geodetic& g);  // the standard zone containing g (Norway/Svalbard too)
  ~ProjectedCrs();
  ProjectedCrs(ProjectedCrs&&) noexcept;
  ProjectedCrs& operator=(ProjectedCrs&&) noexcept;

  const std::string& name() const { return name_; }
  const std::string& wkt() const { return wkt_; }  // WKT2:2019
  std::optional<int> epsg() const { return epsg_; }
  double metres_per_unit() const { return metres_per_unit_; }
  const std::string& unit_name() const { return unit_name_; }

  Eigen::Vector3d ProjectedFromGeodetic(const Geodetic& g) const;
  Geodetic GeodeticFromProjected(const Eigen::Vector3d& xyz) const;
  GridFactors Factors(const Geodetic& g) const;
  // Rotation from local true east-north-up axes at `g` to the grid's easting-northing-up axes (a turn
  // about up by the grid bearing of true north, found numerically, so it never depends on a sign
  // convention). Lengths are not scaled: multiply by the grid scale factor for that.
  Eigen::Matrix3d GridFromEnu(const Geodetic& g) const;

 private:
  ProjectedCrs() = default;
  void Init(const std::string& definition);
  std::unique_ptr<detail::ProjHandle> crs_;         // the CRS object
  std::unique_ptr<detail::ProjHandle> transform_;   // EPSG:4979 -> CRS, x = easting
  std::string name_, wkt_, unit_name_;
  std::optional<int> epsg_;
  double metres_per_unit_ = 1.0;
};

// What a CRS definition is, for `wami info` and validation.
struct CrsDescription {
  std::string name;
  std::string type;  // "projected", "geographic 2D", "geographic 3D", "geocentric", "compound", ...
  std::optional<int> epsg;
  std::string linear_unit;  // of the horizontal axes when projected ("metre", "foot", "US survey foot")
  double metres_per_unit = 1.0;
  std::string datum;
};
// Throws wami::Error with PROJ's reason when `definition` is not a CRS.
CrsDescription DescribeCrs(const std::string& definition);

// The CRS two inputs share: `a` when given, else `b` (empty when neither says). Throws wami::Error
// "<stage>: the <a_name>'s CRS (..) differs from the <b_name>'s (..)" when both are given and are not the
// same CRS (the same name and unit; the same WKT need not be written alike).
std::string CommonCrs(const std::string& a, const std::string& a_name, const std::string& b, const std::string& b_name,
                      const std::string& stage);

}  // namespace wami
