#include "wami/io/las.h"

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <tbb/parallel_for.h>

#include <algorithm>
#include <cmath>
#include <cstring>
#include <ctime>
#include <fstream>
#include <limits>

#include "spdlog/fmt/fmt.h"
#include "wami/core/error.h"
#include "wami/core/file_util.h"
#include "wami/io/geotiff_keys.h"

namespace wami {

namespace {

// Little-endian loads from an unaligned byte pointer (LAS is little-endian; so is every target we build).
template <typename T>
inline T Load(const unsigned char* p) {
  T v;
  std::memcpy(&v, p, sizeof(T));
  return v;
}
template <typename T>
inline void Store(unsigned char* p, T v) {
  std::memcpy(p, &v, sizeof(T));
}

int StandardRecordLength(int format) {
  switch (format) {
    case 0: return 20;
    case 1: return 28;
    case 2: return 26;
    case 3: return 34;
    case 6: return 30;
    case 7: return 36;
    case 8: return 38;
    default: return -1;
  }
}
bool HasGpsTime(int f) { return f == 1 || f == 3 || f >= 6; }
bool HasRgb(int f) { return f == 2 || f == 3 || f == 7 || f == 8; }
int RgbOffset(int f) { return f == 2 ? 20 : f == 3 ? 28 : 30; }

std::size_t MinHeaderSize(int minor) { return minor >= 4 ? 375 : minor == 3 ? 235 : 227; }

// One described extra-bytes attribute (LAS 1.4 "Extra Bytes" VLR, record 4 of "LASF_Spec").
struct ExtraByte {
  std::string name;
  int type = 0;  // 1..10: u8 i8 u16 i16 u32 i32 u64 i64 f32 f64
  int size = 0;
  int offset = 0;  // within the record
  double scale = 1, add = 0;
};
int ExtraTypeSize(int type) {
  static const int sizes[] = {0, 1, 1, 2, 2, 4, 4, 8, 8, 4, 8};
  return type >= 1 && type <= 10 ? sizes[type] : 0;
}
double LoadExtra(const unsigned char* p, int type) {
  switch (type) {
    case 1: return Load<std::uint8_t>(p);
    case 2: return Load<std::int8_t>(p);
    case 3: return Load<std::uint16_t>(p);
    case 4: return Load<std::int16_t>(p);
    case 5: return Load<std::uint32_t>(p);
    case 6: return Load<std::int32_t>(p);
    case 7: return double(Load<std::uint64_t>(p));
    case 8: return double(Load<std::int64_t>(p));
    case 9: return Load<float>(p);
    case 10: return Load<double>(p);
    default: return 0;
  }
}

std::string FixedString(const unsigned char* p, std::size_t n) {
  std::size_t len = 0;
  while (len < n && p[len] != 0) ++len;
  std::string s(reinterpret_cast<const char*>(p), len);
  while (!s.empty() && s.back() == ' ') s.pop_back();
  return s;
}

// Positional reads from one open file. Reading into a reused buffer (pread) rather than mapping the file
// avoids a page-table entry per 4 KiB page, which costs more than copying from the page cache.
class FileReader {
 public:
  explicit FileReader(const std::filesystem::path& path) : path_(path.string()) {
    size_ = RegularFileSize(path);
    fd_ = ::open(path_.c_str(), O_RDONLY | O_CLOEXEC);
    if (fd_ < 0) throw FileError(path_, std::string("cannot open: ") + std::strerror(errno));
    ::posix_fadvise(fd_, 0, 0, POSIX_FADV_SEQUENTIAL);
  }
  ~FileReader() {
    if (fd_ >= 0) ::close(fd_);
  }
  FileReader(const FileReader&) = delete;
  FileReader& operator=(const FileReader&) = delete;
  std::uint64_t size() const { return size_; }
  void ReadInto(std::uint64_t offset, std::size_t len, unsigned char* out) const {
    std::size_t done = 0;
    while (done < len) {
      const ssize_t got = ::pread(fd_, out + done, len - done, off_t(offset + done));
      if (got < 0 && errno == EINTR) continue;
      if (got <= 0) throw FileError(path_, fmt::format("read failed at byte {}: {}", offset + done, got < 0 ? std::strerror(errno) : "unexpected end of file"));
      done += std::size_t(got);
    }
  }
  std::vector<unsigned char> ReadAt(std::uint64_t offset, std::size_t len) const {
    std::vector<unsigned char> out(len);
    ReadInto(offset, len, out.data());
    return out;
  }

