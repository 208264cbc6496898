// OpenEXR encode/decode of rendered frames, in memory (an Imf::OStream / Imf::IStream over a byte
// vector) so the service sends the bytes without temporary files. Channel names and types follow the
// contract's "Outputs"; matrices use OpenEXR's row-vector convention (see render/exr_io.h).
#include "render/image/exr.h"

#include "render/image/exr_zip.h"

#include <Iex.h>
#include <ImfChannelList.h>
#include <ImfCompression.h>
#include <ImfFrameBuffer.h>
#include <ImfHeader.h>
#include <ImfIO.h>
#include <ImfMatrixAttribute.h>
#include <ImfInputPart.h>
#include <ImfMultiPartInputFile.h>
#include <ImfMultiPartOutputFile.h>
#include <ImfOutputFile.h>
#include <ImfOutputPart.h>
#include <ImfPartType.h>
#include <ImfStandardAttributes.h>
#include <ImfStringAttribute.h>
#include <ImfThreading.h>
#include <Imath/half.h>
#include <openexr.h>

#include <fcntl.h>
#include <sys/stat.h>
#include <sys/uio.h>
#include <unistd.h>

#include <algorithm>
#include <array>
#include <cctype>
#include <cerrno>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <limits>
#include <atomic>
#include <chrono>
#include <mutex>
#include <set>
#include <unordered_map>
#include <stdexcept>
#include <thread>
#include <type_traits>

namespace clshade {
namespace {

constexpr const char* kAttrPrefix = "clshade/";

// ---- Channel layout --------------------------------------------------------------------------

enum class Group { rgba, z, normal, position, albedo, id, uv };

struct ChannelSpec {
  const char* name;
  Group group;
  int plane;  // plane index within the group's vector
};

// Every channel clshade writes, in the order of the contract.
constexpr ChannelSpec kChannels[] = {
    {"R", Group::rgba, 0},         {"G", Group::rgba, 1},         {"B", Group::rgba, 2},
    {"A", Group::rgba, 3},         {"Z", Group::z, 0},            {"N.X", Group::normal, 0},
    {"N.Y", Group::normal, 1},     {"N.Z", Group::normal, 2},     {"P.X", Group::position, 0},
    {"P.Y", Group::position, 1},   {"P.Z", Group::position, 2},   {"albedo.R", Group::albedo, 0},
    {"albedo.G", Group::albedo, 1}, {"albedo.B", Group::albedo, 2}, {"id", Group::id, 0},
    {"UV.U", Group::uv, 0},         {"UV.V", Group::uv, 1},
};

int group_planes(Group g) {
  switch (g) {
    case Group::rgba: return 4;
    case Group::z:
    case Group::id: return 1;
    case Group::uv: return 2;
    default: return 3;
  }
}

const char* group_name(Group g) {
  switch (g) {
    case Group::rgba: return "rgba";
    case Group::z: return "z";
    case Group::normal: return "n";
    case Group::position: return "p";
    case Group::albedo: return "albedo";
    case Group::id: return "id";
    case Group::uv: return "uv";
  }
  return "?";
}

OutputChannel group_output(Group g) {
  switch (g) {
    case Group::rgba: return OutputChannel::rgba;
    case Group::z: return OutputChannel::z;
    case Group::normal: return OutputChannel::n;
    case Group::position: return OutputChannel::p;
    case Group::albedo: return OutputChannel::albedo;
    case Group::id: return OutputChannel::id;
    case Group::uv: return OutputChannel::uv;
  }
  return OutputChannel::rgba;
}

std::vector<float>& float_planes(Frame& f, Group g) {
  switch (g) {
    case Group::rgba: return f.rgba;
    case Group::z: return f.z;
    case Group::normal: return f.normal;
    case Group::position: return f.position;
    case Group::uv: return f.uv;
    default: return f.albedo;
  }
}

const std::vector<float>& float_planes(const Frame& f, Group g) { return float_planes(const_cast<Frame&>(f), g); }

// The device-packed half planes of a colour group (rgba, albedo) when the frame holds its colour
// that way (the float planes absent: widen_halves moves them), or nullptr.
const std::vector<std::uint16_t>* packed_halves(const Frame& f, Group g) {
  const std::vector<std::uint16_t>* h =
      g == Group::rgba ? &f.rgba_half : g == Group::albedo ? &f.albedo_half : nullptr;
  return h && !h->empty() && float_planes(f, g).empty() ? h : nullptr;
}

std::size_t group_size(const Frame& f, Group g) {
  if (g == Group::id) return f.id.size();
  if (const auto* h = packed_halves(f, g)) return h->size();
  return float_planes(f, g).size();
}

// Pixel type of a channel in the file per the contract: colour and albedo follow pixel_type,
// Z, N, P and UV are always FLOAT, id always UINT.
Imf::PixelType file_type(Group g, PixelType pt) {
  if (g == Group::id) return Imf::UINT;
  if (g == Group::rgba || g == Group::albedo) return pt == PixelType::half ? Imf::HALF : Imf::FLOAT;
  return Imf::FLOAT;
}

const char* type_name(Imf::PixelType t) {
  switch (t) {
    case Imf::HALF: return "half";
    case Imf::FLOAT: return "float";
    case Imf::UINT: return "uint";
    default: return "unknown";
  }
}

// ---- Compression names -----------------------------------------------------------------------

struct CompressionName {
  const char* name;
  Imf::Compression value;
};
constexpr CompressionName kCompressions[] = {
    {"none", Imf::NO_COMPRESSION},      {"rle", Imf::RLE_COMPRESSION},   {"zips", Imf::ZIPS_COMPRESSION},
    {"zip", Imf::ZIP_COMPRESSION},      {"piz", Imf::PIZ_COMPRESSION},   {"pxr24", Imf::PXR24_COMPRESSION},
    {"b44", Imf::B44_COMPRESSION},      {"b44a", Imf::B44A_COMPRESSION}, {"dwaa", Imf::DWAA_COMPRESSION},
    {"dwab", Imf::DWAB_COMPRESSION},
};

Imf::Compression compression_from_name(const std::string& name) {
  std::string lower = name;
  std::transform(lower.begin(), lower.end(), lower.begin(), [](unsigned char ch) { return char(std::tolower(ch)); });
  for (const auto& c : kCompressions)
    if (lower == c.name) return c.value;
  std::string list;
  for (const auto& c : kCompressions) list += (list.empty() ? "" : ", ") + std::string(c.name);
  throw std::invalid_argument("EXR: unknown compression \"" + name + "\" (expected one of " + list + ")");
}

std::string compression_to_name(Imf::Compression value) {
  for (const auto& c : kCompressions)
    if (c.value == value) return c.name;
  return "unknown(" + std::to_string(int(value)) + ")";
}

// ---- Memory streams --------------------------------------------------------------------------

// Writes into a byte vector; OpenEXR seeks back to fill in the chunk offset table.
class VectorOStream : public Imf::OStream {
 public:
  explicit VectorOStream(std::vector<std::uint8_t>& out) : Imf::OStream("<memory>"), out_(out) {}
  void write(const char c[], int n) override {
    if (n < 0) throw Iex::ArgExc("negative write size");
    const std::size_t end = pos_ + std::size_t(n);
    if (end > out_.size()) out_.resize(end);
    std::memcpy(out_.data() + pos_, c, std::size_t(n));
    pos_ = end;
  }
  std::uint64_t tellp() override { return pos_; }
  void seekp(std::uint64_t pos) override { pos_ = std::size_t(pos); }

 private:
  std::vector<std::uint8_t>& out_;
  std::size_t pos_ = 0;
};

// Reads from a byte range; reading past the end throws Iex::InputExc like a truncated file.
class MemoryIStream : public Imf::IStream {
 public:
  MemoryIStream(const std::uint8_t* data, std::size_t size) : Imf::IStream("<memory>"), data_(data), size_(size) {}
  bool read(char c[], int n) override {
    if (n < 0 || pos_ > size_ || size_ - pos_ < std::size_t(n))
      throw Iex::InputExc("unexpected end of file (truncated EXR)");
    std::memcpy(c, data_ + pos_, std::size_t(n));
    pos_ += std::size_t(n);
    return pos_ < size_;
  }
  std::uint64_t tellg() override { return pos_; }
  void seekg(std::uint64_t pos) override { pos_ = pos > size_ ? size_ + 1 : std::size_t(pos); }
  void clear() override {}

