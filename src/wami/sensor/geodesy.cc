#include "wami/sensor/geodesy.h"

#include <proj.h>

#include <Eigen/Geometry>
#include <cmath>
#include <numbers>

#include "spdlog/fmt/fmt.h"
#include "wami/core/error.h"

namespace wami {

namespace detail {
struct ProjHandle {
  PJ_CONTEXT* ctx = nullptr;
  PJ* pj = nullptr;
  ProjHandle() {
    ctx = proj_context_create();
    proj_log_level(ctx, PJ_LOG_NONE);
  }
  ~ProjHandle() {
    if (pj) proj_destroy(pj);
    if (ctx) proj_context_destroy(ctx);
  }
  ProjHandle(const ProjHandle&) = delete;
  ProjHandle& operator=(const ProjHandle&) = delete;
  std::string LastError() const {
    const int err = proj_context_errno(ctx);
    const char* s = err ? proj_context_errno_string(ctx, err) : nullptr;
    return s ? s : "unknown PROJ error";
  }
};
}  // namespace detail

namespace {
using detail::ProjHandle;

std::unique_ptr<ProjHandle> CreateOperation(const std::string& definition) {
  auto h = std::make_unique<ProjHandle>();
  h->pj = proj_create(h->ctx, definition.c_str());
  if (!h->pj) throw Error("PROJ cannot create '" + definition + "': " + h->LastError());
  return h;
}

Eigen::Vector3d Trans(const ProjHandle& h, PJ_DIRECTION dir, const Eigen::Vector3d& in, const char* what) {
  PJ_COORD c = proj_coord(in.x(), in.y(), in.z(), 0);
  proj_errno_reset(h.pj);
  const PJ_COORD out = proj_trans(h.pj, dir, c);
  const Eigen::Vector3d r(out.v[0], out.v[1], out.v[2]);
  if (!r.allFinite() || std::abs(r.x()) == HUGE_VAL) {
    throw Error(fmt::format("{}: cannot transform ({:.6f}, {:.6f}, {:.3f}): {}", what, in.x(), in.y(), in.z(),
                            h.LastError()));
  }
  return r;
}

std::string Deg(double rad) { return fmt::format("{:.15g}", rad * 180.0 / std::numbers::pi); }

// A CRS's horizontal part: the first component of a compound CRS, or itself (a new reference).
PJ* HorizontalCrs(PJ_CONTEXT* ctx, const PJ* crs) {
  if (proj_get_type(crs) == PJ_TYPE_COMPOUND_CRS) return proj_crs_get_sub_crs(ctx, crs, 0);
  return proj_clone(ctx, crs);
}

std::optional<int> EpsgOf(PJ_CONTEXT* ctx, const PJ* crs) {
  const char* auth = proj_get_id_auth_name(crs, 0);
  const char* code = proj_get_id_code(crs, 0);
  if (auth && code && std::string(auth) == "EPSG") return std::atoi(code);
  // No identifier in the definition (a bare WKT1 or PROJ string): ask PROJ's database for a match.
  int* confidence = nullptr;
  PJ_OBJ_LIST* matches = proj_identify(ctx, crs, "EPSG", nullptr, &confidence);
  std::optional<int> result;
  if (matches) {
    if (proj_list_get_count(matches) > 0 && confidence && confidence[0] >= 70) {
      PJ* best = proj_list_get(ctx, matches, 0);
      if (const char* c = proj_get_id_code(best, 0)) result = std::atoi(c);
      proj_destroy(best);
    }
    proj_list_destroy(matches);
  }
  if (confidence) proj_int_list_destroy(confidence);
  return result;
}

void LinearUnit(PJ_CONTEXT* ctx, const PJ* crs, std::string* name, double* metres) {
  *name = "metre";
  *metres = 1.0;
  PJ* cs = proj_crs_get_coordinate_system(ctx, crs);
  if (!cs) return;
  const char* unit_name = nullptr;
  double factor = 1.0;
  if (proj_cs_get_axis_info(ctx, cs, 0, nullptr, nullptr, nullptr, &factor, &unit_name, nullptr, nullptr)) {
    if (unit_name) *name = unit_name;
    *metres = factor;
  }
  proj_destroy(cs);
}

std::string TypeName(PJ_TYPE t) {
  switch (t) {
    case PJ_TYPE_PROJECTED_CRS: return "projected";
    case PJ_TYPE_GEOGRAPHIC_2D_CRS: return "geographic 2D";
    case PJ_TYPE_GEOGRAPHIC_3D_CRS: return "geographic 3D";
    case PJ_TYPE_GEOCENTRIC_CRS: return "geocentric";
    case PJ_TYPE_COMPOUND_CRS: return "compound";
    case PJ_TYPE_VERTICAL_CRS: return "vertical";
    case PJ_TYPE_ENGINEERING_CRS: return "engineering";
    case PJ_TYPE_BOUND_CRS: return "bound";
    default: return "other";
  }
}
}  // namespace

Geodetic Geodetic::FromDegrees(double lat_deg, double lon_deg, double height_m) {
  return {lat_deg * std::numbers::pi / 180.0, lon_deg * std::numbers::pi / 180.0, height_m};
}

// ---------------------------------------------------------------------------------------------------
LocalFrame::LocalFrame(const Geodetic& origin) : origin_(origin) {
  cart_ = CreateOperation("+proj=cart +ellps=WGS84");
  topocentric_ = CreateOperation(fmt::format("+proj=topocentric +ellps=WGS84 +lat_0={} +lon_0={} +h_0={:.6f}",
                                             Deg(origin.lat), Deg(origin.lon), origin.height));
}
LocalFrame::~LocalFrame() = default;
LocalFrame::LocalFrame(LocalFrame&&) noexcept = default;
LocalFrame& LocalFrame::operator=(LocalFrame&&) noexcept = default;

Eigen::Vector3d LocalFrame::EcefFromGeodetic(const Geodetic& g) const {
  return Trans(*cart_, PJ_FWD, {g.lon, g.lat, g.height}, "geodetic to ECEF");
}
Geodetic LocalFrame::GeodeticFromEcef(const Eigen::Vector3d& ecef) const {
  const Eigen::Vector3d r = Trans(*cart_, PJ_INV, ecef, "ECEF to geodetic");
  return {r.y(), r.x(), r.z()};
}
Eigen::Vector3d LocalFrame::EnuFromEcef(const Eigen::Vector3d& ecef) const {
  return Trans(*topocentric_, PJ_FWD, ecef, "ECEF to ENU");
}
Eigen::Vector3d LocalFrame::EcefFromEnu(const Eigen::Vector3d& enu) const {
  return Trans(*topocentric_, PJ_INV, enu, "ENU to ECEF");
}
Eigen::Vector3d LocalFrame::EnuFromGeodetic(const Geodetic& g) const { return EnuFromEcef(EcefFromGeodetic(g)); }
Geodetic LocalFrame::GeodeticFromEnu(const Eigen::Vector3d& enu) const { return GeodeticFromEcef(EcefFromEnu(enu)); }

Eigen::Matrix3d EcefFromEnuRotation(double lat, double lon) {
  const double sl = std::sin(lat), cl = std::cos(lat), so = std::sin(lon), co = std::cos(lon);
  Eigen::Matrix3d r;
  r.col(0) = Eigen::Vector3d(-so, co, 0);                 // east
  r.col(1) = Eigen::Vector3d(-sl * co, -sl * so, cl);     // north
  r.col(2) = Eigen::Vector3d(cl * co, cl * so, sl);       // up
  return r;
}

// ---------------------------------------------------------------------------------------------------
ProjectedCrs::ProjectedCrs(const std::string& definition) { Init(definition); }
ProjectedCrs::~ProjectedCrs() = default;
ProjectedCrs::ProjectedCrs(ProjectedCrs&&) noexcept = default;
ProjectedCrs& ProjectedCrs::operator=(ProjectedCrs&&) noexcept = default;

ProjectedCrs ProjectedCrs::Utm(int zone, bool north) {
  if (zone < 1 || zone > 60) throw Error(fmt::format("UTM zone must be in 1..60, got {}", zone));
  return ProjectedCrs(fmt::format("EPSG:{}", (north ? 32600 : 32700) + zone));
}

ProjectedCrs ProjectedCrs::UtmFor(const Geodetic& g) {
  const double lat = g.lat * 180.0 / std::numbers::pi;
  double lon = std::fmod(g.lon * 180.0 / std::numbers::pi + 180.0, 360.0);
  if (lon < 0) lon += 360.0;
  lon -= 180.0;
  int zone = std::min(60, static_cast<int>(std::floor((lon + 180.0) / 6.0)) + 1);
  if (lat >= 56 && lat < 64 && lon >= 3 && lon < 12) zone = 32;  // Norway
  if (lat >= 72 && lat < 84) {                                   // Svalbard
    if (lon >= 0 && lon < 9) zone = 31;
    else if (lon >= 9 && lon < 21) zone = 33;
    else if (lon >= 21 && lon < 33) zone = 35;
    else if (lon >= 33 && lon < 42) zone = 37;
  }
  return Utm(zone, g.lat >= 0);
}

void ProjectedCrs::Init(const std::string& definition) {
  crs_ = std::make_unique<ProjHandle>();
  PJ* obj = proj_create(crs_->ctx, definition.c_str());
  if (!obj) throw Error("not a CRS PROJ knows ('" + definition.substr(0, 60) + "'): " + crs_->LastError());
  PJ* horizontal = HorizontalCrs(crs_->ctx, obj);
  proj_destroy(obj);
  if (!horizontal || proj_get_type(horizontal) != PJ_TYPE_PROJECTED_CRS) {
    const std::string type = horizontal ? TypeName(proj_get_type(horizontal)) : "unknown";
    if (horizontal) proj_destroy(horizontal);
    throw Error("not a projected CRS (it is " + type + "): '" + definition.substr(0, 60) + "'");
  }
  crs_->pj = horizontal;
  name_ = proj_get_name(horizontal) ? proj_get_name(horizontal) : "";
  const char* wkt = proj_as_wkt(crs_->ctx, horizontal, PJ_WKT2_2019, nullptr);
  wkt_ = wkt ? wkt : "";
  epsg_ = EpsgOf(crs_->ctx, horizontal);
  LinearUnit(crs_->ctx, horizontal, &unit_name_, &metres_per_unit_);

  transform_ = std::make_unique<ProjHandle>();
  PJ* src = proj_create(transform_->ctx, "EPSG:4979");
  PJ* dst = proj_create(transform_->ctx, wkt_.c_str());
  PJ* op = (src && dst) ? proj_create_crs_to_crs_from_pj(transform_->ctx, src, dst, nullptr, nullptr) : nullptr;
  if (src) proj_destroy(src);
  if (dst) proj_destroy(dst);
  if (!op) throw Error("PROJ finds no transformation from WGS84 to " + name_ + ": " + transform_->LastError());
  transform_->pj = proj_normalize_for_visualization(transform_->ctx, op);  // lon, lat order; easting first
  proj_destroy(op);
  if (!transform_->pj) throw Error("PROJ cannot normalise the transformation to " + name_);
}

Eigen::Vector3d ProjectedCrs::ProjectedFromGeodetic(const Geodetic& g) const {
  const double r2d = 180.0 / std::numbers::pi;
  return Trans(*transform_, PJ_FWD, {g.lon * r2d, g.lat * r2d, g.height}, name_.c_str());
}

Geodetic ProjectedCrs::GeodeticFromProjected(const Eigen::Vector3d& xyz) const {
  const Eigen::Vector3d r = Trans(*transform_, PJ_INV, xyz, name_.c_str());
  const double d2r = std::numbers::pi / 180.0;
  return {r.y() * d2r, r.x() * d2r, r.z()};
}

GridFactors ProjectedCrs::Factors(const Geodetic& g) const {
  const PJ_FACTORS f = proj_factors(crs_->pj, proj_coord(g.lon, g.lat, 0, 0));
  if (proj_errno(crs_->pj)) {
    proj_errno_reset(crs_->pj);
    throw Error("PROJ cannot compute projection factors of " + name_ + ": " + crs_->LastError());
  }
  return {f.meridian_convergence, f.meridional_scale, f.parallel_scale};
}

Eigen::Matrix3d ProjectedCrs::GridFromEnu(const Geodetic& g) const {
  // Grid direction of true north: project a point a little north of g.
  constexpr double kStep = 1e-6;  // radians of latitude, ~6 m
  Geodetic north = g;
  north.lat += g.lat + kStep > 1.5707963 ? -kStep : kStep;
  const Eigen::Vector3d a = ProjectedFromGeodetic(g), b = ProjectedFromGeodetic(north);
  Eigen::Vector2d d = (b - a).head<2>();
  if (north.lat < g.lat) d = -d;
  const double bearing = std::atan2(d.x(), d.y());  // of true north, clockwise from grid north
  // A true-ENU vector turns clockwise by `bearing` into grid axes: rotation about up by -bearing.
  return Eigen::AngleAxisd(-bearing, Eigen::Vector3d::UnitZ()).toRotationMatrix();
}

// ---------------------------------------------------------------------------------------------------
CrsDescription DescribeCrs(const std::string& definition) {
  ProjHandle h;
  h.pj = proj_create(h.ctx, definition.c_str());
  if (!h.pj) throw Error("not a CRS PROJ understands: " + h.LastError());
  if (!proj_is_crs(h.pj)) throw Error("the definition is a coordinate operation, not a CRS");
  CrsDescription d;
  d.name = proj_get_name(h.pj) ? proj_get_name(h.pj) : "";
  d.type = TypeName(proj_get_type(h.pj));
  d.epsg = EpsgOf(h.ctx, h.pj);
  PJ* horizontal = HorizontalCrs(h.ctx, h.pj);
  if (horizontal) {
    LinearUnit(h.ctx, horizontal, &d.linear_unit, &d.metres_per_unit);
    if (PJ* datum = proj_crs_get_datum_forced(h.ctx, horizontal)) {
      if (const char* n = proj_get_name(datum)) d.datum = n;
      proj_destroy(datum);
    }
    proj_destroy(horizontal);
  }
  return d;
}

std::string CommonCrs(const std::string& a, const std::string& a_name, const std::string& b, const std::string& b_name,
                      const std::string& stage) {
  if (!a.empty() && !b.empty() && a != b) {
    const CrsDescription da = DescribeCrs(a), db = DescribeCrs(b);
    if (da.name != db.name || da.metres_per_unit != db.metres_per_unit)
      throw Error(stage + ": the " + a_name + "'s CRS (" + da.name + ") differs from the " + b_name + "'s (" + db.name + "); reproject one first");
  }
  return a.empty() ? b : a;
}

}  // namespace wami
