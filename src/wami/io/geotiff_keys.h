// GeoTIFF keys (as stored in LAS "LASF_Projection" records 34735/34736/34737) <-> CRS WKT.
//
// Reading uses GDAL's own GeoTIFF CRS interpretation: the keys are wrapped in a minimal in-memory TIFF
// that GDAL opens. Writing supports CRSs with an EPSG code (projected, geographic, optional vertical).
#pragma once

#include <cstdint>
#include <optional>
#include <string>
#include <vector>

namespace wami {

struct GeoKeys {
  std::vector<std::uint16_t> directory;  // tag 34735
  std::vector<double> doubles;           // tag 34736
  std::string ascii;                     // tag 34737
};

// WKT of the CRS the keys describe; throws wami::Error with the reason when they describe none.
std::string WktFromGeoKeys(const GeoKeys& keys);
// Keys for an EPSG projected or geographic CRS (optionally with a vertical EPSG CRS); nullopt if the
// WKT has no EPSG identity.
std::optional<GeoKeys> GeoKeysFromWkt(const std::string& wkt);

}  // namespace wami
