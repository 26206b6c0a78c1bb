#include "wami/io/geotiff_keys.h"

#include <cpl_vsi.h>
#include <gdal.h>

#include <atomic>
#include <cstring>

#include "wami/core/error.h"
#include "wami/io/gdal_util.h"
#include "wami/sensor/geodesy.h"

namespace wami {

namespace {
enum : std::uint16_t {
  kGTModelType = 1024,
  kGTRasterType = 1025,
  kGeographicType = 2048,
  kProjectedCSType = 3072,
  kVerticalCSType = 4096,
};

void Put16(std::vector<unsigned char>& b, std::size_t at, std::uint16_t v) { std::memcpy(&b[at], &v, 2); }
void Put32(std::vector<unsigned char>& b, std::size_t at, std::uint32_t v) { std::memcpy(&b[at], &v, 4); }

// A little-endian one-pixel TIFF carrying the three GeoTIFF tags.
std::vector<unsigned char> MinimalGeoTiff(const GeoKeys& keys) {
  struct Entry {
    std::uint16_t tag, type;
    std::uint32_t count;
    std::vector<unsigned char> data;  // inline if <= 4 bytes
  };
  auto short_entry = [](std::uint16_t tag, std::uint16_t v) {
    Entry e{tag, 3, 1, std::vector<unsigned char>(2)};
    std::memcpy(e.data.data(), &v, 2);
    return e;
  };
  std::vector<Entry> entries;
  entries.push_back(short_entry(256, 1));  // width
  entries.push_back(short_entry(257, 1));  // height
  entries.push_back(short_entry(258, 8));  // bits per sample
  entries.push_back(short_entry(259, 1));  // no compression
  entries.push_back(short_entry(262, 1));  // black is zero
  entries.push_back({273, 4, 1, std::vector<unsigned char>(4)});  // strip offset, patched below
  entries.push_back(short_entry(277, 1));  // samples per pixel
  entries.push_back(short_entry(278, 1));  // rows per strip
  entries.push_back({279, 4, 1, {1, 0, 0, 0}});  // strip byte count
  {
    Entry e{34735, 3, std::uint32_t(keys.directory.size()), std::vector<unsigned char>(keys.directory.size() * 2)};
    if (!keys.directory.empty()) std::memcpy(e.data.data(), keys.directory.data(), e.data.size());
    entries.push_back(e);
  }
  if (!keys.doubles.empty()) {
    Entry e{34736, 12, std::uint32_t(keys.doubles.size()), std::vector<unsigned char>(keys.doubles.size() * 8)};
    std::memcpy(e.data.data(), keys.doubles.data(), e.data.size());
    entries.push_back(e);
  }
  if (!keys.ascii.empty()) {
    std::string s = keys.ascii;
    if (s.back() != '\0') s.push_back('\0');
    entries.push_back({34737, 2, std::uint32_t(s.size()), std::vector<unsigned char>(s.begin(), s.end())});
  }
  const std::size_t ifd_at = 8;
  const std::size_t ifd_size = 2 + entries.size() * 12 + 4;
  std::size_t data_at = ifd_at + ifd_size;
  std::vector<unsigned char> out(data_at);
  out[0] = 'I';
  out[1] = 'I';
  Put16(out, 2, 42);
  Put32(out, 4, std::uint32_t(ifd_at));
  Put16(out, ifd_at, std::uint16_t(entries.size()));
  for (std::size_t i = 0; i < entries.size(); ++i) {
    Entry& e = entries[i];
    const std::size_t at = ifd_at + 2 + i * 12;
    Put16(out, at, e.tag);
    Put16(out, at + 2, e.type);
    Put32(out, at + 4, e.count);
    if (e.data.size() <= 4) {
      std::memcpy(&out[at + 8], e.data.data(), e.data.size());
    } else {
      if (out.size() % 2) out.push_back(0);  // TIFF offsets are word-aligned
      Put32(out, at + 8, std::uint32_t(out.size()));
      out.insert(out.end(), e.data.begin(), e.data.end());
    }
  }
  if (out.size() % 2) out.push_back(0);
  // The single pixel, and the strip offset that points at it.
  const std::size_t strip_entry = ifd_at + 2 + 5 * 12;
  Put32(out, strip_entry + 8, std::uint32_t(out.size()));
  out.push_back(0);
  return out;
}

}  // namespace

std::string WktFromGeoKeys(const GeoKeys& keys) {
  if (keys.directory.size() < 4) throw Error("GeoTIFF key directory is too short");
  const std::size_t n_keys = keys.directory[3];
  if (keys.directory.size() < 4 + 4 * n_keys)
    throw Error("GeoTIFF key directory claims " + std::to_string(n_keys) + " keys but holds fewer");
  gdal::EnsureRegistered();
  static std::atomic<unsigned> counter{0};  // unique /vsimem/ names only
  const std::string name = "/vsimem/wami_geokeys_" + std::to_string(counter.fetch_add(1)) + ".tif";
  std::vector<unsigned char> tiff = MinimalGeoTiff(keys);
  VSILFILE* f = VSIFileFromMemBuffer(name.c_str(), tiff.data(), vsi_l_offset(tiff.size()), FALSE);
  if (!f) throw Error("cannot create an in-memory TIFF for the GeoTIFF keys");
  VSIFCloseL(f);
  std::string wkt;
  {
    gdal::QuietErrors quiet;
    GDALDatasetH ds = GDALOpen(name.c_str(), GA_ReadOnly);
    if (ds) {
      if (const char* p = GDALGetProjectionRef(ds)) wkt = p;
      GDALClose(ds);
    }
  }
  VSIUnlink(name.c_str());
  if (wkt.empty()) throw Error("GeoTIFF keys describe no CRS GDAL understands");
  return wkt;
}

std::optional<GeoKeys> GeoKeysFromWkt(const std::string& wkt) {
  CrsDescription d;
  try {
    d = DescribeCrs(wkt);
  } catch (const Error&) {
    return std::nullopt;
  }
  if (!d.epsg || *d.epsg <= 0 || *d.epsg > 32766) return std::nullopt;
  std::vector<std::pair<std::uint16_t, std::uint16_t>> entries;
  if (d.type == "projected") {
    entries = {{kGTModelType, 1}, {kGTRasterType, 1}, {kProjectedCSType, std::uint16_t(*d.epsg)}};
  } else if (d.type.rfind("geographic", 0) == 0) {
    entries = {{kGTModelType, 2}, {kGTRasterType, 1}, {kGeographicType, std::uint16_t(*d.epsg)}};
  } else {
    return std::nullopt;
  }
  GeoKeys keys;
  keys.directory = {1, 1, 0, std::uint16_t(entries.size())};
  for (auto [id, value] : entries) {
    keys.directory.insert(keys.directory.end(), {id, 0, 1, value});
  }
  return keys;
}

}  // namespace wami
