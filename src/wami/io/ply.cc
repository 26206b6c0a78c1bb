#include "wami/io/ply.h"

#include <algorithm>
#include <bit>
#include <charconv>
#include <cmath>
#include <cstring>
#include <fstream>
#include <functional>
#include <sstream>

#include "spdlog/fmt/fmt.h"
#include "wami/core/error.h"
#include "wami/core/file_util.h"
#include "wami/core/text.h"

namespace wami {

namespace {

enum class Type { kI8, kU8, kI16, kU16, kI32, kU32, kF32, kF64 };

std::optional<Type> ParseType(const std::string& s) {
  if (s == "char" || s == "int8") return Type::kI8;
  if (s == "uchar" || s == "uint8") return Type::kU8;
  if (s == "short" || s == "int16") return Type::kI16;
  if (s == "ushort" || s == "uint16") return Type::kU16;
  if (s == "int" || s == "int32") return Type::kI32;
  if (s == "uint" || s == "uint32") return Type::kU32;
  if (s == "float" || s == "float32") return Type::kF32;
  if (s == "double" || s == "float64") return Type::kF64;
  return std::nullopt;
}
int TypeSize(Type t) {
  switch (t) {
    case Type::kI8: case Type::kU8: return 1;
    case Type::kI16: case Type::kU16: return 2;
    case Type::kI32: case Type::kU32: case Type::kF32: return 4;
    case Type::kF64: return 8;
  }
  return 0;
}

struct Property {
  std::string name;
  Type type = Type::kF32;
  bool is_list = false;
  Type count_type = Type::kU8;
};
struct Element {
  std::string name;
  std::uint64_t count = 0;
  std::vector<Property> properties;
  // Parsed data: one column of doubles per scalar property; lists as flat values + offsets.
  std::vector<std::vector<double>> columns;
  std::vector<std::vector<std::int64_t>> list_values;
  std::vector<std::vector<std::uint64_t>> list_offsets;  // size count+1 per list property
};
struct PlyData {
  enum class Format { kAscii, kLittle, kBig } format = Format::kAscii;
  std::vector<std::string> comments;
  std::vector<Element> elements;
  std::size_t data_start = 0;
  const Element* Find(const std::string& name) const {
    for (const auto& e : elements)
      if (e.name == name) return &e;
    return nullptr;
  }
};

PlyData ParseHeader(const std::string& path, const std::vector<char>& bytes) {
  PlyData ply;
  const std::string_view all(bytes.data(), bytes.size());
  if (all.substr(0, 4) != "ply\n" && all.substr(0, 5) != "ply\r\n")
    throw FileError(path, "not a PLY file (wrong magic, expected 'ply')");
  const std::size_t end = all.find("end_header");
  if (end == std::string_view::npos) throw FileError(path, "PLY header has no 'end_header' (truncated?)");
  std::size_t data_start = all.find('\n', end);
  if (data_start == std::string_view::npos) throw FileError(path, "PLY header is not terminated by a newline");
  ply.data_start = data_start + 1;
  std::istringstream header(std::string(all.substr(0, end)));
  std::string line;
  std::getline(header, line);
  bool have_format = false;
  int line_no = 1;
  while (std::getline(header, line)) {
    ++line_no;
    if (!line.empty() && line.back() == '\r') line.pop_back();
    std::istringstream words(line);
    std::string key;
    words >> key;
    if (key.empty()) continue;
    if (key == "format") {
      std::string f, version;
      words >> f >> version;
      if (f == "ascii") ply.format = PlyData::Format::kAscii;
      else if (f == "binary_little_endian") ply.format = PlyData::Format::kLittle;
      else if (f == "binary_big_endian") ply.format = PlyData::Format::kBig;
      else throw FileError(path, fmt::format("PLY header line {}: unknown format '{}'", line_no, f));
      have_format = true;
    } else if (key == "comment" || key == "obj_info") {
      const std::size_t text = line.find_first_not_of(" \t", line.find(key) + key.size());
      ply.comments.push_back(text == std::string::npos ? "" : line.substr(text));
    } else if (key == "element") {
      Element e;
      std::string count;
      words >> e.name >> count;
      const auto r = std::from_chars(count.data(), count.data() + count.size(), e.count);
      if (e.name.empty() || r.ec != std::errc() || r.ptr != count.data() + count.size())
        throw FileError(path, fmt::format("PLY header line {}: bad element line '{}'", line_no, line));
      ply.elements.push_back(std::move(e));
    } else if (key == "property") {
      if (ply.elements.empty()) throw FileError(path, fmt::format("PLY header line {}: property before any element", line_no));
      Property p;
      std::string type;
      words >> type;
      if (type == "list") {
        std::string ct, it;
        words >> ct >> it >> p.name;
        const auto c = ParseType(ct), i = ParseType(it);
        if (!c || !i || *c == Type::kF32 || *c == Type::kF64 || p.name.empty())
          throw FileError(path, fmt::format("PLY header line {}: bad list property '{}'", line_no, line));
        p.is_list = true;
        p.count_type = *c;
        p.type = *i;
      } else {
        const auto t = ParseType(type);
        words >> p.name;
        if (!t || p.name.empty()) throw FileError(path, fmt::format("PLY header line {}: bad property '{}'", line_no, line));
        p.type = *t;
      }
      ply.elements.back().properties.push_back(p);
    } else {
      throw FileError(path, fmt::format("PLY header line {}: unknown keyword '{}'", line_no, key));
    }
  }
  if (!have_format) throw FileError(path, "PLY header has no 'format' line");
  return ply;
}

template <typename T>
T LoadSwapped(const char* p, bool swap) {
  T v;
  std::memcpy(&v, p, sizeof(T));
  if (swap) {
    char b[sizeof(T)];
    std::memcpy(b, &v, sizeof(T));
    std::reverse(b, b + sizeof(T));
    std::memcpy(&v, b, sizeof(T));
  }
  return v;
}
double LoadValue(const char* p, Type t, bool swap) {
  switch (t) {
    case Type::kI8: return LoadSwapped<std::int8_t>(p, swap);
    case Type::kU8: return LoadSwapped<std::uint8_t>(p, swap);
    case Type::kI16: return LoadSwapped<std::int16_t>(p, swap);
    case Type::kU16: return LoadSwapped<std::uint16_t>(p, swap);
    case Type::kI32: return LoadSwapped<std::int32_t>(p, swap);
    case Type::kU32: return LoadSwapped<std::uint32_t>(p, swap);
    case Type::kF32: return LoadSwapped<float>(p, swap);
    case Type::kF64: return LoadSwapped<double>(p, swap);
  }
  return 0;
}

void ParseBody(const std::string& path, const std::vector<char>& bytes, PlyData& ply) {
  const char* p = bytes.data() + ply.data_start;
  const char* const end = bytes.data() + bytes.size();
  const bool binary = ply.format != PlyData::Format::kAscii;
  const bool swap = (ply.format == PlyData::Format::kBig) == (std::endian::native == std::endian::little);
  for (Element& e : ply.elements) {
    // The smallest possible record bounds the count before anything is allocated.
    std::size_t min_record = 0;
    for (const auto& prop : e.properties) min_record += prop.is_list ? TypeSize(prop.count_type) : TypeSize(prop.type);
    const std::uint64_t remaining = std::uint64_t(end - p);
    const std::uint64_t max_fit = binary ? (min_record ? remaining / min_record : e.count) : remaining / std::max<std::size_t>(1, 2 * e.properties.size());
    if (e.count > max_fit)
      throw FileError(path, fmt::format("header says {} '{}' elements but the file holds at most {} (truncated?)", e.count, e.name, max_fit));
    e.columns.assign(e.properties.size(), {});
    e.list_values.assign(e.properties.size(), {});
    e.list_offsets.assign(e.properties.size(), {});
    for (std::size_t k = 0; k < e.properties.size(); ++k) {
      if (e.properties[k].is_list) e.list_offsets[k].reserve(e.count + 1), e.list_offsets[k].push_back(0);
      else e.columns[k].resize(e.count);
    }
    auto fail = [&](std::uint64_t i, const std::string& what) {
      throw FileError(path, fmt::format("'{}' element {} of {}: {}", e.name, i, e.count, what));
    };
    for (std::uint64_t i = 0; i < e.count; ++i) {
      for (std::size_t k = 0; k < e.properties.size(); ++k) {
        const Property& prop = e.properties[k];
        auto read_one = [&](Type t) -> double {
          if (binary) {
            const int size = TypeSize(t);
            if (end - p < size) fail(i, "file ends inside the element (truncated)");
            const double v = LoadValue(p, t, swap);
            p += size;
            return v;
          }
          while (p < end && (*p == ' ' || *p == '\t' || *p == '\r' || *p == '\n')) ++p;
          if (p >= end) fail(i, "file ends inside the element (truncated)");
          double v = 0;
          const auto r = std::from_chars(p, end, v);
          if (r.ec != std::errc()) fail(i, fmt::format("'{}' is not a number", PrintableWord(p, end)));
          p = r.ptr;
          return v;
        };
        if (prop.is_list) {
          const double count = read_one(prop.count_type);
          if (count < 0 || count != std::floor(count) || count > 1e6) fail(i, fmt::format("bad list length {}", count));
          const std::uint64_t c = std::uint64_t(count);
          if (binary && std::uint64_t(end - p) < c * TypeSize(prop.type)) fail(i, "file ends inside a list (truncated)");
          for (std::uint64_t j = 0; j < c; ++j) e.list_values[k].push_back(std::int64_t(read_one(prop.type)));
          e.list_offsets[k].push_back(e.list_values[k].size());
        } else {
          e.columns[k][i] = read_one(prop.type);
        }
      }
    }
  }
}

PlyData ReadPly(const std::filesystem::path& path) {
  const std::vector<char> bytes = ReadFileBytes(path);
  PlyData ply = ParseHeader(path.string(), bytes);
  ParseBody(path.string(), bytes, ply);
  return ply;
}

int Column(const Element& e, const std::string& name) {
  for (std::size_t k = 0; k < e.properties.size(); ++k)
    if (!e.properties[k].is_list && e.properties[k].name == name) return int(k);
  return -1;
}

struct VertexData {
  const Element* element = nullptr;  // the "vertex" element
  std::vector<Eigen::Vector3d> xyz;
  std::string crs_wkt;
};

std::string CrsOfComments(const std::vector<std::string>& comments) {
  for (const auto& c : comments)
    if (c.rfind("crs_wkt ", 0) == 0) return c.substr(8);
  return "";
}

VertexData ReadVertices(const std::string& path, const PlyData& ply, std::vector<int>* used) {
  const Element* v = ply.Find("vertex");
  if (!v) throw FileError(path, "PLY file has no 'vertex' element");
  const int cx = Column(*v, "x"), cy = Column(*v, "y"), cz = Column(*v, "z");
  if (cx < 0 || cy < 0 || cz < 0) throw FileError(path, "PLY 'vertex' element lacks x, y or z");
  Eigen::Vector3d offset = Eigen::Vector3d::Zero();
  VertexData out;
  out.element = v;
  for (const auto& c : ply.comments) {
    if (c.rfind("offset ", 0) == 0) {
      std::istringstream s(c.substr(7));
      if (!(s >> offset.x() >> offset.y() >> offset.z()) || !offset.allFinite())
        throw FileError(path, "bad 'comment offset' line: " + c);
    }
  }
  out.crs_wkt = CrsOfComments(ply.comments);
  out.xyz.resize(v->count);
  for (std::uint64_t i = 0; i < v->count; ++i) {
    out.xyz[i] = Eigen::Vector3d(v->columns[cx][i], v->columns[cy][i], v->columns[cz][i]) + offset;
    if (!out.xyz[i].allFinite()) throw FileError(path, fmt::format("vertex {} has a non-finite coordinate", i));
  }
  *used = {cx, cy, cz};
  return out;
}

template <typename T>
std::vector<T> TakeColumn(const Element& e, int k, std::vector<int>& used) {
  std::vector<T> out;
  if (k < 0) return out;
  used.push_back(k);
  out.reserve(e.count);
  for (double x : e.columns[k]) out.push_back(static_cast<T>(x));
  return out;
}

// Every scalar vertex property not taken by a named attribute, as a float field.
std::vector<ScalarField> RemainingScalars(const Element& e, const std::vector<int>& used) {
  std::vector<ScalarField> out;
  for (std::size_t k = 0; k < e.properties.size(); ++k) {
    if (e.properties[k].is_list || std::find(used.begin(), used.end(), int(k)) != used.end()) continue;
    ScalarField s{e.properties[k].name, {}};
    s.values.reserve(e.count);
    for (double x : e.columns[k]) s.values.push_back(float(x));
    out.push_back(std::move(s));
  }
  return out;
}

}  // namespace

std::uint64_t PlyHeaderInfo::VertexCount() const {
  for (const auto& e : elements)
    if (e.name == "vertex") return e.count;
  return 0;
}
std::uint64_t PlyHeaderInfo::FaceCount() const {
  for (const auto& e : elements)
    if (e.name == "face") return e.count;
  return 0;
}

PlyHeaderInfo ReadPlyHeader(const std::filesystem::path& path) {
  // Headers are small: read the start of the file, the whole only if the header runs past it.
  constexpr std::size_t kPrefix = 1 << 20;
  std::vector<char> bytes = ReadFilePrefix(path, kPrefix);
  if (bytes.size() == kPrefix && std::string_view(bytes.data(), bytes.size()).find("end_header") == std::string_view::npos)
    bytes = ReadFileBytes(path);
  const PlyData ply = ParseHeader(path.string(), bytes);
  PlyHeaderInfo info;
  info.format = ply.format == PlyData::Format::kAscii ? "ascii"
                : ply.format == PlyData::Format::kLittle ? "binary_little_endian" : "binary_big_endian";
  info.comments = ply.comments;
  info.crs_wkt = CrsOfComments(ply.comments);
  for (const auto& e : ply.elements) {
    PlyElementInfo ei{e.name, e.count, {}};
    for (const auto& p : e.properties) ei.properties.push_back(p.name);
    info.elements.push_back(ei);
  }
  return info;
}

PointCloud ReadPlyPointCloud(const std::filesystem::path& path) {
  const PlyData ply = ReadPly(path);
  const std::string where = path.string();
  std::vector<int> used;
  VertexData vd = ReadVertices(where, ply, &used);
  const Element& v = *vd.element;
  PointCloud cloud;
  cloud.xyz = std::move(vd.xyz);
  cloud.crs_wkt = vd.crs_wkt;
  cloud.intensity = TakeColumn<std::uint16_t>(v, Column(v, "intensity"), used);
  int cls = Column(v, "classification");
  if (cls < 0) cls = Column(v, "class");
  cloud.classification = TakeColumn<std::uint8_t>(v, cls, used);
  cloud.return_number = TakeColumn<std::uint8_t>(v, Column(v, "return_number"), used);
  cloud.number_of_returns = TakeColumn<std::uint8_t>(v, Column(v, "number_of_returns"), used);
  cloud.gps_time = TakeColumn<double>(v, Column(v, "gps_time"), used);
  cloud.point_source_id = TakeColumn<std::uint16_t>(v, Column(v, "point_source_id"), used);
  const int r = Column(v, "red"), g = Column(v, "green"), b = Column(v, "blue");
  if (r >= 0 && g >= 0 && b >= 0) {
    const bool wide = v.properties[r].type == Type::kU16;
    const double k = wide ? 1.0 : 257.0;
    cloud.rgb.resize(v.count);
    for (std::uint64_t i = 0; i < v.count; ++i)
      cloud.rgb[i] = {std::uint16_t(v.columns[r][i] * k), std::uint16_t(v.columns[g][i] * k), std::uint16_t(v.columns[b][i] * k)};
    used.insert(used.end(), {r, g, b});
  }
  cloud.scalars = RemainingScalars(v, used);
  return cloud;
}

TriangleMesh ReadPlyMesh(const std::filesystem::path& path) {
  const PlyData ply = ReadPly(path);
  const std::string where = path.string();
  std::vector<int> used;
  VertexData vd = ReadVertices(where, ply, &used);
  const Element& v = *vd.element;
  TriangleMesh mesh;
  mesh.vertices = std::move(vd.xyz);
  mesh.crs_wkt = vd.crs_wkt;
  const int nx = Column(v, "nx"), ny = Column(v, "ny"), nz = Column(v, "nz");
  if (nx >= 0 && ny >= 0 && nz >= 0) {
    mesh.vertex_normals.resize(v.count);
    for (std::uint64_t i = 0; i < v.count; ++i)
      mesh.vertex_normals[i] = Eigen::Vector3f(float(v.columns[nx][i]), float(v.columns[ny][i]), float(v.columns[nz][i]));
    used.insert(used.end(), {nx, ny, nz});
  }
  const int r = Column(v, "red"), g = Column(v, "green"), b = Column(v, "blue");
  if (r >= 0 && g >= 0 && b >= 0) {
    mesh.vertex_colors.resize(v.count);
    for (std::uint64_t i = 0; i < v.count; ++i)
      mesh.vertex_colors[i] = {std::uint8_t(v.columns[r][i]), std::uint8_t(v.columns[g][i]), std::uint8_t(v.columns[b][i])};
    used.insert(used.end(), {r, g, b});
  }
  mesh.vertex_scalars = RemainingScalars(v, used);
  const Element* f = ply.Find("face");
  if (!f || f->count == 0) throw FileError(where, "PLY file has no faces (read it as a point cloud)");
  int list = -1;
  for (std::size_t k = 0; k < f->properties.size(); ++k)
    if (f->properties[k].is_list && (f->properties[k].name == "vertex_indices" || f->properties[k].name == "vertex_index"))
      list = int(k);
  if (list < 0) throw FileError(where, "PLY 'face' element has no vertex_indices list");
  const auto& values = f->list_values[list];
  const auto& offsets = f->list_offsets[list];
  const std::uint64_t nv = mesh.vertices.size();
  for (std::uint64_t i = 0; i < f->count; ++i) {
    const std::uint64_t a = offsets[i], e = offsets[i + 1];
    if (e - a < 3) throw FileError(where, fmt::format("face {} has {} vertices (at least 3 needed)", i, e - a));
    for (std::uint64_t j = a; j < e; ++j)
      if (values[j] < 0 || std::uint64_t(values[j]) >= nv)
        throw FileError(where, fmt::format("face {} references vertex {} but there are only {} vertices", i, values[j], nv));
    for (std::uint64_t j = a + 1; j + 1 < e; ++j)
      mesh.faces.push_back({std::uint32_t(values[a]), std::uint32_t(values[j]), std::uint32_t(values[j + 1])});
  }
  return mesh;
}

// ---------------------------------------------------------------------------------------------------
namespace {

class PlyWriter {
 public:
  PlyWriter(const std::filesystem::path& path, const PlyWriteOptions& o) : path_(path), options_(o) {}
  struct Column {
    std::string type;  // PLY type name
    std::string name;
    std::function<void(std::size_t, std::string&)> binary;
    std::function<void(std::size_t, std::string&)> ascii;
  };
  template <typename T>
  static Column Make(const std::string& type, const std::string& name, std::function<T(std::size_t)> get) {
    return {type, name,
            [get](std::size_t i, std::string& out) {
              const T v = get(i);
              out.append(reinterpret_cast<const char*>(&v), sizeof(T));
            },
            [get](std::size_t i, std::string& out) {
              if constexpr (std::is_floating_point_v<T>) out += fmt::format("{}", get(i));
              else out += std::to_string(get(i));
            }};
  }