 private:
  const std::uint8_t* data_;
  std::size_t size_;
  std::size_t pos_ = 0;
};

// ---- Encode ----------------------------------------------------------------------------------

// The math matrix m (column vectors, glm m[col][row]) as OpenEXR's row-vector matrix: x[i][j] = m[i][j].
Imath::M44f to_exr_matrix(const glm::mat4& m) {
  Imath::M44f x;
  for (int i = 0; i < 4; ++i)
    for (int j = 0; j < 4; ++j) x[i][j] = m[i][j];
  return x;
}

glm::mat4 from_exr_matrix(const Imath::M44f& x) {
  glm::mat4 m(1.0f);
  for (int i = 0; i < 4; ++i)
    for (int j = 0; j < 4; ++j) m[i][j] = x[i][j];
  return m;
}

void check_frame(const Frame& f, std::size_t index, const Outputs& outputs) {
  const std::string where = "EXR: frame " + std::to_string(index) + ": ";
  if (f.width <= 0 || f.height <= 0)
    throw std::invalid_argument(where + "size " + std::to_string(f.width) + "x" + std::to_string(f.height) +
                                " is not positive");
  for (Group g : {Group::rgba, Group::z, Group::normal, Group::position, Group::albedo, Group::id, Group::uv}) {
    if (!outputs.has(group_output(g))) continue;
    if (packed_halves(f, g) && outputs.pixel_type != PixelType::half)
      throw std::invalid_argument(where + "channel \"" + group_name(g) + "\" is packed as half but pixel_type is float");
    const std::size_t want = f.pixel_count() * std::size_t(group_planes(g));
    if (group_size(f, g) != want)
      throw std::invalid_argument(where + "channel \"" + group_name(g) + "\" has " +
                                  std::to_string(group_size(f, g)) + " values, expected " + std::to_string(want));
  }
}

// One part's header and frame buffer; owns the half copies of the half channels that the frame has
// as floats (planes the device packed are used in place).
struct PartData {
  Imf::Header header;
  Imf::FrameBuffer buffer;
  std::vector<Imath::half> halves;
};

// `with_buffer` false: the header only (the ZIP path packs its chunks from the frame itself).
void build_part(PartData& part, const Frame& f, const Outputs& outputs, Imf::Compression compression,
                bool with_buffer) {
  const std::size_t n = f.pixel_count();
  part.header = Imf::Header(f.width, f.height);
  part.header.compression() = compression;
  Imf::addWorldToCamera(part.header, to_exr_matrix(f.world_to_camera));
  Imf::addWorldToNDC(part.header, to_exr_matrix(f.world_to_ndc));
  for (const auto& [key, value] : f.attributes) part.header.insert(kAttrPrefix + key, Imf::StringAttribute(value));
  // What the channels mean (written after Frame::attributes so these always win).
  part.header.insert("clshade/depth", Imf::StringAttribute("eye_z (positive distance along -z of the eye)"));
  part.header.insert("clshade/normal", Imf::StringAttribute("world"));
  part.header.insert("clshade/position", Imf::StringAttribute("world"));
  if (outputs.has(OutputChannel::uv))
    part.header.insert("clshade/uv", Imf::StringAttribute("mesh texture coordinates before the material's transform "
                                                          "(v down: row 0 of the image at v = 0); 0 where empty"));
  part.header.insert("clshade/matrices",
                     Imf::StringAttribute("row-vector (p' = p * M); camera looks down -z; worldToNDC maps to "
                                          "OpenGL clip space, divide by w for NDC"));

  if (!with_buffer) {
    for (const auto& c : kChannels)
      if (outputs.has(group_output(c.group)))
        part.header.channels().insert(c.name, Imf::Channel(file_type(c.group, outputs.pixel_type)));
    return;
  }
  std::size_t half_planes = 0;
  for (const auto& c : kChannels)
    if (outputs.has(group_output(c.group)) && file_type(c.group, outputs.pixel_type) == Imf::HALF &&
        !packed_halves(f, c.group))
      ++half_planes;
  part.halves.resize(half_planes * n);

  std::size_t next_half = 0;
  for (const auto& c : kChannels) {
    if (!outputs.has(group_output(c.group))) continue;
    const Imf::PixelType t = file_type(c.group, outputs.pixel_type);
    part.header.channels().insert(c.name, Imf::Channel(t));
    const std::size_t offset = std::size_t(c.plane) * n;
    char* base = nullptr;
    std::size_t stride = 0;
    if (t == Imf::UINT) {
      base = reinterpret_cast<char*>(const_cast<std::uint32_t*>(f.id.data() + offset));
      stride = sizeof(std::uint32_t);
    } else if (t == Imf::HALF && packed_halves(f, c.group)) {
      // Imath::half is its 16 bits: the device's binary16 planes go to the encoder as they are.
      base = reinterpret_cast<char*>(const_cast<std::uint16_t*>(packed_halves(f, c.group)->data() + offset));
      stride = sizeof(Imath::half);
    } else {
      const float* src = float_planes(f, c.group).data() + offset;
      if (t == Imf::FLOAT) {
        base = reinterpret_cast<char*>(const_cast<float*>(src));
        stride = sizeof(float);
      } else {
        Imath::half* dst = part.halves.data() + next_half * n;
        ++next_half;
        for (std::size_t i = 0; i < n; ++i) dst[i] = Imath::half(src[i]);  // round to nearest half
        base = reinterpret_cast<char*>(dst);
        stride = sizeof(Imath::half);
      }
    }
    part.buffer.insert(c.name, Imf::Slice(t, base, stride, stride * std::size_t(f.width)));
  }
}

static_assert(sizeof(Imath::half) == sizeof(std::uint16_t), "packed half planes are passed to OpenEXR as they are");

// ---- Decode ----------------------------------------------------------------------------------

std::runtime_error read_error(const std::string& where, const std::string& problem) {
  return std::runtime_error("EXR: " + where + (where.empty() ? "" : ": ") + problem);
}

const ChannelSpec* find_spec(const std::string& name) {
  for (const auto& c : kChannels)
    if (name == c.name) return &c;
  return nullptr;
}

bool allowed_untrusted_compression(Imf::Compression c) {
  return c == Imf::NO_COMPRESSION || c == Imf::RLE_COMPRESSION || c == Imf::ZIPS_COMPRESSION ||
         c == Imf::ZIP_COMPRESSION;
}

constexpr int kMaxUntrustedTile = 4096;  // tile width/height cap for untrusted files

// Serializes opening files: Header::setMaxImageSize / setMaxTileSize are process-wide settings that
// OpenEXR consults while it parses headers.
std::mutex& open_mutex() {
  static std::mutex m;
  return m;
}

std::unique_ptr<Imf::MultiPartInputFile> open_input(MemoryIStream& stream, const ExrReadPolicy& policy) {
  std::lock_guard<std::mutex> lock(open_mutex());
  Imf::Header::setMaxImageSize(policy.max_width, policy.max_height);
  Imf::Header::setMaxTileSize(policy.untrusted ? std::min(policy.max_width, kMaxUntrustedTile) : policy.max_width,
                              policy.untrusted ? std::min(policy.max_height, kMaxUntrustedTile) : policy.max_height);
  struct Reset {  // back to "unlimited" so that writers (and other OpenEXR users) are not affected
    ~Reset() {
      Imf::Header::setMaxImageSize(0, 0);
      Imf::Header::setMaxTileSize(0, 0);
    }
  } reset;
  return std::make_unique<Imf::MultiPartInputFile>(stream, Imf::globalThreadCount());
}

std::string part_where(int index, const Imf::Header& h) {
  std::string w = "part " + std::to_string(index);
  if (h.hasName()) w += " (\"" + h.name() + "\")";
  return w;
}

// Checks one part's header against the policy; returns its pixel count.
std::uint64_t check_part_header(const Imf::Header& h, int index, const ExrReadPolicy& policy) {
  const std::string where = part_where(index, h);
  if (h.hasType() && Imf::isDeepData(h.type())) throw read_error(where, "deep images are not supported");
  const Imath::Box2i dw = h.dataWindow();
  const std::int64_t w = std::int64_t(dw.max.x) - dw.min.x + 1, hh = std::int64_t(dw.max.y) - dw.min.y + 1;
  if (w <= 0 || hh <= 0) throw read_error(where, "empty data window");
  if (w > policy.max_width || hh > policy.max_height)
    throw read_error(where, "data window " + std::to_string(w) + "x" + std::to_string(hh) + " exceeds the limit " +
                                std::to_string(policy.max_width) + "x" + std::to_string(policy.max_height));
  if (h.hasTileDescription()) {
    const Imf::TileDescription& td = h.tileDescription();
    const unsigned cap = unsigned(policy.untrusted ? kMaxUntrustedTile : std::max(policy.max_width, policy.max_height));
    if (td.xSize == 0 || td.ySize == 0 || td.xSize > cap || td.ySize > cap)
      throw read_error(where, "tile size " + std::to_string(td.xSize) + "x" + std::to_string(td.ySize) +
                                  " is outside 1.." + std::to_string(cap));
  }
  if (policy.untrusted) {
    if (!allowed_untrusted_compression(h.compression()))
      throw read_error(where, "compression \"" + compression_to_name(h.compression()) +
                                  "\" is not accepted (only none, rle, zips, zip)");
  }
  for (auto it = h.channels().begin(); it != h.channels().end(); ++it) {
    const std::string name = it.name();
    const Imf::Channel& ch = it.channel();
    if (ch.xSampling != 1 || ch.ySampling != 1)
      throw read_error(where, "channel \"" + name + "\" is subsampled (not supported)");
    if (ch.type != Imf::HALF && ch.type != Imf::FLOAT && ch.type != Imf::UINT)
      throw read_error(where, "channel \"" + name + "\" has an unknown pixel type");
    if (!policy.untrusted) continue;
    const ChannelSpec* spec = find_spec(name);
    if (!spec) throw read_error(where, "unexpected channel \"" + name + "\"");
    const bool ok = spec->group == Group::id ? ch.type == Imf::UINT
                    : (spec->group == Group::rgba || spec->group == Group::albedo) ? ch.type != Imf::UINT
                                                                                   : ch.type == Imf::FLOAT;
    if (!ok)
      throw read_error(where, "channel \"" + name + "\" has type " + type_name(ch.type) + ", expected " +
                                  (spec->group == Group::id ? "uint"
                                   : (spec->group == Group::rgba || spec->group == Group::albedo) ? "half or float"
                                                                                                  : "float"));
  }
  return std::uint64_t(w) * std::uint64_t(hh);
}

// Default value of a channel the file lacks (in a group it partly has).
double fill_value(Group g, int plane) {
  if (g == Group::rgba && plane == 3) return 1.0;  // opaque when A is absent
  if (g == Group::z) return std::numeric_limits<double>::infinity();
  if (g == Group::id) return double(kEmptyId);
  return 0.0;
}

void check_finite(const Frame& f, const std::string& where, const ExrReadPolicy& policy) {
  for (Group g : {Group::rgba, Group::z, Group::normal, Group::position, Group::albedo, Group::uv}) {
    const std::vector<float>& v = float_planes(f, g);
    for (std::size_t i = 0; i < v.size(); ++i) {
      const float x = v[i];
      if (std::isfinite(x)) continue;
      if (g == Group::z && policy.allow_infinite_depth && x > 0 && std::isinf(x)) continue;
      const std::size_t pixel = i % f.pixel_count();
      throw read_error(where, std::string(std::isnan(x) ? "NaN" : "infinite") + " value in channel group \"" +
                                  group_name(g) + "\" at pixel (" + std::to_string(pixel % std::size_t(f.width)) +
                                  ", " + std::to_string(pixel / std::size_t(f.width)) + ")");
    }
  }
}

Frame read_part(Imf::MultiPartInputFile& file, int index, const ExrReadPolicy& policy) {
  Imf::InputPart part(file, index);
  const Imf::Header& h = part.header();
  const std::string where = part_where(index, h);
  if (!part.isComplete()) throw read_error(where, "incomplete (truncated) pixel data");
  const Imath::Box2i dw = h.dataWindow();
  Frame f;
  f.width = dw.max.x - dw.min.x + 1;
  f.height = dw.max.y - dw.min.y + 1;
  const std::size_t n = f.pixel_count();

  bool present[7] = {};
  for (auto it = h.channels().begin(); it != h.channels().end(); ++it)
    if (const ChannelSpec* spec = find_spec(it.name())) present[int(spec->group)] = true;
  if (policy.untrusted) {
    for (const auto& c : kChannels)
      if (present[int(c.group)] && !h.channels().findChannel(c.name))
        throw read_error(where, "channel \"" + std::string(c.name) + "\" is missing from group \"" +
                                    group_name(c.group) + "\"");
  }
  Imf::FrameBuffer fb;
  for (const auto& c : kChannels) {
    if (!present[int(c.group)]) continue;
    const std::size_t planes = std::size_t(group_planes(c.group));
    const std::size_t offset = std::size_t(c.plane) * n;
    if (c.group == Group::id) {
      f.id.resize(n);
      fb.insert(c.name, Imf::Slice::Make(Imf::UINT, f.id.data() + offset, dw, sizeof(std::uint32_t), 0, 1, 1,
                                         fill_value(c.group, c.plane)));
    } else {
      std::vector<float>& v = float_planes(f, c.group);
      v.resize(planes * n);
      fb.insert(c.name, Imf::Slice::Make(Imf::FLOAT, v.data() + offset, dw, sizeof(float), 0, 1, 1,
                                         fill_value(c.group, c.plane)));
    }
  }
  if (fb.begin() != fb.end()) {  // a part without any clshade channel yields an empty frame of its size
    part.setFrameBuffer(fb);
    part.readPixels(dw.min.y, dw.max.y);
  }
  if (policy.untrusted) check_finite(f, where, policy);

  if (Imf::hasWorldToCamera(h)) f.world_to_camera = from_exr_matrix(Imf::worldToCamera(h));
  if (Imf::hasWorldToNDC(h)) f.world_to_ndc = from_exr_matrix(Imf::worldToNDC(h));
  const std::string prefix = kAttrPrefix;
  for (auto it = h.begin(); it != h.end(); ++it) {
    const std::string key = it.name();
    if (key.compare(0, prefix.size(), prefix) != 0) continue;
    if (const auto* s = dynamic_cast<const Imf::StringAttribute*>(&it.attribute()))
      f.attributes[key.substr(prefix.size())] = s->value();
  }
  return f;
}

std::uint32_t read_le32(const std::uint8_t* p) {  // EXR integers are little-endian
  return std::uint32_t(p[0]) | std::uint32_t(p[1]) << 8 | std::uint32_t(p[2]) << 16 | std::uint32_t(p[3]) << 24;
}

// Walks the header bytes before OpenEXR parses them (which allocates an attribute's declared size
// before reading it): every attribute must fit inside the file; untrusted files must be single-part,
// non-deep and use only plain attribute types (no previews, ID manifests or opaque types).
void prescan_headers(const std::vector<std::uint8_t>& bytes, const ExrReadPolicy& policy) {
  const std::uint32_t version = read_le32(&bytes[4]);
  const bool multipart = (version & 0x1000u) != 0, deep = (version & 0x800u) != 0;
  if ((version & 0xffu) != 2) throw read_error("", "unsupported file version " + std::to_string(version & 0xffu));
  if (policy.untrusted && multipart) throw read_error("", "multi-part file (only single-part accepted)");
  if (policy.untrusted && deep) throw read_error("", "deep images are not supported");
  static const std::set<std::string> plain_types = {
      "box2i", "box2f", "chlist", "chromaticities", "compression", "double", "envmap", "float", "int",
      "keycode", "lineOrder", "m33f", "m33d", "m44f", "m44d", "rational", "string", "stringvector",
      "tiledesc", "timecode", "v2i", "v2f", "v2d", "v3i", "v3f", "v3d"};
  std::size_t pos = 8;
  const std::size_t size = bytes.size();
  auto read_name = [&](const char* what) {
    std::string name;
    while (pos < size && bytes[pos] != 0) {
      if (name.size() >= 255) throw read_error("header byte " + std::to_string(pos), std::string(what) + " too long");
      name += char(bytes[pos++]);
    }
    if (pos >= size) throw read_error("", "truncated header");
    ++pos;  // the terminating 0
    return name;
  };
  for (int header = 0;; ++header) {
    if (header > policy.max_parts) throw read_error("", "more than " + std::to_string(policy.max_parts) + " parts");
    for (int attributes = 0;; ++attributes) {
      if (pos >= size) throw read_error("", "truncated header");
      if (bytes[pos] == 0) {
        ++pos;
        break;
      }
      if (attributes > 10000) throw read_error("", "too many header attributes");
      const std::size_t at = pos;
      const std::string name = read_name("attribute name");
      const std::string type = read_name("attribute type");
      if (size - pos < 4) throw read_error("", "truncated header");
      const std::int32_t length = std::int32_t(read_le32(&bytes[pos]));
      pos += 4;
      const std::string where = "header byte " + std::to_string(at) + ": attribute \"" + name + "\"";
      if (length < 0 || std::size_t(length) > size - pos)
        throw read_error(where, "size " + std::to_string(length) + " exceeds the file");
      if (policy.untrusted && !plain_types.count(type))
        throw read_error(where, "attribute type \"" + type + "\" is not accepted");
      pos += std::size_t(length);
    }
    if (!multipart) break;
    if (pos >= size) throw read_error("", "truncated header");
    if (bytes[pos] == 0) break;  // an empty header ends the list
  }
}

std::vector<Frame> decode_impl(const std::vector<std::uint8_t>& bytes, const ExrReadPolicy& policy) {
  if (bytes.size() < 8) throw read_error("", "not an OpenEXR file (only " + std::to_string(bytes.size()) + " bytes)");
  if (!(bytes[0] == 0x76 && bytes[1] == 0x2f && bytes[2] == 0x31 && bytes[3] == 0x01))
    throw read_error("", "not an OpenEXR file (bad magic number)");
  if (policy.max_width <= 0 || policy.max_height <= 0 || policy.max_parts <= 0)
    throw std::invalid_argument("EXR: read policy limits must be positive");
  prescan_headers(bytes, policy);
  MemoryIStream stream(bytes.data(), bytes.size());
  std::unique_ptr<Imf::MultiPartInputFile> file = open_input(stream, policy);
  const int parts = file->parts();
  if (parts < 1) throw read_error("", "no parts");
  if (policy.untrusted && parts != 1)
    throw read_error("", "multi-part file with " + std::to_string(parts) + " parts (only single-part accepted)");
  if (parts > policy.max_parts)
    throw read_error("", std::to_string(parts) + " parts exceed the limit " + std::to_string(policy.max_parts));
  std::uint64_t total = 0;
  for (int i = 0; i < parts; ++i) {
    total += check_part_header(file->header(i), i, policy);
    if (total > policy.max_total_pixels)
      throw read_error("", "total pixel count exceeds the limit " + std::to_string(policy.max_total_pixels));
  }
  std::vector<Frame> frames;
  for (int i = 0; i < parts; ++i) frames.push_back(read_part(*file, i, policy));
  return frames;
}

std::vector<std::uint8_t> read_file_bytes(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw std::runtime_error("EXR: cannot open " + path + ": " + std::strerror(errno));
  std::vector<std::uint8_t> bytes((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  if (in.bad()) throw std::runtime_error("EXR: cannot read " + path);
  return bytes;
}

// ---- ZIP / ZIPS through OpenEXRCore -----------------------------------------------------------

std::atomic<int> g_exr_threads{0};  // 0: not set, use the hardware's count
std::once_flag g_openexr_pool_once;

int resolved_threads(int threads) {
  if (threads > 0) return threads;
  const unsigned hw = std::thread::hardware_concurrency();
  return hw == 0 ? 1 : int(hw);
}

// OpenEXR's own pool gets the same count as clshade's chunks, also in a process that never calls
// set_exr_threads (OpenEXR's default is no threads at all).
void ensure_openexr_pool() {
  std::call_once(g_openexr_pool_once, [] {
    if (g_exr_threads.load() == 0) Imf::setGlobalThreadCount(resolved_threads(0));
  });
}

// The file grows in a byte vector, or goes straight to a file descriptor: OpenEXRCore writes at
// explicit offsets (the chunk offset table goes back in once a part's chunks are written).
// Bytes ExrBatchWriter::write_as_added put in the file ahead of OpenEXRCore: a chunk's leader (its
// bytes kept here) or its compressed data (the chunk's own buffer, by pointer).
struct EarlyWrite {
  const void* data = nullptr;        // the data's buffer; nullptr for a leader
  std::uint64_t size = 0;
  std::array<std::uint8_t, 12> leader{};
  bool same(const void* buffer, std::uint64_t n) const {
    if (n != size) return false;
    return data ? buffer == data : std::memcmp(buffer, leader.data(), std::size_t(n)) == 0;
  }
};

struct CoreStream {
  std::vector<std::uint8_t>* bytes = nullptr;  // null (and text null): write to fd (or only count, when fd < 0)
  std::string* text = nullptr;  // or here: the same bytes as a service's reply payload (no copy into one)
  int fd = -1;
  std::string error;  // the last message OpenEXRCore reported, or the failed write's
  // fd: what is already at an offset (write_as_added) is not written again when OpenEXRCore hands
  // over the same bytes for it.
  const std::unordered_map<std::uint64_t, EarlyWrite>* early = nullptr;
  std::uint64_t end = 0;          // one past the last byte written (or skipped as already there)
  std::vector<std::uint64_t> offsets;  // fd < 0 and no bytes: the offset of every write, in order
  // fd: small writes that follow each other (a header's attributes, an offset table) gathered into
  // one pwrite; flush_pending writes them.
  std::vector<std::uint8_t> pending;
  std::uint64_t pending_at = 0;
  std::uint64_t written = 0;  // fd: bytes written (not skipped)
};

// Writes all of [buffer, buffer + size) at `offset`; returns "" or what went wrong.
std::string pwrite_all(int fd, const void* buffer, std::uint64_t size, std::uint64_t offset) {
  const auto* p = static_cast<const char*>(buffer);
  for (std::uint64_t done = 0; done < size;) {
    const ssize_t n = ::pwrite(fd, p + done, std::size_t(size - done), off_t(offset + done));
    if (n < 0 && errno == EINTR) continue;
    if (n <= 0) return std::string("write: ") + (n < 0 ? std::strerror(errno) : "no progress");
    done += std::uint64_t(n);
  }
  return "";
}

// One chunk's leader and data, `io[0]` then `io[1]`, at `offset`; returns "" or what went wrong.
std::string pwritev_all(int fd, iovec (&io)[2], std::uint64_t offset) {
  iovec* v = io;
  int count = 2;
  while (count > 0) {
    const ssize_t n = ::pwritev(fd, v, count, off_t(offset));
    if (n < 0 && errno == EINTR) continue;
    if (n <= 0) return std::string("write: ") + (n < 0 ? std::strerror(errno) : "no progress");
    offset += std::uint64_t(n);
    for (std::size_t done = std::size_t(n); count > 0 && done > 0;) {
      if (done >= v->iov_len) {
        done -= v->iov_len;
        ++v;
        --count;
      } else {
        v->iov_base = static_cast<char*>(v->iov_base) + done;
        v->iov_len -= done;
        done = 0;
      }
    }
    while (count > 0 && v->iov_len == 0) {
      ++v;
      --count;
    }
  }
  return "";
}

// Writes the gathered small writes of `stream` (fd mode); false with stream.error set on failure.
bool flush_pending(CoreStream& stream) {
  if (stream.pending.empty()) return true;
  const std::string problem = pwrite_all(stream.fd, stream.pending.data(), stream.pending.size(), stream.pending_at);
  stream.pending.clear();
  if (problem.empty()) return true;
  stream.error = problem;
  return false;
}

// buffer[0, size) at `offset` of `out` (a byte vector or string). OpenEXRCore writes in order but for
// the offset tables, which go back in at the end: a write at the end is appended (one copy, where
// resize would zero the bytes first), one inside is copied over, a gap is zeroed.
template <class Bytes>
void put_bytes(Bytes& out, const void* buffer, std::uint64_t size, std::uint64_t offset) {
  const auto* p = static_cast<const typename Bytes::value_type*>(buffer);
  if (offset > out.size()) out.resize(std::size_t(offset));
  const std::size_t inside = std::min(std::size_t(size), out.size() - std::size_t(offset));
  if (inside > 0) std::memcpy(out.data() + offset, p, inside);
  out.insert(out.end(), p + inside, p + size);
}

std::int64_t core_write(exr_const_context_t, void* user, const void* buffer, std::uint64_t size, std::uint64_t offset,
                        exr_stream_error_func_ptr_t) {
  auto& stream = *static_cast<CoreStream*>(user);
  stream.end = std::max(stream.end, offset + size);
  if (stream.text) {
    put_bytes(*stream.text, buffer, size, offset);
    return std::int64_t(size);
  }
  if (!stream.bytes && stream.fd < 0) {  // a dry run: where would it go
    stream.offsets.push_back(offset);
    return std::int64_t(size);
  }
  if (!stream.bytes) {
    if (stream.early) {
      const auto it = stream.early->find(offset);
      if (it != stream.early->end() && it->second.same(buffer, size)) return std::int64_t(size);
    }
    constexpr std::uint64_t kGather = 64 * 1024;
    const auto* p = static_cast<const std::uint8_t*>(buffer);
    if (!stream.pending.empty() && offset == stream.pending_at + stream.pending.size() &&
        stream.pending.size() + size <= kGather) {
      stream.pending.insert(stream.pending.end(), p, p + size);
      stream.written += size;
      return std::int64_t(size);
    }
    stream.written += size;
    if (!flush_pending(stream)) return -1;
    if (size < kGather) {
      stream.pending_at = offset;
      stream.pending.assign(p, p + size);
      return std::int64_t(size);
    }
    const std::string problem = pwrite_all(stream.fd, buffer, size, offset);
    if (!problem.empty()) {
      stream.error = problem;
      return -1;
    }
    return std::int64_t(size);
  }
  put_bytes(*stream.bytes, buffer, size, offset);
  return std::int64_t(size);
}

void core_error(exr_const_context_t ctxt, exr_result_t, const char* message) {
  void* user = nullptr;
  if (exr_get_user_data(ctxt, &user) == EXR_ERR_SUCCESS && user)
    static_cast<CoreStream*>(user)->error = message ? message : "";
}

struct CoreContext {
  exr_context_t ctxt = nullptr;
  CoreStream* stream = nullptr;
  ~CoreContext() {
    if (ctxt) exr_finish(&ctxt);
  }
  void check(exr_result_t rv, const std::string& what) const {
    if (rv == EXR_ERR_SUCCESS) return;
    const std::string detail = stream->error.empty() ? exr_get_default_error_message(rv) : stream->error;
    throw std::runtime_error("EXR: encoding failed: " + what + ": " + detail);
  }
  // Opens a write context whose bytes go to `out` (core_write) and whose errors land in it (core_error).
  void start_write(CoreStream& out) {
    exr_context_initializer_t init = EXR_DEFAULT_CONTEXT_INITIALIZER;
    init.user_data = &out;
    init.write_fn = &core_write;
    init.error_handler_fn = &core_error;
    stream = &out;
    check(exr_start_write(&ctxt, "<memory>", EXR_WRITE_FILE_DIRECTLY, &init), "start");
  }
};

exr_attr_box2i_t core_box(const Imath::Box2i& b) {
  exr_attr_box2i_t r;
  r.min.x = b.min.x;
  r.min.y = b.min.y;
  r.max.x = b.max.x;
  r.max.y = b.max.y;
  return r;
}

exr_pixel_type_t core_pixel_type(Imf::PixelType t) {
  return t == Imf::HALF ? EXR_PIXEL_HALF : t == Imf::FLOAT ? EXR_PIXEL_FLOAT : EXR_PIXEL_UINT;
}

// Declares one part from the header build_part made (the one description of a part's header both
// writers use). Attributes other than the required ones must be strings or m44f: build_part makes
// no others, and a new type fails here loudly rather than going missing from the file.
void core_add_part(const CoreContext& core, const Imf::Header& h, bool named) {
  int index = -1;
  core.check(exr_add_part(core.ctxt, named ? h.name().c_str() : nullptr, EXR_STORAGE_SCANLINE, &index), "add part");
  const exr_attr_box2i_t display = core_box(h.displayWindow()), data = core_box(h.dataWindow());
  exr_attr_v2f_t centre;
  centre.x = h.screenWindowCenter().x;
  centre.y = h.screenWindowCenter().y;
  if (h.lineOrder() != Imf::INCREASING_Y) throw std::logic_error("EXR: the ZIP writer writes increasing y only");
  const exr_compression_t comp = h.compression() == Imf::ZIP_COMPRESSION ? EXR_COMPRESSION_ZIP : EXR_COMPRESSION_ZIPS;
  core.check(exr_initialize_required_attr(core.ctxt, index, &display, &data, h.pixelAspectRatio(), &centre,
                                          h.screenWindowWidth(), EXR_LINEORDER_INCREASING_Y, comp),
             "required attributes");
  for (auto it = h.channels().begin(); it != h.channels().end(); ++it) {
    const Imf::Channel& c = it.channel();
    const int rv = exr_add_channel(core.ctxt, index, it.name(), core_pixel_type(c.type),
                                   c.pLinear ? EXR_PERCEPTUALLY_LINEAR : EXR_PERCEPTUALLY_LOGARITHMIC, c.xSampling,
                                   c.ySampling);
    core.check(exr_result_t(rv), std::string("channel ") + it.name());
  }
  static const std::set<std::string> required = {"channels",         "compression",        "dataWindow",
                                                 "displayWindow",    "lineOrder",          "pixelAspectRatio",
                                                 "screenWindowCenter", "screenWindowWidth", "name", "type"};
  for (auto it = h.begin(); it != h.end(); ++it) {
    const std::string name = it.name();
    if (required.count(name)) continue;
    if (name.size() > 31) core.check(exr_set_longname_support(core.ctxt, 1), "long names");
    if (const auto* str = dynamic_cast<const Imf::StringAttribute*>(&it.attribute())) {
      core.check(exr_attr_set_string(core.ctxt, index, name.c_str(), str->value().c_str()), "attribute " + name);
    } else if (const auto* m = dynamic_cast<const Imf::M44fAttribute*>(&it.attribute())) {
      exr_attr_m44f_t v;
      for (int i = 0; i < 4; ++i)
        for (int j = 0; j < 4; ++j) v.m[4 * i + j] = m->value()[i][j];  // row by row, as the file stores an m44f
      core.check(exr_attr_set_m44f(core.ctxt, index, name.c_str(), &v), "attribute " + name);
    } else {
      throw std::logic_error(std::string("EXR: the ZIP writer has no translation for attribute type ") +
                             it.attribute().typeName());
    }
  }
}

// CLSHADE_EXR_DEFLATER (libdeflate, isal, halves, greedy or greedy_halves) overrides `automatic`, for measuring a whole
// service before and after in one run (bench/warm_render.py, bench/relight_bench); read once.
ExrEncodeOptions::Deflater deflater_from_env() {
  using D = ExrEncodeOptions::Deflater;
  static const D d = [] {
    const char* v = std::getenv("CLSHADE_EXR_DEFLATER");
    if (!v || !*v) return D::automatic;
    const std::string s = v;
    if (s == "libdeflate") return D::libdeflate;
    if (s == "isal") return D::isal;
    if (s == "halves") return D::halves;
    if (s == "greedy") return D::greedy;
    if (s == "greedy_halves") return D::greedy_halves;
    throw std::runtime_error("CLSHADE_EXR_DEFLATER: '" + s + "' is not libdeflate, isal, halves, greedy or greedy_halves");
  }();
  return d;
}

// Where each channel of a part comes from (in the order the header lists them, which is the file's).
exr_zip::PartSource zip_source(const Frame& f, const Imf::Header& h, const Outputs& outputs,
                               const ExrEncodeOptions& options) {
  exr_zip::PartSource src;
  src.width = f.width;
  src.height = f.height;
  // Float colour: ISA-L (docs/opencl.md: 3x faster, 3.7 % larger than OpenEXR's zlib on issue 9's
  // frame). Half colour's ZIP: our own coder on both halves of the split (Deflater::greedy, 4.0 %
  // larger, 0.8x the CPU of session 9's libdeflate + ISA-L pair at 4.9 %; ISA-L alone is 10.7 %).
  // Half colour's ZIPS stays on libdeflate 1 (4.1 %): its 1-line chunks come out 4.9 % larger by
  // greedy and 5.5 % by halves.
  using D = ExrEncodeOptions::Deflater;
  D d = options.deflater == D::automatic ? deflater_from_env() : options.deflater;
  if (d == D::automatic)
    d = outputs.pixel_type == PixelType::float32 ? D::isal : outputs.compression == "zip" ? D::greedy : D::libdeflate;
  if (exr_zip::isal_available() && d == D::isal) src.deflater = exr_zip::Deflater::isal;
  if (exr_zip::isal_available() && d == D::halves) src.deflater = exr_zip::Deflater::halves;
  if (d == D::greedy) src.deflater = exr_zip::Deflater::greedy;
  if (d == D::greedy_halves) src.deflater = exr_zip::Deflater::greedy_halves;
  for (auto it = h.channels().begin(); it != h.channels().end(); ++it) {
    const ChannelSpec* spec = nullptr;
    for (const auto& c : kChannels)
      if (std::strcmp(c.name, it.name()) == 0) spec = &c;
    if (!spec) throw std::logic_error(std::string("EXR: unknown channel ") + it.name());
    const std::size_t offset = std::size_t(spec->plane) * f.pixel_count();
    const Imf::PixelType t = file_type(spec->group, outputs.pixel_type);
    exr_zip::ChannelSource c;
    if (t == Imf::UINT) {
      c = {exr_zip::Sample::uint_bits, f.id.data() + offset};
    } else if (const auto* packed = packed_halves(f, spec->group)) {
      c = {exr_zip::Sample::half_bits, packed->data() + offset};
    } else {
      c = {t == Imf::HALF ? exr_zip::Sample::half_from_float : exr_zip::Sample::float_bits,
           float_planes(f, spec->group).data() + offset};
    }
    src.channels.push_back(c);
  }
  return src;
}

std::vector<exr_zip::PartSource> zip_sources(const std::vector<const Frame*>& frames, const Outputs& outputs,
                                             const std::vector<PartData>& parts, const ExrEncodeOptions& options) {
  std::vector<exr_zip::PartSource> sources;
  for (std::size_t i = 0; i < frames.size(); ++i)
    sources.push_back(zip_source(*frames[i], parts[i].header, outputs, options));
  return sources;
}

int zip_lines(Imf::Compression compression) {
  return compression == Imf::ZIP_COMPRESSION ? exr_zip::kZipLines : exr_zip::kZipsLines;
}

// The file from the parts' headers and their compressed chunks (chunks[p][c]), written by OpenEXRCore.
void write_zip_core(const std::vector<PartData>& parts, const std::vector<std::vector<std::vector<std::uint8_t>>>& chunks,
                    bool multipart, int lines, CoreStream& stream) {
  CoreContext core;
  core.start_write(stream);
  for (const auto& p : parts) core_add_part(core, p.header, multipart);
  core.check(exr_write_header(core.ctxt), "header");
  for (std::size_t p = 0; p < chunks.size(); ++p)
    for (std::size_t c = 0; c < chunks[p].size(); ++c)
      core.check(exr_write_scanline_chunk(core.ctxt, int(p), int(c) * lines, chunks[p][c].data(), chunks[p][c].size()),
                 "chunk " + std::to_string(c) + " of part " + std::to_string(p));
  exr_result_t rv = exr_finish(&core.ctxt);
  core.ctxt = nullptr;
  core.check(rv, "finish");
  if (!stream.bytes && stream.fd >= 0 && !flush_pending(stream)) throw std::runtime_error(stream.error);
}

// The file in memory, as a byte vector or (Bytes = std::string) a reply payload.
template <class Bytes>
Bytes write_zip_core(const std::vector<PartData>& parts, const std::vector<std::vector<std::vector<std::uint8_t>>>& chunks,
                     bool multipart, int lines) {
  Bytes bytes;
  std::size_t total = 0;
  for (const auto& part : chunks)
    for (const auto& c : part) total += c.size() + 12;
  bytes.reserve(total + 65536);
  CoreStream stream;
  if constexpr (std::is_same_v<Bytes, std::string>) stream.text = &bytes;
  else stream.bytes = &bytes;
  write_zip_core(parts, chunks, multipart, lines, stream);
  return bytes;
}

// Where write_zip_core would put the first chunk's leader (part 0, y 0) of a file of `parts`: the
// size of the headers and offset tables, from a dry run of OpenEXRCore over the same headers.
std::uint64_t first_chunk_offset(const std::vector<PartData>& parts, bool multipart) {
  CoreStream probe;  // neither bytes nor fd: only the offsets are kept
  CoreContext core;
  core.start_write(probe);
  for (const auto& p : parts) core_add_part(core, p.header, multipart);
  core.check(exr_write_header(core.ctxt), "header");
  const std::size_t before = probe.offsets.size();
  const std::uint8_t byte = 0;
  core.check(exr_write_scanline_chunk(core.ctxt, 0, 0, &byte, 1), "dry-run chunk");
  if (probe.offsets.size() == before) throw std::logic_error("EXR: OpenEXRCore wrote no chunk leader");
  return probe.offsets[before];
}

// What decides the size of a part's header as OpenEXRCore writes it: every attribute's name and
// type, and a string attribute's length (every other attribute build_part makes has a fixed size).
std::string header_shape(const Imf::Header& h) {
  std::string shape;
  for (auto it = h.begin(); it != h.end(); ++it) {
    shape += it.name();
    shape += '\0';
    shape += it.attribute().typeName();
    if (const auto* str = dynamic_cast<const Imf::StringAttribute*>(&it.attribute()))
      shape += ':' + std::to_string(str->value().size());
    shape += '\0';
  }
  return shape;
}

// Library errors other than runtime_error / bad_alloc become "EXR: encoding failed: ...".
template <class F>
auto rethrow_as_encode_error(F&& f) -> decltype(f()) {
  try {
    return f();
  } catch (const std::bad_alloc&) {
    throw;
  } catch (const std::runtime_error&) {
    throw;
  } catch (const std::exception& e) {
    throw std::runtime_error(std::string("EXR: encoding failed: ") + e.what());
  }
}

// What encode_exr and ExrBatchWriter refuse before looking at a frame.
Imf::Compression check_encode_request(std::size_t frames, const Outputs& outputs, bool multipart,
                                      const ExrEncodeOptions& options) {
  if (frames == 0) throw std::invalid_argument("EXR: no frames to encode");
  if (!multipart && frames != 1)
    throw std::invalid_argument("EXR: a single-part file holds one frame, got " + std::to_string(frames));
  if (outputs.channels.empty()) throw std::invalid_argument("EXR: no output channels requested");
  const Imf::Compression compression = compression_from_name(outputs.compression);
  if (frames > 9999) throw std::invalid_argument("EXR: at most 9999 frames per file");
  if (options.zip_level < 1 || options.zip_level > 12)
    throw std::invalid_argument("EXR: zip level " + std::to_string(options.zip_level) + " is outside 1..12");
  return compression;
}

void name_part(PartData& part, std::size_t index, bool multipart) {
  if (!multipart) return;
  char name[32];
  std::snprintf(name, sizeof name, "frame%04zu", index);
  part.header.setName(name);
  part.header.setType(Imf::SCANLINEIMAGE);
}

}  // namespace

const std::vector<std::string>& exr_compression_names() {
  static const std::vector<std::string> names = [] {
    std::vector<std::string> v;
    for (const auto& c : kCompressions) v.emplace_back(c.name);
    return v;
  }();
  return names;
}

std::vector<std::uint8_t> encode_exr(const std::vector<Frame>& frames, const Outputs& outputs, bool multipart,
                                     const ExrEncodeOptions& options) {
  const Imf::Compression compression = check_encode_request(frames.size(), outputs, multipart, options);
  for (std::size_t i = 0; i < frames.size(); ++i) {
    check_frame(frames[i], i, outputs);
    if (frames[i].width != frames[0].width || frames[i].height != frames[0].height)
      throw std::invalid_argument("EXR: frame " + std::to_string(i) + " differs in size from frame 0 (a multi-part "
                                  "file shares one display window)");
  }

  const bool zip = compression == Imf::ZIP_COMPRESSION || compression == Imf::ZIPS_COMPRESSION;
  const bool ours = zip && !options.openexr_zip;
  std::vector<PartData> parts(frames.size());
  for (std::size_t i = 0; i < frames.size(); ++i) {
    build_part(parts[i], frames[i], outputs, compression, !ours);
    name_part(parts[i], i, multipart);
  }
  if (ours) {
    return rethrow_as_encode_error([&] {
      std::vector<const Frame*> all;
      for (const Frame& f : frames) all.push_back(&f);
      const int lines = zip_lines(compression);
      // One call for every chunk of every part: a batch of small frames still fills every thread.
      const auto chunks = exr_zip::compress_parts(zip_sources(all, outputs, parts, options), lines, options.zip_level,
                                                  resolved_threads(g_exr_threads.load()), options.profile);
      return write_zip_core<std::vector<std::uint8_t>>(parts, chunks, multipart, lines);
    });
  }
  ensure_openexr_pool();

  std::vector<std::uint8_t> bytes;
  try {
    VectorOStream stream(bytes);
    if (!multipart) {
      std::unique_ptr<Imf::OutputFile> file;
      {  // constructed while no reader has lowered the process-wide size limits (see open_input)
        std::lock_guard<std::mutex> lock(open_mutex());
        file = std::make_unique<Imf::OutputFile>(stream, parts[0].header, Imf::globalThreadCount());
      }
      file->setFrameBuffer(parts[0].buffer);
      file->writePixels(frames[0].height);
    } else {
      std::vector<Imf::Header> headers;
      for (const auto& p : parts) headers.push_back(p.header);
      std::unique_ptr<Imf::MultiPartOutputFile> file;
      {
        std::lock_guard<std::mutex> lock(open_mutex());
        file = std::make_unique<Imf::MultiPartOutputFile>(stream, headers.data(), int(headers.size()), false,
                                                          Imf::globalThreadCount());
      }
      for (std::size_t i = 0; i < parts.size(); ++i) {
        Imf::OutputPart part(*file, int(i));
        part.setFrameBuffer(parts[i].buffer);
        part.writePixels(frames[i].height);
      }
    }
  } catch (const std::exception& e) {
    throw std::runtime_error(std::string("EXR: encoding failed: ") + e.what());
  }
  return bytes;
}

struct ExrBatchWriter::Impl {
  Outputs outputs;
  bool multipart = false;
  ExrEncodeOptions options;
  Imf::Compression compression = Imf::ZIP_COMPRESSION;
  bool ours = false;                      // ZIP/ZIPS compressed here as frames come
  std::vector<PartData> parts;            // ours: each added frame's header
  std::vector<std::vector<std::vector<std::uint8_t>>> chunks;  // ours: chunks[part][chunk]
  std::vector<Frame> kept;                // not ours: the frames, for encode_exr at finish()
  std::vector<bool> added;
  int width = 0, height = 0;              // of the first frame added
  std::size_t first = 0;
  bool finished = false;
  // write_as_added: the file, and the chunks already in it (see write_ready).
  int fd = -1;
  std::string path;
  bool early = false;                  // frames' chunks still go to the file as they are added
  std::string shape;                   // header_shape of part 0, which every part's is predicted to have
  std::uint64_t cursor = 0;            // where the leader of part next_early's first chunk goes
  std::size_t next_early = 0;          // the next part whose chunks go to the file
  std::unordered_map<std::uint64_t, EarlyWrite> written;  // what is in the file, by offset
  double early_ms = 0;
  std::uint64_t finish_bytes = 0;  // what finish_to_file wrote

  ~Impl() {
    if (fd < 0) return;
    ::close(fd);  // the batch did not finish: no half-written file stays behind
    ::unlink(path.c_str());
  }
  void write_ready();
};

// Writes the chunks of every part whose predecessors are all in the file, at the offsets the file
// will have if each part's header is as large as part 0's with its own name (the frames of a batch
// carry the same attributes; frameNNNN names are all one length). A part whose header would differ
// stops this: finish_to_file then writes what is missing, at the offsets OpenEXRCore gives it.
void ExrBatchWriter::Impl::write_ready() {
  const auto t0 = std::chrono::steady_clock::now();
  while (early && next_early < added.size() && added[next_early]) {
    const std::size_t p = next_early;
    if (p == 0) {
      shape = header_shape(parts[0].header);
      std::vector<PartData> predicted(parts.size());
      for (std::size_t i = 0; i < parts.size(); ++i) {
        predicted[i].header = parts[0].header;
        name_part(predicted[i], i, multipart);
      }
      cursor = first_chunk_offset(predicted, multipart);
    } else if (header_shape(parts[p].header) != shape) {
      early = false;
      break;
    }
    const int lines = zip_lines(compression);
    for (std::size_t c = 0; c < chunks[p].size(); ++c) {
      const std::vector<std::uint8_t>& data = chunks[p][c];
      // The leader as OpenEXRCore writes it: part number (multi-part only), first y, packed size;
      // little-endian int32 each.
      EarlyWrite leader;
      std::uint8_t* l = leader.leader.data();
      auto put32 = [&](std::uint32_t v) {
        for (int b = 0; b < 4; ++b) l[leader.size++] = std::uint8_t((v >> (8 * b)) & 0xffu);
      };
      if (multipart) put32(std::uint32_t(p));
      put32(std::uint32_t(c) * std::uint32_t(lines));
      put32(std::uint32_t(data.size()));
      iovec parts_io[2] = {{leader.leader.data(), std::size_t(leader.size)},
                           {const_cast<std::uint8_t*>(data.data()), data.size()}};
      const std::string problem = pwritev_all(fd, parts_io, cursor);
      if (!problem.empty()) throw std::runtime_error("EXR: writing " + path + " failed: " + problem);
      written[cursor] = leader;
      EarlyWrite body;
      body.data = data.data();
      body.size = data.size();
      written[cursor + leader.size] = body;
      cursor += leader.size + data.size();
    }
    ++next_early;
  }
  early_ms += std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
}

ExrBatchWriter::ExrBatchWriter(const Outputs& outputs, bool multipart, std::size_t frame_count,
                               const ExrEncodeOptions& options)
    : impl_(std::make_unique<Impl>()) {
  Impl& m = *impl_;
  m.compression = check_encode_request(frame_count, outputs, multipart, options);
  m.outputs = outputs;
  m.multipart = multipart;
  m.options = options;
  m.ours = (m.compression == Imf::ZIP_COMPRESSION || m.compression == Imf::ZIPS_COMPRESSION) && !options.openexr_zip;
  m.added.assign(frame_count, false);
  if (m.ours) {
    m.parts.resize(frame_count);
    m.chunks.resize(frame_count);
  } else {
    m.kept.resize(frame_count);
  }
}

ExrBatchWriter::~ExrBatchWriter() = default;

bool ExrBatchWriter::keeps_frames() const { return !impl_->ours; }

Frame ExrBatchWriter::add(std::size_t index, Frame&& frame) {
  Impl& m = *impl_;
  if (m.finished) throw std::logic_error("EXR: ExrBatchWriter::add after finish");
  if (index >= m.added.size())
    throw std::invalid_argument("EXR: frame " + std::to_string(index) + " of a file of " +
                                std::to_string(m.added.size()));
  if (m.added[index]) throw std::invalid_argument("EXR: frame " + std::to_string(index) + " added twice");
  check_frame(frame, index, m.outputs);
  const bool first = std::find(m.added.begin(), m.added.end(), true) == m.added.end();
  if (first) {
    m.width = frame.width;
    m.height = frame.height;
    m.first = index;
  } else if (frame.width != m.width || frame.height != m.height) {
    throw std::invalid_argument("EXR: frame " + std::to_string(index) + " differs in size from frame " +
                                std::to_string(m.first) + " (a multi-part file shares one display window)");
  }
  if (!m.ours) {
    m.kept[index] = std::move(frame);
    m.added[index] = true;
    return Frame{};
  }
  rethrow_as_encode_error([&] {
    PartData& part = m.parts[index];
    build_part(part, frame, m.outputs, m.compression, false);
    name_part(part, index, m.multipart);
    auto chunks = exr_zip::compress_parts({zip_source(frame, part.header, m.outputs, m.options)}, zip_lines(m.compression),
                                          m.options.zip_level, resolved_threads(g_exr_threads.load()),
                                          m.options.profile);
    m.chunks[index] = std::move(chunks[0]);
    return 0;
  });
  m.added[index] = true;
  rethrow_as_encode_error([&] {
    m.write_ready();
    return 0;
  });
  return std::move(frame);
}

namespace {

// Opens `path` for writing without truncating it: a batch file is written over the old one in place
// and cut to its new size at the end (finish_to_file). Truncating an existing file to zero is what
// costs: the open frees its cached pages, and ext4 (auto_da_alloc) then starts writeback of every
// page written at close(), on the closing thread: 26-60 ms of an 80 MB turntable file, serial, when
// the same file was rendered before (1-5 ms for a new file; `clshade render` of turntable20k).
int open_to_overwrite(const std::string& path) {
  const int fd = ::open(path.c_str(), O_WRONLY | O_CREAT | O_CLOEXEC, 0666);
  if (fd < 0) throw std::runtime_error("EXR: cannot create " + path + ": " + std::strerror(errno));
  return fd;
}

bool regular_file(int fd) {
  struct stat st {};
  return ::fstat(fd, &st) == 0 && S_ISREG(st.st_mode);
}

}  // namespace

void ExrBatchWriter::write_as_added(const std::string& path) {
  Impl& m = *impl_;
  if (m.finished || std::find(m.added.begin(), m.added.end(), true) != m.added.end())
    throw std::logic_error("EXR: ExrBatchWriter::write_as_added after add or finish");
  if (!m.ours || m.added.size() < 2 || m.fd >= 0) return;  // nothing to overlap: finish_to_file does it all
  const int fd = open_to_overwrite(path);
  if (!regular_file(fd)) {  // a device or a pipe: written at the end, as before
    ::close(fd);
    return;
  }
  m.fd = fd;
  m.path = path;
  m.early = true;
}

double ExrBatchWriter::early_write_ms() const { return impl_->early_ms; }
std::size_t ExrBatchWriter::parts_written_early() const { return impl_->next_early; }
std::uint64_t ExrBatchWriter::bytes_written_by_finish() const { return impl_->finish_bytes; }

template <class Bytes>
Bytes ExrBatchWriter::finish_as() {
  Impl& m = *impl_;
  if (m.finished) throw std::logic_error("EXR: ExrBatchWriter::finish called twice");
  for (std::size_t i = 0; i < m.added.size(); ++i)
    if (!m.added[i]) throw std::invalid_argument("EXR: frame " + std::to_string(i) + " was never added");
  m.finished = true;
  if (!m.ours) {
    std::vector<std::uint8_t> bytes = encode_exr(m.kept, m.outputs, m.multipart, m.options);
    if constexpr (std::is_same_v<Bytes, std::string>) return std::string(bytes.begin(), bytes.end());
    else return bytes;
  }
  return rethrow_as_encode_error(
      [&] { return write_zip_core<Bytes>(m.parts, m.chunks, m.multipart, zip_lines(m.compression)); });
}

std::vector<std::uint8_t> ExrBatchWriter::finish() { return finish_as<std::vector<std::uint8_t>>(); }
std::string ExrBatchWriter::finish_text() { return finish_as<std::string>(); }

void ExrBatchWriter::finish_to_file(const std::string& path) {
  Impl& m = *impl_;
  if (!m.ours) {
    write_exr_bytes(path, finish());
    return;
  }
  if (m.finished) throw std::logic_error("EXR: ExrBatchWriter::finish called twice");
  for (std::size_t i = 0; i < m.added.size(); ++i)
    if (!m.added[i]) throw std::invalid_argument("EXR: frame " + std::to_string(i) + " was never added");
  if (m.fd >= 0 && path != m.path)
    throw std::logic_error("EXR: finish_to_file(" + path + ") after write_as_added(" + m.path + ")");
  m.finished = true;
  CoreStream stream;
  if (m.fd >= 0) {  // chunks already written where the headers put them are not written again
    stream.fd = m.fd;
    stream.early = &m.written;
  } else {
    stream.fd = open_to_overwrite(path);
  }
  const bool early = m.fd >= 0;
  const bool regular = early || regular_file(stream.fd);
  m.fd = -1;  // ours to close now; the Impl unlinks `path` only while it still holds it
  try {
    rethrow_as_encode_error([&] {
      write_zip_core(m.parts, m.chunks, m.multipart, zip_lines(m.compression), stream);
      return 0;
    });
    m.finish_bytes = stream.written;
    // The old file's bytes past the end (open_to_overwrite), or a part written early at offsets
    // that did not hold, may lie past the file's end. OpenEXRCore writes every byte before it.
    if (regular && ::ftruncate(stream.fd, off_t(stream.end)) != 0)
      throw std::runtime_error(std::string("truncate: ") + std::strerror(errno));
  } catch (const std::exception& e) {
    ::close(stream.fd);
    if (early) ::unlink(path.c_str());
    throw std::runtime_error("EXR: writing " + path + " failed: " + e.what());
  }
  if (::close(stream.fd) != 0) {
    if (early) ::unlink(path.c_str());
    throw std::runtime_error("EXR: writing " + path + " failed: " + std::strerror(errno));
  }
}

namespace {

// One of a job's frame files opened by OpenEXRCore for reading its header and raw chunks.
struct CoreInput {
  CoreStream stream;  // only its error is used (the default reader reads the file)
  CoreContext core;
  std::string path;
  explicit CoreInput(const std::string& file) : path(file) {
    core.stream = &stream;
    exr_context_initializer_t init = EXR_DEFAULT_CONTEXT_INITIALIZER;
    init.user_data = &stream;
    init.error_handler_fn = &core_error;
    check(exr_start_read(&core.ctxt, path.c_str(), &init), "open");
  }
  void check(exr_result_t rv, const std::string& what) const {
    if (rv == EXR_ERR_SUCCESS) return;
    const std::string detail = stream.error.empty() ? exr_get_default_error_message(rv) : stream.error;
    throw std::runtime_error("EXR: assembling " + path + ": " + what + ": " + detail);
  }
};

// What the assembler needs of a frame file, checked: one scanline part of `compression`.
struct InputFacts {
  exr_attr_box2i_t data{};
  int chunks = 0, lines = 0;
  bool long_names = false;
};
InputFacts check_input(const CoreInput& in, const std::string& compression) {
  int parts = 0;
  in.check(exr_get_count(in.core.ctxt, &parts), "part count");
  if (parts != 1) throw std::runtime_error("EXR: assembling " + in.path + ": " + std::to_string(parts) + " parts, not 1");
  exr_storage_t storage = EXR_STORAGE_LAST_TYPE;
  in.check(exr_get_storage(in.core.ctxt, 0, &storage), "storage");
  if (storage != EXR_STORAGE_SCANLINE) throw std::runtime_error("EXR: assembling " + in.path + ": not a scanline part");
  exr_compression_t comp = EXR_COMPRESSION_NONE;
  in.check(exr_get_compression(in.core.ctxt, 0, &comp), "compression");
  const std::string name = compression_to_name(Imf::Compression(int(comp)));
  if (name != compression)
    throw std::runtime_error("EXR: assembling " + in.path + ": compression " + name + ", the job's is " + compression);
  InputFacts f;
  in.check(exr_get_data_window(in.core.ctxt, 0, &f.data), "data window");
  std::int32_t n = 0, lines = 0;
  in.check(exr_get_chunk_count(in.core.ctxt, 0, &n), "chunk count");
  in.check(exr_get_scanlines_per_chunk(in.core.ctxt, 0, &lines), "lines per chunk");
  f.chunks = n;
  f.lines = lines;
  std::int32_t count = 0;
  in.check(exr_get_attribute_count(in.core.ctxt, 0, &count), "attribute count");
  for (std::int32_t i = 0; i < count; ++i) {
    const exr_attribute_t* a = nullptr;
    in.check(exr_get_attribute_by_index(in.core.ctxt, 0, EXR_ATTR_LIST_FILE_ORDER, i, &a), "attribute");
    if (a && a->name_length > 31) f.long_names = true;
  }
  return f;
}

}  // namespace

std::vector<std::uint8_t> assemble_exr_files(const std::vector<std::string>& files, const Outputs& outputs) {
  if (files.empty()) throw std::invalid_argument("EXR: no frames to assemble");
  if (files.size() > 9999) throw std::invalid_argument("EXR: at most 9999 frames per file");
  const std::string compression = compression_to_name(compression_from_name(outputs.compression));
  std::vector<std::uint8_t> bytes;
  CoreStream stream;
  stream.bytes = &bytes;
  CoreContext out;
  out.start_write(stream);
  // Pass 1: every part's header, copied from its file (one file open at a time).
  std::vector<InputFacts> facts;
  for (std::size_t i = 0; i < files.size(); ++i) {
    const CoreInput in(files[i]);
    facts.push_back(check_input(in, compression));
    const exr_attr_box2i_t& d = facts.back().data;
    const exr_attr_box2i_t& d0 = facts.front().data;
    if (d.min.x != d0.min.x || d.min.y != d0.min.y || d.max.x != d0.max.x || d.max.y != d0.max.y)
      throw std::runtime_error("EXR: assembling " + files[i] + ": its size differs from " + files[0] +
                               "'s (a multi-part file shares one display window)");
    char name[32];
    std::snprintf(name, sizeof name, "frame%04zu", i);
    int index = -1;
    out.check(exr_add_part(out.ctxt, name, EXR_STORAGE_SCANLINE, &index), "add part");
    if (facts.back().long_names) out.check(exr_set_longname_support(out.ctxt, 1), "long names");
    in.check(exr_copy_unset_attributes(out.ctxt, index, in.core.ctxt, 0), "copy header");
  }
  out.check(exr_write_header(out.ctxt), "header");
  // Pass 2: the chunks, as they are stored, part after part in increasing y.
  std::vector<std::uint8_t> chunk;
  for (std::size_t i = 0; i < files.size(); ++i) {
    const CoreInput in(files[i]);
    const InputFacts& f = facts[i];
    for (int c = 0; c < f.chunks; ++c) {
      const int y = f.data.min.y + c * f.lines;
      exr_chunk_info_t info{};
      in.check(exr_read_scanline_chunk_info(in.core.ctxt, 0, y, &info), "chunk " + std::to_string(c));
      chunk.resize(std::size_t(info.packed_size));
      in.check(exr_read_chunk(in.core.ctxt, 0, &info, chunk.data()), "chunk " + std::to_string(c));
      out.check(exr_write_scanline_chunk(out.ctxt, int(i), y, chunk.data(), info.packed_size),
                "chunk " + std::to_string(c) + " of part " + std::to_string(i));
    }
  }
  const exr_result_t rv = exr_finish(&out.ctxt);
  out.ctxt = nullptr;
  out.check(rv, "finish");
  return bytes;
}

void write_exr_file(const std::string& path, const std::vector<Frame>& frames, const Outputs& outputs,
                    bool multipart) {
  write_exr_bytes(path, encode_exr(frames, outputs, multipart));
}

void write_exr_bytes(const std::string& path, const std::vector<std::uint8_t>& bytes) {
  std::ofstream out(path, std::ios::binary | std::ios::trunc);
  if (!out) throw std::runtime_error("EXR: cannot create " + path + ": " + std::strerror(errno));
  out.write(reinterpret_cast<const char*>(bytes.data()), std::streamsize(bytes.size()));
  out.close();
  if (!out) throw std::runtime_error("EXR: writing " + path + " failed");
}

std::vector<Frame> decode_exr(const std::vector<std::uint8_t>& bytes, const ExrReadPolicy& policy) {
  try {
    return decode_impl(bytes, policy);
  } catch (const std::invalid_argument&) {
    throw;
  } catch (const std::runtime_error& e) {
    if (std::strncmp(e.what(), "EXR: ", 5) == 0) throw;
    throw read_error("", std::string("cannot read: ") + e.what());
  } catch (const std::bad_alloc&) {
    throw read_error("", "out of memory while reading");
  } catch (const std::exception& e) {  // Iex exceptions derive from std::exception
    throw read_error("", std::string("cannot read: ") + e.what());
  }
}

std::vector<Frame> read_exr_file(const std::string& path, const ExrReadPolicy& policy) {
  const std::vector<std::uint8_t> bytes = read_file_bytes(path);
  try {
    return decode_exr(bytes, policy);
  } catch (const std::runtime_error& e) {
    throw std::runtime_error(path + ": " + e.what());
  }
}

std::vector<ExrPartInfo> inspect_exr(const std::vector<std::uint8_t>& bytes) {
  try {
    ExrReadPolicy policy;
    if (bytes.size() < 8 || !(bytes[0] == 0x76 && bytes[1] == 0x2f && bytes[2] == 0x31 && bytes[3] == 0x01))
      throw read_error("", "not an OpenEXR file (bad magic number)");
    prescan_headers(bytes, policy);
    MemoryIStream stream(bytes.data(), bytes.size());
    std::unique_ptr<Imf::MultiPartInputFile> file = open_input(stream, policy);
    std::vector<ExrPartInfo> infos;
    for (int i = 0; i < file->parts(); ++i) {
      const Imf::Header& h = file->header(i);
      ExrPartInfo info;
      if (h.hasName()) info.name = h.name();
      const Imath::Box2i dw = h.dataWindow();
      const std::int64_t w = std::int64_t(dw.max.x) - dw.min.x + 1, hh = std::int64_t(dw.max.y) - dw.min.y + 1;
      info.width = int(std::clamp<std::int64_t>(w, 0, std::numeric_limits<int>::max()));
      info.height = int(std::clamp<std::int64_t>(hh, 0, std::numeric_limits<int>::max()));
      info.tiled = h.hasTileDescription();
      info.compression = compression_to_name(h.compression());
      for (auto it = h.channels().begin(); it != h.channels().end(); ++it)
        info.channels.push_back({it.name(), type_name(it.channel().type)});
      for (auto it = h.begin(); it != h.end(); ++it)
        if (const auto* s = dynamic_cast<const Imf::StringAttribute*>(&it.attribute()))
          info.string_attributes[it.name()] = s->value();
      info.has_world_to_camera = Imf::hasWorldToCamera(h);
      info.has_world_to_ndc = Imf::hasWorldToNDC(h);
      infos.push_back(std::move(info));
    }
    return infos;
  } catch (const std::runtime_error& e) {
    if (std::strncmp(e.what(), "EXR: ", 5) == 0) throw;
    throw read_error("", std::string("cannot read header: ") + e.what());
  } catch (const std::exception& e) {
    throw read_error("", std::string("cannot read header: ") + e.what());
  }
}

void set_exr_threads(int threads) {
  if (threads < 0) throw std::invalid_argument("EXR: thread count must be >= 0");
  std::call_once(g_openexr_pool_once, [] {});  // an explicit count wins over the first-use default
  g_exr_threads = threads;
  Imf::setGlobalThreadCount(resolved_threads(threads));
}

int exr_threads() { return resolved_threads(g_exr_threads.load()); }

}  // namespace clshade