 private:
  std::string path_;
  int fd_ = -1;
  std::uint64_t size_ = 0;
};

struct ParsedHeader {
  LasHeaderInfo info;
  std::uint64_t point_offset = 0;
  std::vector<ExtraByte> extras;
};

// `d` holds the file's first bytes, through the start of the point data where the file has them.
ParsedHeader ParseHeader(const std::string& path, const unsigned char* d, std::uint64_t head_size,
                         const FileReader& file, bool prefer_keys) {
  const std::uint64_t size = file.size();
  ParsedHeader ph;
  LasHeaderInfo& h = ph.info;
  if (head_size < std::min<std::uint64_t>(size, 375)) throw std::logic_error("ParseHeader needs the whole header");
  if (size < 4) throw FileError(path, "not a LAS file (too short for the 'LASF' magic)");
  if (std::memcmp(d, "LASF", 4) != 0) throw FileError(path, "not a LAS file (wrong magic, expected 'LASF')");
  if (size < 227) throw FileError(path, fmt::format("truncated LAS header ({} of at least 227 bytes)", size));
  h.global_encoding = Load<std::uint16_t>(d + 6);
  h.version_major = d[24];
  h.version_minor = d[25];
  if (h.version_major != 1 || h.version_minor > 4)
    throw FileError(path, fmt::format("unsupported LAS version {}.{} (1.0-1.4 are read)", h.version_major, h.version_minor));
  h.system_identifier = FixedString(d + 26, 32);
  h.generating_software = FixedString(d + 58, 32);
  h.creation_day = Load<std::uint16_t>(d + 90);
  h.creation_year = Load<std::uint16_t>(d + 92);
  const std::uint16_t header_size = Load<std::uint16_t>(d + 94);
  ph.point_offset = Load<std::uint32_t>(d + 96);
  h.vlr_count = int(Load<std::uint32_t>(d + 100));
  const int raw_format = d[104];
  h.record_length = Load<std::uint16_t>(d + 105);
  const std::uint32_t legacy_count = Load<std::uint32_t>(d + 107);
  for (int i = 0; i < 5; ++i) h.points_by_return[i] = Load<std::uint32_t>(d + 111 + 4 * i);
  for (int i = 0; i < 3; ++i) {
    h.scale[i] = Load<double>(d + 131 + 8 * i);
    h.offset[i] = Load<double>(d + 155 + 8 * i);
    h.max[i] = Load<double>(d + 179 + 16 * i);
    h.min[i] = Load<double>(d + 187 + 16 * i);
  }
  if (header_size < MinHeaderSize(h.version_minor))
    throw FileError(path, fmt::format("LAS {}.{} header size {} is below the {} bytes the version needs",
                                      h.version_major, h.version_minor, header_size, MinHeaderSize(h.version_minor)));
  if (header_size > size) throw FileError(path, fmt::format("truncated LAS header ({} of {} bytes)", size, header_size));
  if (raw_format & 0xC0)
    throw FileError(path, "compressed LAZ point data is not supported (decompress it with laszip first)");
  h.point_format = raw_format;
  const int standard = StandardRecordLength(h.point_format);
  if (standard < 0)
    throw FileError(path, fmt::format("point data format {} is not supported (0-3 and 6-8 are)", h.point_format));
  if (h.record_length < standard)
    throw FileError(path, fmt::format("point record length {} is shorter than the {} bytes of format {}",
                                      h.record_length, standard, h.point_format));
  for (int i = 0; i < 3; ++i) {
    if (!std::isfinite(h.scale[i]) || h.scale[i] == 0.0)
      throw FileError(path, fmt::format("invalid {} scale factor {} in the LAS header", "xyz"[i], h.scale[i]));
    if (!std::isfinite(h.offset[i]))
      throw FileError(path, fmt::format("invalid {} offset {} in the LAS header", "xyz"[i], h.offset[i]));
  }
  h.point_count = legacy_count;
  std::uint64_t evlr_start = 0;
  if (h.version_minor >= 4) {
    evlr_start = Load<std::uint64_t>(d + 235);
    h.evlr_count = int(Load<std::uint32_t>(d + 243));
    const std::uint64_t count64 = Load<std::uint64_t>(d + 247);
    if (count64 != 0 || legacy_count == 0) h.point_count = count64;
    for (int i = 0; i < 15; ++i) h.points_by_return[i] = Load<std::uint64_t>(d + 255 + 8 * i);
  }
  if (ph.point_offset < header_size || ph.point_offset > size)
    throw FileError(path, fmt::format("offset to point data {} lies outside the file ({} bytes) or inside the header",
                                      ph.point_offset, size));

  // Variable-length records, between the header and the point data.
  std::string wkt;
  GeoKeys keys;
  bool have_keys = false;
  auto handle_record = [&](const std::string& user, int id, const unsigned char* p, std::uint64_t len) {
    if (user == "LASF_Projection") {
      if (id == 2112) {
        wkt = FixedString(p, len);
      } else if (id == 34735) {
        keys.directory.resize(len / 2);
        std::memcpy(keys.directory.data(), p, keys.directory.size() * 2);
        have_keys = true;
      } else if (id == 34736) {
        keys.doubles.resize(len / 8);
        std::memcpy(keys.doubles.data(), p, keys.doubles.size() * 8);
      } else if (id == 34737) {
        keys.ascii = std::string(reinterpret_cast<const char*>(p), len);
      }
    } else if (user == "LASF_Spec" && id == 4) {
      for (std::uint64_t at = 0; at + 192 <= len; at += 192) {
        const unsigned char* e = p + at;
        ExtraByte x;
        x.type = e[2];
        const int options = e[3];
        x.name = FixedString(e + 4, 32);
        x.size = x.type == 0 ? options : ExtraTypeSize(x.type);
        if (x.type > 10) throw FileError(path, fmt::format("extra bytes '{}' use deprecated array type {}", x.name, x.type));
        if (options & 8) x.scale = Load<double>(e + 112);
        if (options & 16) x.add = Load<double>(e + 136);
        ph.extras.push_back(x);
      }
    }
  };
  if (head_size < ph.point_offset) throw std::logic_error("ParseHeader needs the bytes up to the point data");
  std::uint64_t at = header_size;
  for (int i = 0; i < h.vlr_count; ++i) {
    if (at + 54 > ph.point_offset)
      throw FileError(path, fmt::format("variable-length record {} of {} runs past the start of the point data", i + 1, h.vlr_count));
    const std::string user = FixedString(d + at + 2, 16);
    const int id = Load<std::uint16_t>(d + at + 18);
    const std::uint64_t len = Load<std::uint16_t>(d + at + 20);
    if (at + 54 + len > ph.point_offset)
      throw FileError(path, fmt::format("variable-length record {} ('{}' {}) runs past the start of the point data", i + 1, user, id));
    handle_record(user, id, d + at + 54, len);
    at += 54 + len;
  }
  if (h.evlr_count > 0 && evlr_start > 0) {
    at = evlr_start;
    for (int i = 0; i < h.evlr_count; ++i) {
      if (at + 60 > size) throw FileError(path, fmt::format("extended VLR {} of {} lies past the end of the file", i + 1, h.evlr_count));
      const std::vector<unsigned char> evlr_header = file.ReadAt(at, 60);
      const std::string user = FixedString(evlr_header.data() + 2, 16);
      const int id = Load<std::uint16_t>(evlr_header.data() + 18);
      const std::uint64_t len = Load<std::uint64_t>(evlr_header.data() + 20);
      if (len > size - at - 60) throw FileError(path, fmt::format("extended VLR {} runs past the end of the file", i + 1));
      if (len > (std::uint64_t(1) << 30)) throw FileError(path, fmt::format("extended VLR {} is larger than 1 GiB", i + 1));
      const std::vector<unsigned char> body = file.ReadAt(at + 60, len);
      handle_record(user, id, body.data(), len);
      at += 60 + len;
    }
  }
  // Extra bytes: lay them out after the standard fields, and check they fit in the record.
  int extra_at = standard;
  for (auto& x : ph.extras) {
    x.offset = extra_at;
    extra_at += x.size;
    if (x.type != 0) h.extra_bytes.push_back(x.name);
  }
  if (extra_at > h.record_length)
    throw FileError(path, fmt::format("extra-bytes descriptors need {} bytes per point, the record has {}", extra_at, h.record_length));
  std::erase_if(ph.extras, [](const ExtraByte& x) { return x.type == 0; });

  // Point data must be all there.
  const std::uint64_t available = (size - ph.point_offset) / std::uint64_t(h.record_length);
  const std::uint64_t point_end_limit = (h.evlr_count > 0 && evlr_start >= ph.point_offset && evlr_start <= size)
                                            ? (evlr_start - ph.point_offset) / h.record_length
                                            : available;
  if (h.point_count > std::min(available, point_end_limit))
    throw FileError(path, fmt::format("header says {} points but the file holds only {} complete {}-byte records (truncated?)",
                                      h.point_count, std::min(available, point_end_limit), h.record_length));

  if (!wkt.empty() && !(prefer_keys && have_keys)) {
    h.crs_wkt = wkt;
    h.crs_source = "wkt";
  } else if (have_keys) {
    try {
      h.crs_wkt = WktFromGeoKeys(keys);
      h.crs_source = "geotiff-keys";
    } catch (const Error& e) {
      throw FileError(path, std::string("its GeoTIFF CRS keys cannot be read: ") + e.what());
    }
  }
  return ph;
}

}  // namespace

namespace {
ParsedHeader ReadAndParseHeader(const std::filesystem::path& path, const FileReader& file, bool prefer_keys) {
  const std::uint64_t first = std::min<std::uint64_t>(file.size(), 375);
  std::vector<unsigned char> head = file.ReadAt(0, first);
  if (first >= 100) {
    const std::uint64_t point_offset = Load<std::uint32_t>(head.data() + 96);
    const std::uint64_t want = std::min<std::uint64_t>(file.size(), point_offset);
    if (want > head.size()) head = file.ReadAt(0, want);
  }
  return ParseHeader(path.string(), head.data(), head.size(), file, prefer_keys);
}
}  // namespace

LasHeaderInfo ReadLasHeader(const std::filesystem::path& path, const LasReadOptions& options) {
  const FileReader file(path);
  return ReadAndParseHeader(path, file, options.prefer_geotiff_keys).info;
}

PointCloud ReadLas(const std::filesystem::path& path, const LasReadOptions& options, LasHeaderInfo* header_out) {
  PointCloud cloud;
  ReadLasInto(path, &cloud, options, header_out);
  return cloud;
}

void ReadLasInto(const std::filesystem::path& path, PointCloud* cloud_out, const LasReadOptions& options,
                 LasHeaderInfo* header_out) {
  if (LowerExtension(path) == "laz")
    throw FileError(path.string(), "compressed LAZ files are not supported (decompress with laszip first)");
  const FileReader file(path);
  const ParsedHeader ph = ReadAndParseHeader(path, file, options.prefer_geotiff_keys);
  const LasHeaderInfo& h = ph.info;
  const std::size_t n = h.point_count;
  const int f = h.point_format;
  const bool f14 = f >= 6;
  const bool all = !options.xyz_only;

  // Resizing keeps the capacity of a reused cloud: no new memory when reading tile after tile.
  PointCloud& cloud = *cloud_out;
  cloud.crs_wkt = h.crs_wkt;
  cloud.xyz.resize(n);
  auto size_if = [n](auto& v, bool present) {
    if (present) v.resize(n);
    else v.clear();
  };
  size_if(cloud.intensity, all);
  size_if(cloud.classification, all);
  size_if(cloud.return_number, all);
  size_if(cloud.number_of_returns, all);
  size_if(cloud.point_source_id, all);
  size_if(cloud.gps_time, all && HasGpsTime(f));
  size_if(cloud.rgb, all && HasRgb(f));
  cloud.scalars.resize(all ? ph.extras.size() : 0);
  for (std::size_t k = 0; k < cloud.scalars.size(); ++k) {
    cloud.scalars[k].name = ph.extras[k].name;
    cloud.scalars[k].values.resize(n);
  }
  const std::size_t stride = h.record_length;
  const Eigen::Vector3d s = h.scale, o = h.offset;
  const int gps_at = f == 1 || f == 3 ? 20 : 22;
  const int rgb_at = RgbOffset(f);
  // A chunk of records at a time into a buffer that stays in cache, decoded in parallel.
  const std::size_t chunk = std::max<std::size_t>(1, (std::size_t(4) << 20) / stride);
  std::vector<unsigned char> buffer(std::min(n, chunk) * stride);
  for (std::size_t begin = 0; begin < n; begin += chunk) {
  const std::size_t end = std::min(n, begin + chunk);
  file.ReadInto(ph.point_offset + std::uint64_t(begin) * stride, (end - begin) * stride, buffer.data());
  const unsigned char* chunk_data = buffer.data();
  tbb::parallel_for(tbb::blocked_range<std::size_t>(begin, end, 1 << 14), [&](const tbb::blocked_range<std::size_t>& r) {
    // Raw local pointers: stores through the byte-sized arrays could otherwise alias the vectors'
    // own pointers and force a reload of each of them on every point.
    Eigen::Vector3d* __restrict xyz = cloud.xyz.data();
    std::uint16_t* __restrict intensity = cloud.intensity.data();
    std::uint8_t* __restrict ret_num = cloud.return_number.data();
    std::uint8_t* __restrict ret_count = cloud.number_of_returns.data();
    std::uint8_t* __restrict cls = cloud.classification.data();
    std::uint16_t* __restrict source = cloud.point_source_id.data();
    double* __restrict gps = cloud.gps_time.empty() ? nullptr : cloud.gps_time.data();
    std::array<std::uint16_t, 3>* __restrict rgb = cloud.rgb.empty() ? nullptr : cloud.rgb.data();
    const unsigned char* const data = chunk_data;
    const std::size_t first = begin;
    for (std::size_t i = r.begin(); i < r.end(); ++i) {
      const unsigned char* p = data + (i - first) * stride;
      xyz[i] = Eigen::Vector3d(Load<std::int32_t>(p) * s[0] + o[0], Load<std::int32_t>(p + 4) * s[1] + o[1],
                               Load<std::int32_t>(p + 8) * s[2] + o[2]);
      if (!all) continue;
      intensity[i] = Load<std::uint16_t>(p + 12);
      const std::uint8_t returns = p[14];
      if (f14) {
        ret_num[i] = returns & 0x0F;
        ret_count[i] = returns >> 4;
        cls[i] = p[16];
        source[i] = Load<std::uint16_t>(p + 20);
      } else {
        ret_num[i] = returns & 0x07;
        ret_count[i] = (returns >> 3) & 0x07;
        cls[i] = p[15] & 0x1F;
        source[i] = Load<std::uint16_t>(p + 18);
      }
      if (gps) gps[i] = Load<double>(p + gps_at);
      if (rgb) rgb[i] = {Load<std::uint16_t>(p + rgb_at), Load<std::uint16_t>(p + rgb_at + 2), Load<std::uint16_t>(p + rgb_at + 4)};
    }
    if (!all) return;
    for (std::size_t k = 0; k < ph.extras.size(); ++k) {
      const ExtraByte& x = ph.extras[k];
      float* __restrict values = cloud.scalars[k].values.data();
      for (std::size_t i = r.begin(); i < r.end(); ++i)
        values[i] = float(LoadExtra(data + (i - first) * stride + x.offset, x.type) * x.scale + x.add);
    }
  });
  }
  if (header_out) *header_out = h;
}

// ---------------------------------------------------------------------------------------------------
void LasWriteOptions::Check() const {
  if (version_minor != 2 && version_minor != 4)
    throw InvalidOption(fmt::format("las version_minor must be 2 or 4, got {}", version_minor));
  const bool ok12 = point_format >= 0 && point_format <= 3;
  const bool ok14 = ok12 || (point_format >= 6 && point_format <= 8);
  if (point_format != -1 && !(version_minor == 2 ? ok12 : ok14))
    throw InvalidOption(fmt::format("las point_format {} is not writable as LAS 1.{} (1.2: 0-3, 1.4: 0-3, 6-8)",
                                    point_format, version_minor));
  for (int i = 0; i < 3; ++i)
    if (!(scale[i] > 0) || !std::isfinite(scale[i]))
      throw InvalidOption(fmt::format("las scale must be > 0 and finite, got {}", scale[i]));
  if (creation_day < 0 || creation_day > 366 || (creation_day > 0 && (creation_year < 1 || creation_year > 65535)))
    throw InvalidOption(fmt::format("las creation_day must be 0 (today) or 1-366 with a creation_year, got {}/{}",
                                    creation_day, creation_year));
}

void WriteLas(const std::filesystem::path& path, const PointCloud& cloud, const LasWriteOptions& options) {
  options.Check();
  cloud.CheckConsistent();
  const std::string where = path.string();
  const bool gps = !cloud.gps_time.empty(), rgb = !cloud.rgb.empty();
  int f = options.point_format;
  if (f < 0) {
    if (options.version_minor == 4) f = rgb ? 7 : 6;
    else f = gps ? (rgb ? 3 : 1) : (rgb ? 2 : 0);
  }
  const bool f14 = f >= 6;
  const int standard = StandardRecordLength(f);
  const int extra = int(cloud.scalars.size()) * 4;  // each scalar as a float32 extra byte
  const int record_length = standard + extra;
  if (record_length > 65535) throw InvalidOption("too many scalar attributes for one LAS record");
  const std::uint64_t n = cloud.size();
  if (options.version_minor == 2 && n > std::numeric_limits<std::uint32_t>::max())
    throw InvalidOption("LAS 1.2 holds at most 4294967295 points; write LAS 1.4");

  // Bounds, offset, and the integer range check.
  Eigen::Vector3d lo = Eigen::Vector3d::Zero(), hi = Eigen::Vector3d::Zero();
  if (n > 0) {
    lo = hi = cloud.xyz[0];
    for (const auto& p : cloud.xyz) {
      if (!p.allFinite()) throw FileError(where, "cannot write a non-finite coordinate to LAS");
      lo = lo.cwiseMin(p);
      hi = hi.cwiseMax(p);
    }
  }
  Eigen::Vector3d offset;
  if (options.offset) {
    offset = *options.offset;
  } else {
    for (int i = 0; i < 3; ++i) {
      const double unit = 1000 * options.scale[i];
      offset[i] = std::floor(lo[i] / unit) * unit;
    }
  }
  for (int i = 0; i < 3; ++i) {
    const double a = (lo[i] - offset[i]) / options.scale[i], b = (hi[i] - offset[i]) / options.scale[i];
    if (a < std::numeric_limits<std::int32_t>::min() || b > std::numeric_limits<std::int32_t>::max())
      throw InvalidOption(fmt::format("{}: {} coordinates span [{}, {}], too wide for 32-bit integers at scale {} "
                                      "(use a larger scale)", where, "xyz"[i], lo[i], hi[i], options.scale[i]));
  }

  // Variable-length records.
  std::vector<unsigned char> vlrs;
  int vlr_count = 0;
  auto add_vlr = [&](const char* user, std::uint16_t id, const char* description, const void* data, std::size_t len) {
    if (len > 65535) throw InvalidOption(fmt::format("{}: LAS record '{}' {} is too long ({} bytes)", where, user, id, len));
    const std::size_t at = vlrs.size();
    vlrs.resize(at + 54 + len, 0);
    std::strncpy(reinterpret_cast<char*>(&vlrs[at + 2]), user, 16);
    Store<std::uint16_t>(&vlrs[at + 18], id);
    Store<std::uint16_t>(&vlrs[at + 20], std::uint16_t(len));
    std::strncpy(reinterpret_cast<char*>(&vlrs[at + 22]), description, 32);
    if (len) std::memcpy(&vlrs[at + 54], data, len);
    ++vlr_count;
  };
  bool wkt_written = false;
  if (!cloud.crs_wkt.empty()) {
    const auto keys = GeoKeysFromWkt(cloud.crs_wkt);
    if (keys && options.version_minor == 2) {
      add_vlr("LASF_Projection", 34735, "GeoTIFF GeoKeyDirectoryTag", keys->directory.data(), keys->directory.size() * 2);
    }
    if (!keys || options.version_minor == 4) {
      std::string wkt = cloud.crs_wkt;
      wkt.push_back('\0');
      add_vlr("LASF_Projection", 2112, "OGC COORDINATE SYSTEM WKT", wkt.data(), wkt.size());
      wkt_written = true;
    }
  }
  if (!cloud.scalars.empty()) {
    std::vector<unsigned char> desc(192 * cloud.scalars.size(), 0);
    for (std::size_t k = 0; k < cloud.scalars.size(); ++k) {
      unsigned char* e = &desc[192 * k];
      e[2] = 9;  // float
      std::strncpy(reinterpret_cast<char*>(e + 4), cloud.scalars[k].name.c_str(), 32);
      std::strncpy(reinterpret_cast<char*>(e + 160), "wami scalar attribute", 32);
    }
    add_vlr("LASF_Spec", 4, "Extra Bytes", desc.data(), desc.size());
  }

  // Public header block.
  const std::size_t header_size = options.version_minor == 4 ? 375 : 227;
  std::vector<unsigned char> header(header_size, 0);
  unsigned char* d = header.data();
  std::memcpy(d, "LASF", 4);
  std::uint16_t encoding = 0;
  if (wkt_written && options.version_minor == 4) encoding |= 1u << 4;  // CRS is WKT
  Store<std::uint16_t>(d + 6, encoding);
  d[24] = 1;
  d[25] = std::uint8_t(options.version_minor);
  std::strncpy(reinterpret_cast<char*>(d + 26), "wami", 32);
  std::strncpy(reinterpret_cast<char*>(d + 58), options.generating_software.c_str(), 32);
  const std::time_t now = std::time(nullptr);
  std::tm tm{};
  gmtime_r(&now, &tm);
  const bool fixed_date = options.creation_day > 0;
  Store<std::uint16_t>(d + 90, std::uint16_t(fixed_date ? options.creation_day : tm.tm_yday + 1));
  Store<std::uint16_t>(d + 92, std::uint16_t(fixed_date ? options.creation_year : tm.tm_year + 1900));
  Store<std::uint16_t>(d + 94, std::uint16_t(header_size));
  Store<std::uint32_t>(d + 96, std::uint32_t(header_size + vlrs.size()));
  Store<std::uint32_t>(d + 100, std::uint32_t(vlr_count));
  d[104] = std::uint8_t(f);
  Store<std::uint16_t>(d + 105, std::uint16_t(record_length));
  std::uint64_t by_return[15] = {};
  for (std::size_t i = 0; i < cloud.return_number.size(); ++i) {
    const int r = cloud.return_number[i];
    if (r >= 1 && r <= 15) ++by_return[r - 1];
  }
  if (cloud.return_number.empty()) by_return[0] = n;
  const bool legacy_ok = f < 6 && n <= std::numeric_limits<std::uint32_t>::max();
  Store<std::uint32_t>(d + 107, legacy_ok ? std::uint32_t(n) : 0);
  for (int i = 0; i < 5; ++i) Store<std::uint32_t>(d + 111 + 4 * i, legacy_ok ? std::uint32_t(by_return[i]) : 0);
  for (int i = 0; i < 3; ++i) {
    Store<double>(d + 131 + 8 * i, options.scale[i]);
    Store<double>(d + 155 + 8 * i, offset[i]);
    Store<double>(d + 179 + 16 * i, hi[i]);
    Store<double>(d + 187 + 16 * i, lo[i]);
  }
  if (options.version_minor == 4) {
    Store<std::uint64_t>(d + 247, n);
    for (int i = 0; i < 15; ++i) Store<std::uint64_t>(d + 255 + 8 * i, by_return[i]);
  }

  AtomicFile out_file(path);
  std::ofstream out(out_file.temp_path(), std::ios::binary | std::ios::trunc);
  if (!out) throw FileError(where, std::string("cannot create: ") + std::strerror(errno));
  out.write(reinterpret_cast<const char*>(header.data()), std::streamsize(header.size()));
  out.write(reinterpret_cast<const char*>(vlrs.data()), std::streamsize(vlrs.size()));

  // Points, encoded in parallel a chunk at a time.
  const std::size_t chunk = 1 << 20;
  std::vector<unsigned char> buffer;
  const int gps_at = f == 1 || f == 3 ? 20 : 22;
  const int rgb_at = RgbOffset(f);
  for (std::size_t begin = 0; begin < n; begin += chunk) {
    const std::size_t end = std::min<std::size_t>(n, begin + chunk);
    buffer.assign((end - begin) * record_length, 0);
    tbb::parallel_for(tbb::blocked_range<std::size_t>(begin, end, 1 << 14), [&](const tbb::blocked_range<std::size_t>& r) {
      for (std::size_t i = r.begin(); i < r.end(); ++i) {
        unsigned char* p = &buffer[(i - begin) * record_length];
        const Eigen::Vector3d& x = cloud.xyz[i];
        for (int k = 0; k < 3; ++k)
          Store<std::int32_t>(p + 4 * k, std::int32_t(std::llround((x[k] - offset[k]) / options.scale[k])));
        if (!cloud.intensity.empty()) Store<std::uint16_t>(p + 12, cloud.intensity[i]);
        const int ret = cloud.return_number.empty() ? 1 : cloud.return_number[i];
        const int nret = cloud.number_of_returns.empty() ? 1 : cloud.number_of_returns[i];
        const int cls = cloud.classification.empty() ? 0 : cloud.classification[i];
        const int psid = cloud.point_source_id.empty() ? 0 : cloud.point_source_id[i];
        if (f14) {
          p[14] = std::uint8_t((ret & 0x0F) | ((nret & 0x0F) << 4));
          p[16] = std::uint8_t(cls);
          Store<std::uint16_t>(p + 20, std::uint16_t(psid));
        } else {
          p[14] = std::uint8_t((ret & 0x07) | ((nret & 0x07) << 3));
          p[15] = std::uint8_t(cls & 0x1F);
          Store<std::uint16_t>(p + 18, std::uint16_t(psid));
        }
        if (HasGpsTime(f) && gps) Store<double>(p + gps_at, cloud.gps_time[i]);
        if (HasRgb(f) && rgb)
          for (int c = 0; c < 3; ++c) Store<std::uint16_t>(p + rgb_at + 2 * c, cloud.rgb[i][c]);
        for (std::size_t k = 0; k < cloud.scalars.size(); ++k) Store<float>(p + standard + 4 * k, cloud.scalars[k].values[i]);
      }
    });
    out.write(reinterpret_cast<const char*>(buffer.data()), std::streamsize(buffer.size()));
  }
  out.flush();
  if (!out) throw FileError(where, "write failed (disk full?)");
  out.close();
  out_file.Commit();
}

}  // namespace wami
