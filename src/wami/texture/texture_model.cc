#include "wami/texture/texture_model.h"

#include <fmt/format.h>
#include <tbb/parallel_for.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstring>
#include <fstream>
#include <limits>
#include <opencv2/imgproc.hpp>

#include "wami/core/error.h"
#include "wami/core/file_util.h"
#include "wami/core/robust_fit.h"
#include "wami/texture/render.h"

namespace wami {

double ViewAzimuthDeg(const Rigid3d& cam_from_world) {
  // The optical axis in the world, reversed: from where the frame looks towards its camera.
  const Eigen::Vector3d axis = cam_from_world.RotationMatrix().transpose() * Eigen::Vector3d::UnitZ();
  return std::atan2(-axis.x(), -axis.y()) * 180.0 / M_PI;
}

bool LooksFromWithin(double view_azimuth_deg, double centre_deg, double halfwidth_deg) {
  return std::abs(std::remainder(view_azimuth_deg - centre_deg, 360.0)) <= halfwidth_deg;
}

namespace {

constexpr float kNaN = std::numeric_limits<float>::quiet_NaN();

cv::Mat GreyFloat(const cv::Mat& image) {
  cv::Mat grey = image;
  if (image.channels() == 3) cv::cvtColor(image, grey, cv::COLOR_BGR2GRAY);
  else if (image.channels() == 4) cv::cvtColor(image, grey, cv::COLOR_BGRA2GRAY);
  else if (image.channels() != 1) throw Error(fmt::format("texture: frames with {} channels are not supported", image.channels()));
  cv::Mat out;
  if (grey.depth() == CV_8U) grey.convertTo(out, CV_32F);
  else if (grey.depth() == CV_16U) grey.convertTo(out, CV_32F, 1.0 / 256.0);
  else if (grey.depth() == CV_32F) out = grey;
  else throw Error("texture: frames must be 8- or 16-bit");
  return out;
}

float Bilinear(const cv::Mat& img, float u, float v) {
  const int c = int(u), r = int(v);
  const float fu = u - float(c), fv = v - float(r);
  const float* p0 = img.ptr<float>(r) + c;
  const float* p1 = img.ptr<float>(r + 1) + c;
  return (1 - fv) * ((1 - fu) * p0[0] + fu * p0[1]) + fv * ((1 - fu) * p1[0] + fu * p1[1]);
}

std::uint64_t MeshFingerprint(const std::vector<Eigen::Vector3f>& v, const std::vector<std::array<std::uint32_t, 3>>& f) {
  std::uint64_t h = 1469598103934665603ULL;
  auto mix = [&](std::uint64_t x) { h = (h ^ x) * 1099511628211ULL; };
  mix(v.size()), mix(f.size());
  for (const auto& p : v)
    for (int k = 0; k < 3; ++k) {
      std::uint32_t bits;
      std::memcpy(&bits, &p[k], 4);
      mix(bits);
    }
  for (const auto& t : f) mix(t[0]), mix(t[1]), mix(t[2]);
  return h;
}

// The mesh's fingerprint, with the ground skirt's vertex range mixed in when there is one (so that a
// model without a skirt has the version 1 checksum).
std::uint64_t ModelFingerprint(const std::vector<Eigen::Vector3f>& v, const std::vector<std::array<std::uint32_t, 3>>& f,
                               std::uint32_t skirt_begin, std::uint32_t skirt_end) {
  std::uint64_t h = MeshFingerprint(v, f);
  if (skirt_begin == skirt_end) return h;
  for (std::uint64_t x : {std::uint64_t(skirt_begin), std::uint64_t(skirt_end)}) h = (h ^ x) * 1099511628211ULL;
  return h;
}

// Z-order (Morton) of the face centroids on a 2 m grid: renders look up texels of neighbouring pixels,
// which then sit near each other in memory (3x fewer cache misses than a grid mesh's row order).
void SortFacesSpatially(const std::vector<Eigen::Vector3f>& v, std::vector<std::array<std::uint32_t, 3>>* faces) {
  Eigen::AlignedBox2f box;
  for (const auto& p : v) box.extend(p.head<2>());
  auto spread = [](std::uint32_t x) {
    std::uint64_t r = x & 0xFFFF;
    r = (r | (r << 8)) & 0x00FF00FFULL;
    r = (r | (r << 4)) & 0x0F0F0F0FULL;
    r = (r | (r << 2)) & 0x33333333ULL;
    r = (r | (r << 1)) & 0x55555555ULL;
    return r;
  };
  std::vector<std::pair<std::uint64_t, std::uint32_t>> keys(faces->size());
  for (std::size_t t = 0; t < faces->size(); ++t) {
    const auto& f = (*faces)[t];
    const Eigen::Vector2f c = (v[f[0]].head<2>() + v[f[1]].head<2>() + v[f[2]].head<2>()) / 3.0f - box.min();
    const auto qx = std::uint32_t(std::clamp(c.x() * 0.5f, 0.0f, 65535.0f)), qy = std::uint32_t(std::clamp(c.y() * 0.5f, 0.0f, 65535.0f));
    keys[t] = {spread(qx) | (spread(qy) << 1), std::uint32_t(t)};
  }
  std::stable_sort(keys.begin(), keys.end(), [](const auto& a, const auto& b) { return a.first < b.first; });
  std::vector<std::array<std::uint32_t, 3>> sorted(faces->size());
  for (std::size_t k = 0; k < keys.size(); ++k) sorted[k] = (*faces)[keys[k].second];
  *faces = std::move(sorted);
}

}  // namespace

float HistogramQuantile(const std::uint8_t* bins, int total, float q) {
  if (total <= 0) return kNaN;
  const float target = q * float(total);
  float cum = 0;
  int last = 0;
  for (int b = 0; b < kTextureBins; ++b) {
    if (bins[b] == 0) continue;
    last = b;
    if (cum + bins[b] >= target) return kTextureBinWidth * (float(b) + std::max(0.0f, target - cum) / float(bins[b]));
    cum += bins[b];
  }
  return kTextureBinWidth * float(last + 1);
}

TextureModel::TextureModel(std::vector<Eigen::Vector3f> vertices, std::vector<std::array<std::uint32_t, 3>> faces,
                           double texel_size_m, int max_resolution, std::uint32_t skirt_vertices)
    : vertices_(std::move(vertices)), faces_(std::move(faces)) {
  if (faces_.empty()) throw Error("texture: the mesh has no triangles");
  for (const auto& f : faces_)
    for (std::uint32_t i : f)
      if (i >= vertices_.size()) throw Error("texture: a mesh face indexes a missing vertex");
  WAMI_CHECK(skirt_vertices <= vertices_.size());
  skirt_end_ = std::uint32_t(vertices_.size()), skirt_begin_ = skirt_end_ - skirt_vertices;
  // (A skirt face split here would lose its flag: its new midpoints lie past the skirt's range. The
  // skirt's cells are small enough not to be split; see BuildTexture.)
  SubdivideForTexels(&vertices_, &faces_, texel_size_m, max_resolution);
  SortFacesSpatially(vertices_, &faces_);
  FlagSkirtFaces();
  atlas_ = TexelAtlas(vertices_, faces_, texel_size_m, max_resolution);
  bins_.assign(std::size_t(atlas_.texel_count()) * kTextureBins, 0);
  count_.assign(atlas_.texel_count(), 0);
}

void TextureModel::FlagSkirtFaces() {
  skirt_face_.clear();
  if (skirt_begin_ == skirt_end_) return;
  skirt_face_.resize(faces_.size());
  for (std::size_t t = 0; t < faces_.size(); ++t)
    skirt_face_[t] = IsSkirtVertex(faces_[t][0]) && IsSkirtVertex(faces_[t][1]) && IsSkirtVertex(faces_[t][2]);
}

std::size_t TextureModel::skirt_faces() const { return std::size_t(std::count(skirt_face_.begin(), skirt_face_.end(), 1)); }

bool TextureModel::HasFrame(std::int64_t id) const {
  return std::any_of(frames_.begin(), frames_.end(), [&](const FrameObservation& f) { return f.frame_id == id; });
}

std::size_t TextureModel::memory_bytes() const {
  return bins_.size() + count_.size() * 2 + scratch_.size() * 4 + vertices_.size() * 12 + faces_.size() * 17 +
         atlas_.triangle_count() * 4 + skirt_face_.size();
}

float TextureModel::Quantile(std::uint32_t texel, float q) const {
  const std::uint8_t* h = &bins_[std::size_t(texel) * kTextureBins];
  int total = 0;
  for (int b = 0; b < kTextureBins; ++b) total += h[b];
  return HistogramQuantile(h, total, q);
}

FrameObservation TextureModel::AddFrame(std::int64_t frame_id, const cv::Mat& image, const RayGrid& rays,
                                        const Rigid3d& cam_from_world, const RayScene& scene,
                                        const TextureSampling& sampling, tbb::task_arena& arena, const cv::Mat& exclude) {
  const auto t0 = std::chrono::steady_clock::now();
  const Camera& cam = rays.camera();
  const cv::Mat grey = GreyFloat(image);
  if (grey.cols != cam.width || grey.rows != cam.height)
    throw Error(fmt::format("texture: frame {} is {}x{}, its camera {}x{}", frame_id, grey.cols, grey.rows, cam.width, cam.height));
  WAMI_CHECK(exclude.empty() || (exclude.type() == CV_8U && exclude.size() == grey.size()));
  FrameObservation obs;
  obs.frame_id = frame_id;
  obs.view_azimuth_deg = ViewAzimuthDeg(cam_from_world);

  const cv::Mat range = RenderPerspective(scene, {}, rays, cam_from_world, {false, false}, arena).range;
  const Eigen::Matrix3d R = cam_from_world.RotationMatrix();
  const Eigen::Vector3d t = cam_from_world.translation;
  const Eigen::Vector3f centre = cam_from_world.Inverse().translation.cast<float>();
  const float cos_max = float(std::cos(sampling.max_incidence_deg * M_PI / 180));
  const float inv_f = float(1.0 / cam.fx());
  const float tol0 = float(sampling.depth_tolerance_m);
  const bool two_sided = sampling.two_sided;
  scratch_.assign(atlas_.texel_count(), kNaN);

  arena.execute([&] {
    tbb::parallel_for(tbb::blocked_range<std::size_t>(0, faces_.size(), 4096), [&](const tbb::blocked_range<std::size_t>& tris) {
      for (std::size_t tri = tris.begin(); tri != tris.end(); ++tri) {
        const auto& f = faces_[tri];
        const Eigen::Vector3f a = vertices_[f[0]], ab = vertices_[f[1]] - a, ac = vertices_[f[2]] - a;
        Eigen::Vector3f n = ab.cross(ac);
        const float area2 = n.norm();
        if (area2 <= 0) continue;
        n /= area2;
        const std::uint32_t first = atlas_.first(std::uint32_t(tri));
        TexelAtlas::ForEachTexel(atlas_.resolution(std::uint32_t(tri)), [&](int k, float b1, float b2) {
          const Eigen::Vector3f x = a + b1 * ab + b2 * ac;
          const Eigen::Vector3f to = x - centre;
          const float dist = to.norm();
          const float facing = -n.dot(to);  // > 0: the front (counter-clockwise) side faces the camera
          if (facing <= 0 && !two_sided) return;
          const float cos_inc = std::abs(facing) / dist;
          if (cos_inc < cos_max) return;
          const Eigen::Vector3d pc = R * x.cast<double>() + t;
          if (pc.z() <= 0) return;
          double px[2];
          ProjectToPixel(cam.params.data(), pc.data(), px);
          if (!(px[0] >= 0 && px[1] >= 0 && px[0] < cam.width - 1 && px[1] < cam.height - 1)) return;
          if (!exclude.empty() && exclude.at<std::uint8_t>(int(px[1] + 0.5), int(px[0] + 0.5))) return;
          const float buffer = range.at<float>(int(px[1] + 0.5), int(px[0] + 0.5));
          // Nearest-pixel depth on a tilted surface differs by up to ~0.75 px along the slope.
          const float tan_inc = std::min(4.0f, std::sqrt(std::max(0.0f, 1 - cos_inc * cos_inc)) / cos_inc);
          if (!(dist - buffer <= tol0 + 0.75f * dist * inv_f * tan_inc)) return;
          scratch_[first + k] = Bilinear(grey, float(px[0]), float(px[1]));
        });
      }
    });
  });

  // Photometric normalisation against the model so far.
  std::vector<float> model, seen;
  std::uint32_t texels_seen = 0;
  for (std::uint32_t i = 0; i < scratch_.size(); ++i) {
    if (std::isnan(scratch_[i])) continue;
    ++texels_seen;
    if (texels_seen % std::uint32_t(sampling.fit_stride) != 0 || count_[i] < sampling.min_fit_count) continue;
    model.push_back(Quantile(i, 0.5f));
    seen.push_back(scratch_[i]);
  }
  obs.texels_seen = texels_seen;
  obs.fit_candidates = std::uint32_t(model.size());
  if (int(model.size()) >= sampling.min_fit_texels) {
    const RobustLineFit fit = FitLineRobust(model, seen);
    if (fit.ok && fit.gain > 0.2 && fit.gain < 5) {
      obs.gain = fit.gain, obs.offset = fit.offset, obs.normalised = true;
      obs.fit_texels = std::uint32_t(fit.inliers), obs.fit_rms = fit.rms_inliers;
    }
  }

  const float inv_gain = float(1.0 / obs.gain), offset = float(obs.offset);
  arena.execute([&] {
    tbb::parallel_for(tbb::blocked_range<std::size_t>(0, scratch_.size(), 1 << 16), [&](const tbb::blocked_range<std::size_t>& r) {
      for (std::size_t i = r.begin(); i != r.end(); ++i) {
        if (std::isnan(scratch_[i])) continue;
        const float v = (scratch_[i] - offset) * inv_gain;
        const int bin = std::clamp(int(v / kTextureBinWidth), 0, kTextureBins - 1);
        std::uint8_t* h = &bins_[i * kTextureBins];
        if (h[bin] == 255)
          for (int b = 0; b < kTextureBins; ++b) h[b] = std::uint8_t((h[b] + 1) / 2);
        ++h[bin];
        if (count_[i] < 65535) ++count_[i];
      }
    });
  });
  obs.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  frames_.push_back(obs);
  return obs;
}

TexelStats TextureModel::Stats(int fill_passes, tbb::task_arena& arena) const {
  const std::uint32_t n = atlas_.texel_count();
  TexelStats s;
  s.texels.assign(n, TexelSummary{kNaN, kNaN, kNaN, kNaN, 0, kTexelUnknown});
  for (std::uint32_t i = 0; i < n; ++i) s.texels[i].count = count_[i];
  arena.execute([&] {
    tbb::parallel_for(tbb::blocked_range<std::uint32_t>(0, n, 1 << 14), [&](const tbb::blocked_range<std::uint32_t>& r) {
      for (std::uint32_t i = r.begin(); i != r.end(); ++i) {
        const std::uint8_t* h = &bins_[std::size_t(i) * kTextureBins];
        int total = 0;
        for (int b = 0; b < kTextureBins; ++b) total += h[b];
        if (total == 0) continue;
        s.texels[i].median = HistogramQuantile(h, total, 0.5f);
        s.texels[i].spread = 0.5f * (HistogramQuantile(h, total, 0.84f) - HistogramQuantile(h, total, 0.16f));
        s.texels[i].q05 = HistogramQuantile(h, total, 0.05f);
        s.texels[i].q95 = HistogramQuantile(h, total, 0.95f);
        s.texels[i].state = kTexelObserved;
      }
    });
  });

  // Triangle means of the seen texels; unseen texels of a seen triangle take them.
  const std::size_t tris = faces_.size();
  std::vector<float> tri_median(tris, kNaN), tri_spread(tris, kNaN);
  for (std::size_t t = 0; t < tris; ++t) {
    const std::uint32_t first = atlas_.first(std::uint32_t(t)), end = atlas_.end(std::uint32_t(t));
    double sm = 0, ss = 0;
    int k = 0;
    for (std::uint32_t i = first; i < end; ++i)
      if (s.texels[i].state == kTexelObserved) sm += s.texels[i].median, ss += s.texels[i].spread, ++k;
    if (k == 0) continue;
    tri_median[t] = float(sm / k), tri_spread[t] = float(ss / k);
  }
  // Rings of triangles around the valued ones, through shared vertices.
  std::vector<char> valued(tris);
  for (std::size_t t = 0; t < tris; ++t) valued[t] = !std::isnan(tri_median[t]);
  for (int pass = 0; pass < fill_passes; ++pass) {
    std::vector<double> vm(vertices_.size(), 0), vs(vertices_.size(), 0);
    std::vector<int> vn(vertices_.size(), 0);
    bool missing = false;
    for (std::size_t t = 0; t < tris; ++t) {
      if (!valued[t]) {
        missing = true;
        continue;
      }
      for (std::uint32_t v : faces_[t]) vm[v] += tri_median[t], vs[v] += tri_spread[t], ++vn[v];
    }
    if (!missing) break;
    std::vector<std::size_t> newly;
    for (std::size_t t = 0; t < tris; ++t) {
      if (valued[t]) continue;
      double m = 0, sp = 0;
      int k = 0;
      for (std::uint32_t v : faces_[t]) m += vm[v], sp += vs[v], k += vn[v];
      if (k == 0) continue;
      tri_median[t] = float(m / k), tri_spread[t] = float(sp / k);
      newly.push_back(t);
    }
    if (newly.empty()) break;
    for (std::size_t t : newly) valued[t] = 1;
  }
  for (std::size_t t = 0; t < tris; ++t) {
    if (!valued[t]) continue;
    const std::uint32_t first = atlas_.first(std::uint32_t(t)), end = atlas_.end(std::uint32_t(t));
    for (std::uint32_t i = first; i < end; ++i)
      if (s.texels[i].state != kTexelObserved) {
        s.texels[i].state = kTexelFilled;
        s.texels[i].median = tri_median[t], s.texels[i].spread = tri_spread[t];
        s.texels[i].q05 = tri_median[t] - 1.645f * tri_spread[t], s.texels[i].q95 = tri_median[t] + 1.645f * tri_spread[t];
      }
  }
  // The skirt's valued texels, seen or filled, are guesses: their surface is not the mesh's.
  for (std::size_t t = 0; t < tris && !skirt_face_.empty(); ++t) {
    if (!skirt_face_[t]) continue;
    for (std::uint32_t i = atlas_.first(std::uint32_t(t)); i < atlas_.end(std::uint32_t(t)); ++i)
      if (s.texels[i].state == kTexelObserved || s.texels[i].state == kTexelFilled) s.texels[i].state = kTexelGuessed;
  }
  return s;
}

// ------------------------------------------------------------------------------------------ file
namespace {

constexpr char kMagic[8] = {'W', 'A', 'M', 'I', 'T', 'E', 'X', '1'};
constexpr std::uint32_t kVersion = 3;  // 2: the ground skirt's vertex range after the texel count; 3: frames' view azimuths

template <class T>
void Put(std::string& out, const T& v) {
  out.append(reinterpret_cast<const char*>(&v), sizeof(T));
}
template <class T>
void PutVector(std::string& out, const std::vector<T>& v) {
  out.append(reinterpret_cast<const char*>(v.data()), v.size() * sizeof(T));
}

struct Reader {
  const std::vector<char>& bytes;
  std::size_t pos = 0;
  const std::filesystem::path& path;
  void Need(std::size_t n, const char* what) {
    if (bytes.size() - pos < n) throw FileError(path.string(), fmt::format("truncated texture model (in the {})", what));
  }
  template <class T>
  T Get(const char* what) {
    Need(sizeof(T), what);
    T v;
    std::memcpy(&v, bytes.data() + pos, sizeof(T));
    pos += sizeof(T);
    return v;
  }
  template <class T>
  void GetVector(std::vector<T>& v, std::uint64_t n, const char* what) {
    if (n > bytes.size() / sizeof(T) + 1) throw FileError(path.string(), fmt::format("texture model: {} count {} exceeds the file", what, n));
    Need(n * sizeof(T), what);
    v.resize(n);
    std::memcpy(v.data(), bytes.data() + pos, n * sizeof(T));
    pos += n * sizeof(T);
  }
};

// From the file's start: the magic and a version this build reads.
std::uint32_t ReadMagicAndVersion(Reader& in) {
  in.Need(8, "magic");
  if (std::memcmp(in.bytes.data(), kMagic, 8) != 0) throw FileError(in.path.string(), "not a wami texture model (bad magic)");
  in.pos = 8;
  const auto version = in.Get<std::uint32_t>("header");
  if (version < 1 || version > kVersion)
    throw FileError(in.path.string(), fmt::format("texture model version {} (this wami reads 1 to {})", version, kVersion));
  return version;
}

std::vector<FrameObservation> ReadFrameRecords(Reader& in, std::uint32_t version) {
  const auto frames = in.Get<std::uint32_t>("frames");
  if (frames > in.bytes.size()) throw FileError(in.path.string(), "texture model: frame count exceeds the file");
  std::vector<FrameObservation> out;
  for (std::uint32_t k = 0; k < frames; ++k) {
    FrameObservation f;
    f.frame_id = in.Get<std::int64_t>("frames"), f.gain = in.Get<double>("frames"), f.offset = in.Get<double>("frames");
    f.normalised = in.Get<std::uint8_t>("frames") != 0;
    f.texels_seen = in.Get<std::uint32_t>("frames"), f.fit_candidates = in.Get<std::uint32_t>("frames");
    f.fit_texels = in.Get<std::uint32_t>("frames");
    f.fit_rms = in.Get<double>("frames"), f.seconds = in.Get<double>("frames");
    if (version >= 3) {
      f.view_azimuth_deg = in.Get<double>("frames");
      if (!(std::isnan(f.view_azimuth_deg) || std::abs(f.view_azimuth_deg) <= 360))
        throw FileError(in.path.string(), fmt::format("texture model: frame {} has a view azimuth of {} degrees", f.frame_id, f.view_azimuth_deg));
    }
    out.push_back(f);
  }
  return out;
}

}  // namespace

TextureModelSummary TextureModel::ReadSummary(const std::filesystem::path& path) {
  std::ifstream file(path, std::ios::binary);
  if (!file) throw FileError(path.string(), "cannot open the texture model");
  file.seekg(0, std::ios::end);
  const auto size = std::uint64_t(file.tellg());
  auto read = [&](std::uint64_t at, std::uint64_t n, const char* what) {
    if (at > size || n > size - at) throw FileError(path.string(), fmt::format("truncated texture model (in the {})", what));
    std::vector<char> b(n);
    file.seekg(std::streamoff(at));
    file.read(b.data(), std::streamsize(n));
    if (!file) throw FileError(path.string(), fmt::format("cannot read the texture model's {}", what));
    return b;
  };
  // The header up to the CRS's length, then the rest of it: magic, version, texel size, CRS, origin,
  // counts, skirt range (version 2 on), checksum.
  std::vector<char> head = read(0, std::min<std::uint64_t>(size, 24), "header");
  Reader h{head, 0, path};
  const std::uint32_t version = ReadMagicAndVersion(h);
  h.Get<double>("header");
  const auto crs_len = h.Get<std::uint32_t>("header");
  const std::uint64_t rest = crs_len + 24 + 24 + (version >= 2 ? 8 : 0) + 8;
  std::vector<char> tail = read(24, rest, "header");
  Reader in{tail, 0, path};
  TextureModelSummary out;
  out.crs.assign(tail.data(), crs_len);
  in.pos = crs_len;
  for (int k = 0; k < 3; ++k) out.origin[k] = in.Get<double>("header");
  const auto nv = in.Get<std::uint64_t>("header"), nf = in.Get<std::uint64_t>("header");
  if (nv > size / 12 || nf > size / 13) throw FileError(path.string(), "texture model: mesh counts exceed the file");
  // The frames follow the vertices (3 x f32), faces (3 x u32) and resolutions (u8 per face); each record is
  // 53 bytes, 61 from version 3.
  const std::uint64_t frames_at = 24 + rest + nv * 12 + nf * 13;
  const std::vector<char> count = read(frames_at, 4, "frames");
  std::uint32_t frames;
  std::memcpy(&frames, count.data(), 4);
  const std::uint64_t record = version >= 3 ? 61 : 53;
  if (frames > (size - frames_at) / record) throw FileError(path.string(), "texture model: frame count exceeds the file");
  std::vector<char> records = read(frames_at, 4 + frames * record, "frames");
  Reader fr{records, 0, path};
  out.frames = ReadFrameRecords(fr, version);
  return out;
}

void TextureModel::Save(const std::filesystem::path& path) const {
  std::string out;
  out.reserve(bins_.size() + count_.size() * 2 + vertices_.size() * 12 + faces_.size() * 13 + 4096);
  out.append(kMagic, 8);
  Put(out, kVersion);
  Put(out, atlas_.texel_size_m());
  Put(out, std::uint32_t(crs.size()));
  out += crs;
  for (int k = 0; k < 3; ++k) Put(out, origin[k]);
  Put(out, std::uint64_t(vertices_.size()));
  Put(out, std::uint64_t(faces_.size()));
  Put(out, std::uint64_t(atlas_.texel_count()));
  Put(out, skirt_begin_), Put(out, skirt_end_);
  Put(out, ModelFingerprint(vertices_, faces_, skirt_begin_, skirt_end_));
  PutVector(out, vertices_);
  PutVector(out, faces_);
  PutVector(out, atlas_.resolutions());
  Put(out, std::uint32_t(frames_.size()));
  for (const FrameObservation& f : frames_) {
    Put(out, f.frame_id), Put(out, f.gain), Put(out, f.offset), Put(out, std::uint8_t(f.normalised));
    Put(out, f.texels_seen), Put(out, f.fit_candidates), Put(out, f.fit_texels), Put(out, f.fit_rms), Put(out, f.seconds);
    Put(out, f.view_azimuth_deg);
  }
  PutVector(out, count_);
  PutVector(out, bins_);
  WriteFileAtomic(path, out);
}

TextureModel TextureModel::Load(const std::filesystem::path& path) {
  const std::vector<char> bytes = ReadFileBytes(path);
  Reader in{bytes, 0, path};
  const std::uint32_t version = ReadMagicAndVersion(in);
  TextureModel m;
  const auto texel_size = in.Get<double>("header");
  if (!(texel_size > 0 && texel_size < 1e4)) throw FileError(path.string(), "texture model: bad texel size");
  const auto crs_len = in.Get<std::uint32_t>("header");
  in.Need(crs_len, "CRS");
  m.crs.assign(bytes.data() + in.pos, crs_len);
  in.pos += crs_len;
  for (int k = 0; k < 3; ++k) m.origin[k] = in.Get<double>("header");
  const auto nv = in.Get<std::uint64_t>("header"), nf = in.Get<std::uint64_t>("header"), nt = in.Get<std::uint64_t>("header");
  if (version >= 2) {
    m.skirt_begin_ = in.Get<std::uint32_t>("header"), m.skirt_end_ = in.Get<std::uint32_t>("header");
    if (m.skirt_begin_ > m.skirt_end_ || m.skirt_end_ > nv) throw FileError(path.string(), "texture model: the ground skirt's vertex range lies outside the vertices");
  }
  const auto fingerprint = in.Get<std::uint64_t>("header");
  in.GetVector(m.vertices_, nv, "vertices");
  in.GetVector(m.faces_, nf, "faces");
  for (const auto& f : m.faces_)
    for (std::uint32_t i : f)
      if (i >= nv) throw FileError(path.string(), "texture model: a face indexes a missing vertex");
  if (ModelFingerprint(m.vertices_, m.faces_, m.skirt_begin_, m.skirt_end_) != fingerprint)
    throw FileError(path.string(), "texture model: mesh checksum mismatch (corrupt)");
  m.FlagSkirtFaces();
  std::vector<std::uint8_t> res;
  in.GetVector(res, nf, "texel resolutions");
  try {
    m.atlas_ = TexelAtlas::FromResolutions(std::move(res), texel_size);
  } catch (const Error& e) {
    throw FileError(path.string(), e.what());
  }
  if (m.atlas_.texel_count() != nt) throw FileError(path.string(), "texture model: texel count disagrees with the resolutions");
  m.frames_ = ReadFrameRecords(in, version);
  in.GetVector(m.count_, nt, "counts");
  in.GetVector(m.bins_, nt * kTextureBins, "histograms");
  if (in.pos != bytes.size()) throw FileError(path.string(), "texture model: trailing bytes after the histograms");
  return m;
}

}  // namespace wami
