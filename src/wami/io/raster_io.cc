#include "wami/io/raster_io.h"

#include <cpl_conv.h>
#include <cpl_error.h>
#include <cpl_string.h>
#include <gdal.h>

#include <cmath>

#include "spdlog/fmt/fmt.h"
#include "wami/core/error.h"
#include "wami/core/file_util.h"
#include "wami/core/text.h"
#include "wami/io/gdal_util.h"

namespace wami {

namespace {
using QuietGdal = gdal::QuietErrors;
void EnsureGdal() { gdal::EnsureRegistered(); }

int CvTypeOf(GDALDataType t) {
  switch (t) {
    case GDT_Byte: return CV_8U;
    case GDT_UInt16: return CV_16U;
    case GDT_Int16: return CV_16S;
    case GDT_Int32: return CV_32S;
    case GDT_Float32: return CV_32F;
    case GDT_Float64: return CV_64F;
    default: return -1;
  }
}
GDALDataType GdalTypeOf(int cv_type) {
  switch (CV_MAT_DEPTH(cv_type)) {
    case CV_8U: return GDT_Byte;
    case CV_16U: return GDT_UInt16;
    case CV_16S: return GDT_Int16;
    case CV_32S: return GDT_Int32;
    case CV_32F: return GDT_Float32;
    case CV_64F: return GDT_Float64;
    default: return GDT_Unknown;
  }
}

struct GdalDataset {
  GDALDatasetH h = nullptr;
  ~GdalDataset() {
    if (h) GDALClose(h);
  }
};

void OpenOrThrow(const std::filesystem::path& path, GdalDataset& ds) {
  EnsureGdal();
  RegularFileSize(path);  // clear "no such file" / "is a directory" errors first
  QuietGdal quiet;
  ds.h = GDALOpen(path.c_str(), GA_ReadOnly);
  if (!ds.h) throw FileError(path.string(), "not a raster GDAL can read: " + QuietGdal::Last("unknown format"));
}

RasterInfo InfoOf(GDALDatasetH h) {
  RasterInfo info;
  info.driver = GDALGetDriverShortName(GDALGetDatasetDriver(h));
  info.width = GDALGetRasterXSize(h);
  info.height = GDALGetRasterYSize(h);
  double gt[6];
  if (GDALGetGeoTransform(h, gt) == CE_None) {
    GeoTransform g;
    std::copy(gt, gt + 6, g.gt.begin());
    info.geo_transform = g;
  }
  if (const char* wkt = GDALGetProjectionRef(h)) info.crs_wkt = wkt;
  for (int b = 1; b <= GDALGetRasterCount(h); ++b) {
    GDALRasterBandH band = GDALGetRasterBand(h, b);
    RasterBandInfo bi;
    bi.type = GDALGetDataTypeName(GDALGetRasterDataType(band));
    int has = 0;
    const double nd = GDALGetRasterNoDataValue(band, &has);
    if (has) bi.nodata = nd;
    if (const char* d = GDALGetDescription(band)) bi.description = d;
    info.bands.push_back(bi);
  }
  return info;
}
}  // namespace

RasterInfo ReadRasterInfo(const std::filesystem::path& path) {
  GdalDataset ds;
  OpenOrThrow(path, ds);
  return InfoOf(ds.h);
}

Raster ReadRaster(const std::filesystem::path& path) {
  GdalDataset ds;
  OpenOrThrow(path, ds);
  const RasterInfo info = InfoOf(ds.h);
  if (info.width <= 0 || info.height <= 0 || info.bands.empty()) throw FileError(path.string(), "raster has no pixels");
  Raster r;
  r.geo_transform = info.geo_transform;
  r.crs_wkt = info.crs_wkt;
  QuietGdal quiet;
  for (int b = 1; b <= int(info.bands.size()); ++b) {
    GDALRasterBandH band = GDALGetRasterBand(ds.h, b);
    int type = CvTypeOf(GDALGetRasterDataType(band));
    GDALDataType read_as = GDALGetRasterDataType(band);
    if (type < 0) {  // complex or unusual types: read as float64
      type = CV_64F;
      read_as = GDT_Float64;
    }
    cv::Mat m(info.height, info.width, type);
    if (GDALRasterIO(band, GF_Read, 0, 0, info.width, info.height, m.data, info.width, info.height, read_as, 0, 0) != CE_None)
      throw FileError(path.string(), fmt::format("cannot read band {}: {}", b, QuietGdal::Last("read error (truncated?)")));
    r.bands.push_back(m);
    r.nodata.push_back(info.bands[b - 1].nodata);
    r.band_names.push_back(info.bands[b - 1].description);
  }
  return r;
}

GeoTransform ReadWorldFile(const std::filesystem::path& path) {
  const std::string where = path.string();
  const std::vector<double> v = ParseNumbers(where, ReadFileText(path));
  if (v.size() != 6) throw FileError(where, fmt::format("a world file holds 6 numbers, this one {}", v.size()));
  if (v[0] == 0 || v[3] == 0) throw FileError(where, "world file has a zero pixel size");
  const double a = v[0], d = v[1], b = v[2], e = v[3], c = v[4], f = v[5];
  return GeoTransform{{c - 0.5 * a - 0.5 * b, a, b, f - 0.5 * d - 0.5 * e, d, e}};
}

namespace {
void CopyBandsInto(GDALDatasetH ds, const Raster& raster, const std::string& where) {
  for (int b = 0; b < int(raster.bands.size()); ++b) {
    GDALRasterBandH band = GDALGetRasterBand(ds, b + 1);
    const cv::Mat m = raster.bands[b].isContinuous() ? raster.bands[b] : raster.bands[b].clone();
    if (b < int(raster.nodata.size()) && raster.nodata[b]) GDALSetRasterNoDataValue(band, *raster.nodata[b]);
    if (b < int(raster.band_names.size()) && !raster.band_names[b].empty()) GDALSetDescription(band, raster.band_names[b].c_str());
    if (GDALRasterIO(band, GF_Write, 0, 0, m.cols, m.rows, const_cast<uchar*>(m.data), m.cols, m.rows,
                     GdalTypeOf(m.type()), 0, 0) != CE_None)
      throw FileError(where, "cannot write band: " + QuietGdal::Last("write error"));
  }
}

void CheckRasterForWriting(const Raster& raster, const std::string& where) {
  if (raster.bands.empty()) throw FileError(where, "cannot write a raster without bands");
  for (const auto& b : raster.bands) {
    if (b.size() != raster.bands[0].size() || b.type() != raster.bands[0].type() || b.channels() != 1)
      throw FileError(where, "raster bands must be single-channel and of one size and type");
    if (GdalTypeOf(b.type()) == GDT_Unknown) throw FileError(where, "unsupported band type for GeoTIFF");
  }
}
}  // namespace

void WriteGeoTiff(const std::filesystem::path& path, const Raster& raster, const GeoTiffWriteOptions& options) {
  EnsureGdal();
  const std::string where = path.string();
  CheckRasterForWriting(raster, where);
  // GeoTIFF stores one nodata value for all bands.
  std::optional<double> nodata;
  for (const auto& nd : raster.nodata) {
    if (nd && nodata && *nd != *nodata && !(std::isnan(*nd) && std::isnan(*nodata)))
      throw FileError(where, "GeoTIFF holds one nodata value for all bands; the bands disagree");
    if (nd) nodata = nd;
  }
  AtomicFile file(path);
  {
    QuietGdal quiet;
    GDALDriverH driver = GDALGetDriverByName("GTiff");
    char** co = nullptr;
    co = CSLSetNameValue(co, "COMPRESS", options.compress.c_str());
    if (options.tiled) co = CSLSetNameValue(co, "TILED", "YES");
    co = CSLSetNameValue(co, "BIGTIFF", "IF_SAFER");
    GdalDataset ds;
    ds.h = GDALCreate(driver, file.temp_path().c_str(), raster.width(), raster.height(), int(raster.bands.size()),
                      GdalTypeOf(raster.bands[0].type()), co);
    CSLDestroy(co);
    if (!ds.h) throw FileError(where, "cannot create GeoTIFF: " + QuietGdal::Last("GDAL error"));
    if (raster.geo_transform) {
      double gt[6];
      std::copy(raster.geo_transform->gt.begin(), raster.geo_transform->gt.end(), gt);
      GDALSetGeoTransform(ds.h, gt);
    }
    if (!raster.crs_wkt.empty() && GDALSetProjection(ds.h, raster.crs_wkt.c_str()) != CE_None)
      throw FileError(where, "GDAL rejects the raster's CRS: " + QuietGdal::Last("bad WKT"));
    CopyBandsInto(ds.h, raster, where);
    GDALClose(ds.h);
    ds.h = nullptr;
    if (CPLGetLastErrorType() >= CE_Failure) throw FileError(where, "GeoTIFF write failed: " + QuietGdal::Last("GDAL error"));
  }
  file.Commit();
}

void WriteDted(const std::filesystem::path& path, const Raster& elevation) {
  EnsureGdal();
  const std::string where = path.string();
  CheckRasterForWriting(elevation, where);
  if (!elevation.geo_transform) throw FileError(where, "DTED needs a georeferenced (EPSG:4326) raster");
  AtomicFile file(path);
  {
    QuietGdal quiet;
    GdalDataset mem;
    mem.h = GDALCreate(GDALGetDriverByName("MEM"), "", elevation.width(), elevation.height(), 1,
                       GdalTypeOf(elevation.bands[0].type()), nullptr);
    double gt[6];
    std::copy(elevation.geo_transform->gt.begin(), elevation.geo_transform->gt.end(), gt);
    GDALSetGeoTransform(mem.h, gt);
    GDALSetProjection(mem.h, elevation.crs_wkt.empty() ? "EPSG:4326" : elevation.crs_wkt.c_str());
    Raster one = elevation;
    one.bands.resize(1);
    CopyBandsInto(mem.h, one, where);
    GDALDatasetH out = GDALCreateCopy(GDALGetDriverByName("DTED"), file.temp_path().c_str(), mem.h, FALSE, nullptr, nullptr, nullptr);
    if (!out) throw FileError(where, "cannot write DTED: " + QuietGdal::Last("GDAL DTED driver refused the raster"));
    GDALClose(out);
  }
  file.Commit();
}

}  // namespace wami