  void Write(const std::string& crs_wkt, std::size_t vertex_count, const std::vector<Column>& vertex_columns,
             const std::vector<std::array<std::uint32_t, 3>>* faces) {
    std::string out = "ply\n";
    out += options_.binary ? "format binary_little_endian 1.0\n" : "format ascii 1.0\n";
    out += "comment written by wami\n";
    if (!crs_wkt.empty()) {
      out += "comment crs_wkt " + OnOneLine(crs_wkt) + "\n";
    }
    if (options_.float32) out += fmt::format("comment offset {:.17g} {:.17g} {:.17g}\n", options_.offset.x(), options_.offset.y(), options_.offset.z());
    out += fmt::format("element vertex {}\n", vertex_count);
    for (const auto& c : vertex_columns) out += "property " + c.type + " " + c.name + "\n";
    if (faces) out += fmt::format("element face {}\nproperty list uchar int vertex_indices\n", faces->size());
    out += "end_header\n";
    out.reserve(out.size() + vertex_count * 32);
    for (std::size_t i = 0; i < vertex_count; ++i) {
      for (std::size_t k = 0; k < vertex_columns.size(); ++k) {
        if (options_.binary) vertex_columns[k].binary(i, out);
        else {
          if (k) out += ' ';
          vertex_columns[k].ascii(i, out);
        }
      }
      if (!options_.binary) out += '\n';
    }
    if (faces) {
      for (const auto& f : *faces) {
        if (options_.binary) {
          out.push_back(char(3));
          for (auto idx : f) {
            const std::int32_t v = std::int32_t(idx);
            out.append(reinterpret_cast<const char*>(&v), 4);
          }
        } else {
          out += fmt::format("3 {} {} {}\n", f[0], f[1], f[2]);
        }
      }
    }
    WriteFileAtomic(path_, out);
  }

 private:
  std::filesystem::path path_;
  PlyWriteOptions options_;
};

template <typename Points>
std::vector<PlyWriter::Column> XyzColumns(const Points& xyz, const PlyWriteOptions& o) {
  std::vector<PlyWriter::Column> cols;
  for (int k = 0; k < 3; ++k) {
    const std::string name(1, "xyz"[k]);
    if (o.float32) {
      const double off = o.offset[k];
      cols.push_back(PlyWriter::Make<float>("float", name, [&xyz, k, off](std::size_t i) { return float(xyz[i][k] - off); }));
    } else {
      cols.push_back(PlyWriter::Make<double>("double", name, [&xyz, k](std::size_t i) { return xyz[i][k]; }));
    }
  }
  return cols;
}

}  // namespace

void WritePlyPointCloud(const std::filesystem::path& path, const PointCloud& cloud, const PlyWriteOptions& options) {
  cloud.CheckConsistent();
  auto cols = XyzColumns(cloud.xyz, options);
  using W = PlyWriter;
  if (!cloud.intensity.empty()) cols.push_back(W::Make<std::uint16_t>("ushort", "intensity", [&](std::size_t i) { return cloud.intensity[i]; }));
  if (!cloud.classification.empty()) cols.push_back(W::Make<std::uint8_t>("uchar", "classification", [&](std::size_t i) { return cloud.classification[i]; }));
  if (!cloud.return_number.empty()) cols.push_back(W::Make<std::uint8_t>("uchar", "return_number", [&](std::size_t i) { return cloud.return_number[i]; }));
  if (!cloud.number_of_returns.empty()) cols.push_back(W::Make<std::uint8_t>("uchar", "number_of_returns", [&](std::size_t i) { return cloud.number_of_returns[i]; }));
  if (!cloud.gps_time.empty()) cols.push_back(W::Make<double>("double", "gps_time", [&](std::size_t i) { return cloud.gps_time[i]; }));
  if (!cloud.point_source_id.empty()) cols.push_back(W::Make<std::uint16_t>("ushort", "point_source_id", [&](std::size_t i) { return cloud.point_source_id[i]; }));
  if (!cloud.rgb.empty())
    for (int c = 0; c < 3; ++c)
      cols.push_back(W::Make<std::uint16_t>("ushort", c == 0 ? "red" : c == 1 ? "green" : "blue", [&cloud, c](std::size_t i) { return cloud.rgb[i][c]; }));
  for (const auto& s : cloud.scalars) cols.push_back(W::Make<float>("float", s.name, [&s](std::size_t i) { return s.values[i]; }));
  PlyWriter(path, options).Write(cloud.crs_wkt, cloud.size(), cols, nullptr);
}

void WritePlyMesh(const std::filesystem::path& path, const TriangleMesh& mesh, const PlyWriteOptions& options) {
  mesh.CheckConsistent();
  auto cols = XyzColumns(mesh.vertices, options);
  using W = PlyWriter;
  if (!mesh.vertex_normals.empty())
    for (int c = 0; c < 3; ++c)
      cols.push_back(W::Make<float>("float", std::string("n") + "xyz"[c], [&mesh, c](std::size_t i) { return mesh.vertex_normals[i][c]; }));
  if (!mesh.vertex_colors.empty())
    for (int c = 0; c < 3; ++c)
      cols.push_back(W::Make<std::uint8_t>("uchar", c == 0 ? "red" : c == 1 ? "green" : "blue", [&mesh, c](std::size_t i) { return mesh.vertex_colors[i][c]; }));
  for (const auto& s : mesh.vertex_scalars) cols.push_back(W::Make<float>("float", s.name, [&s](std::size_t i) { return s.values[i]; }));
  PlyWriter(path, options).Write(mesh.crs_wkt, mesh.vertices.size(), cols, &mesh.faces);
}

}  // namespace wami
