// Drake's glTF render-server protocol: the form (read_drake_form), the request's worker-protocol
// form, the scene mapping and the image encodings (DrakeRenderer). docs/drake.md is the reference;
// the rules here and there must stay in step.
#include "server/drake/drake_protocol.h"

#include <array>
#include <charconv>
#include <chrono>
#include <cmath>
#include <set>

#include "render/error.h"
#include "render/image/preview.h"
#include "render/image/sensor_images.h"
#include "render/image/tiff.h"
#include "render/scene/gltf_scene.h"
#include "render/scene/projection.h"
#include "server/store/sha256.h"

namespace clshade::server {
namespace {

using Ms = std::chrono::duration<double, std::milli>;

[[noreturn]] void bad(const std::string& text) { throw DrakeError(400, text); }

const FormPart* field(const std::vector<FormPart>& parts, std::string_view name) {
  for (const FormPart& p : parts)
    if (p.name == name) return &p;
  return nullptr;
}

std::string printable(std::string_view s) {
  std::string out;
  for (char c : s.substr(0, 40)) out += (c >= 32 && c < 127) ? c : '?';
  return s.size() > 40 ? out + "..." : out;
}

// A decimal number as Drake writes it (std::to_string: "0.010000"); the whole value must parse.
double number(const std::vector<FormPart>& parts, const char* name) {
  const FormPart* p = field(parts, name);
  if (!p) bad(std::string("missing form field ") + name);
  double x = 0;
  const char* end = p->data.data() + p->data.size();
  const auto [ptr, ec] = std::from_chars(p->data.data(), end, x);
  if (ec != std::errc() || ptr != end || !std::isfinite(x))
    bad(std::string("form field ") + name + "='" + printable(p->data) + "' is not a finite decimal number");
  return x;
}

double positive(const std::vector<FormPart>& parts, const char* name) {
  const double x = number(parts, name);
  if (!(x > 0)) bad(std::string("form field ") + name + " must be > 0");
  return x;
}

int integer(const std::vector<FormPart>& parts, const char* name, int hi) {
  const FormPart* p = field(parts, name);
  if (!p) bad(std::string("missing form field ") + name);
  long long v = 0;
  const char* end = p->data.data() + p->data.size();
  const auto [ptr, ec] = std::from_chars(p->data.data(), end, v);
  if (ec != std::errc() || ptr != end || v < 1 || v > hi)
    bad(std::string("form field ") + name + "='" + printable(p->data) + "' must be an integer in [1, " +
        std::to_string(hi) + "]");
  return static_cast<int>(v);
}

// A linear colour in [0, 1] as the byte Drake's label encoding wrote it (r = label & 0xff, ...).
std::uint8_t label_byte(double c) { return static_cast<std::uint8_t>(std::lround(std::clamp(c, 0.0, 1.0) * 255.0)); }

std::uint64_t asset_bytes(const GltfAsset& a) {
  std::uint64_t b = 0;
  for (const auto& prims : a.meshes)
    for (const auto& p : prims)
      b += (p.mesh->positions.size() + p.mesh->normals.size() + p.mesh->colors.size() + p.mesh->uvs.size() +
            p.mesh->indices.size()) * 4;
  std::set<const Texture*> textures;  // shared by materials: counted once
  for (const auto& m : a.materials)
    if (m.base_color_map && textures.insert(m.base_color_map.get()).second) b += m.base_color_map->bytes();
  return b;
}

double srgb_to_linear(double s) { return s <= 0.04045 ? s / 12.92 : std::pow((s + 0.055) / 1.055, 2.4); }

}  // namespace

DrakeRequest read_drake_form(const std::vector<FormPart>& parts, const Limits& limits, std::string_view* scene) {
  static const std::set<std::string_view> kKnown{"scene",    "scene_sha256", "image_type", "width",    "height",
                                                 "near",     "far",          "focal_x",    "focal_y",  "fov_x",
                                                 "fov_y",    "center_x",     "center_y",   "min_depth", "max_depth",
                                                 "submit"};
  for (const FormPart& p : parts)
    if (!kKnown.count(p.name)) bad("unknown form field '" + printable(p.name) + "'");
  DrakeRequest r;
  const FormPart* type = field(parts, "image_type");
  if (!type) bad("missing form field image_type");
  if (!drake_image_type_from_name(std::string(type->data), &r.image_type))
    bad("image_type='" + printable(type->data) + "' is not one of color, depth, label");
  r.width = integer(parts, "width", limits.max_image_side);
  r.height = integer(parts, "height", limits.max_image_side);
  r.near = positive(parts, "near");
  r.far = number(parts, "far");
  if (!(r.far > r.near)) bad("form field far must be greater than near");
  r.focal_x = positive(parts, "focal_x");
  r.focal_y = positive(parts, "focal_y");
  r.fov_x = positive(parts, "fov_x");
  r.fov_y = positive(parts, "fov_y");
  if (!(r.fov_x < 3.14159265358979) || !(r.fov_y < 3.14159265358979)) bad("form fields fov_x, fov_y must be < pi");
  r.center_x = number(parts, "center_x");
  r.center_y = number(parts, "center_y");
  const bool depth = r.image_type == DrakeImageType::depth;
  if (depth) {
    r.min_depth = positive(parts, "min_depth");
    r.max_depth = positive(parts, "max_depth");
    if (!(r.max_depth > r.min_depth)) bad("form field max_depth must be greater than min_depth");
  } else if (field(parts, "min_depth") || field(parts, "max_depth")) {
    bad("min_depth and max_depth are only for image_type=depth");
  }
  const FormPart* sha = field(parts, "scene_sha256");
  if (!sha) bad("missing form field scene_sha256");
  if (!is_sha256_hex(sha->data)) bad("scene_sha256 must be 64 lowercase hex digits");
  r.scene_sha256 = std::string(sha->data);
  const FormPart* s = field(parts, "scene");
  if (!s) bad("missing form field scene (the glTF file)");
  if (s->data.empty()) bad("the scene part is empty");
  const std::string actual = sha256_hex(s->data);
  if (actual != r.scene_sha256)
    bad("scene_sha256 " + r.scene_sha256 + " does not match the uploaded scene (its SHA-256 is " + actual +
        "): the upload is incomplete or corrupt");
  // A GLB (by its Content-Type or magic) passes whatever else the part says; the scene cache tells
  // GLB from JSON by the magic alone (GltfAssetCache).
  const bool glb = s->content_type == "model/gltf-binary" || s->data.substr(0, 4) == "glTF";
  if (!glb && s->content_type != "model/gltf+json" && !s->content_type.empty() &&
      s->content_type != "application/octet-stream" && s->content_type != "application/json")
    bad("the scene part's Content-Type " + printable(s->content_type) +
        " is not model/gltf+json or model/gltf-binary");
  *scene = s->data;
  return r;
}

LightRig default_drake_rig() {
  LightRig rig = headlight_rig();  // RenderEngineVtk's camera light: along the view direction, intensity 1
  rig.background = glm::dvec4(srgb_to_linear(204 / 255.0), srgb_to_linear(229 / 255.0), 1.0, 1.0);
  return rig;
}

DrakeRenderer::DrakeRenderer(Renderer& renderer, DrakeOptions options, const Limits& limits)
    : renderer_(renderer),
      options_(std::move(options)),
      limits_(limits),
      scenes_(options_.cache_entries, options_.cache_bytes) {}

std::shared_ptr<const GltfAsset> GltfAssetCache::get(const std::string& hex, const std::function<std::string()>& read,
                                                     const Limits& limits, bool* hit) {
  if (const auto* cached = lru_.get(hex)) {
    *hit = true;
    return *cached;
  }
  *hit = false;
  return parse(hex, read(), limits);
}

std::shared_ptr<const GltfAsset> GltfAssetCache::get(const std::string& hex, std::string_view file,
                                                     const Limits& limits, bool* hit) {
  if (const auto* cached = lru_.get(hex)) {
    *hit = true;
    return *cached;
  }
  *hit = false;
  return parse(hex, file, limits);
}

std::shared_ptr<const GltfAsset> GltfAssetCache::parse(const std::string& hex, std::string_view file,
                                                       const Limits& limits) {
  const bool binary = file.substr(0, 4) == "glTF";  // GLB's magic (a GLB without it is no GLB)
  auto a = std::make_shared<const GltfAsset>(import_gltf_asset(
      std::span<const std::uint8_t>(reinterpret_cast<const std::uint8_t*>(file.data()), file.size()), binary, limits));
  lru_.put(hex, a, asset_bytes(*a));
  return a;
}

DrakeImage DrakeRenderer::render(const DrakeRequest& r, std::string_view scene_bytes) {
  const auto t0 = std::chrono::steady_clock::now();
  DrakeImage out;
  const auto a = scenes_.get(r.scene_sha256, scene_bytes, limits_, &out.cache_hit);
  GltfSceneOptions o;
  o.width = r.width;
  o.height = r.height;
  o.require_camera = false;
  GltfScene g = gltf_to_scene(*a, o, limits_);
  Scene& s = g.scene;

  // The camera: camera 0's node gives the pose (glTF axes), the form gives the intrinsics.
  const GltfAsset::CameraInstance* ci = nullptr;
  for (const auto& c : a->camera_instances)
    if (c.camera == 0) {
      ci = &c;
      break;
    }
  if (!ci) bad("the scene has no node with camera 0 (RenderEngineGltfClient always writes one)");
  glm::dmat4 pose = ci->world;
  for (int c = 0; c < 3; ++c) {
    const double len = glm::length(glm::dvec3(pose[c]));
    if (!(len > 0) || !std::isfinite(len)) bad("the camera node's transform is singular");
    pose[c] /= len;
  }
  Camera cam;
  cam.view = glm::inverse(pose);
  cam.eye = glm::dvec3(pose[3]);
  Projection& p = cam.projection;
  p.kind = ProjectionKind::intrinsics;
  p.fx = r.focal_x;
  p.fy = r.focal_y;
  p.cx = r.center_x;
  p.cy = r.center_y;
  p.image_width = r.width;
  p.image_height = r.height;
  p.near = r.near;
  p.far = r.far;
  const glm::dmat4 pv = intrinsics_projection(p.fx, p.fy, p.cx, p.cy, r.width, r.height, p.near, p.far) * cam.view;
  for (int c = 0; c < 4; ++c)
    for (int k = 0; k < 4; ++k)
      if (!(std::fabs(pv[c][k]) <= 3.4e38)) bad("the camera's intrinsics and pose overflow float");
  s.cameras = {cam};
  s.batch = false;
  s.outputs.pixel_type = PixelType::float32;
  s.outputs.compression = "none";
  std::vector<std::array<std::uint8_t, 3>> labels;
  switch (r.image_type) {
    case DrakeImageType::color:
      if (!g.file_has_lights) s.lights = rig_lights(options_.rig, cam.view);
      s.ambient = options_.rig.ambient;
      s.background = options_.rig.background;
      s.outputs.channels = {OutputChannel::rgba};
      break;
    case DrakeImageType::depth:
      s.lights.clear();
      s.outputs.channels = {OutputChannel::z};
      for (auto& [name, m] : s.materials) m.kd_texture.reset();  // nothing samples them: no upload
      break;
    case DrakeImageType::label:
      s.lights.clear();
      s.outputs.channels = {OutputChannel::id};
      for (auto& [name, m] : s.materials) m.kd_texture.reset();  // labels are flat colours (docs/drake.md)
      for (const Object& obj : s.objects) {
        std::array<std::uint8_t, 3> c{255, 255, 255};  // no material: "don't care"
        if (obj.material.rfind("gltf", 0) == 0) {
          const auto& m = a->materials.at(std::stoul(obj.material.substr(4)));
          c = {label_byte(m.base_color.r), label_byte(m.base_color.g), label_byte(m.base_color.b)};
        }
        labels.push_back(c);
      }
      break;
  }
  if (s.lights.size() > static_cast<std::size_t>(limits_.max_lights))
    throw CostError("the scene has " + std::to_string(s.lights.size()) + " lights, over the limit of " +
                    std::to_string(limits_.max_lights));
  const std::uint64_t pixels = std::uint64_t(r.width) * std::uint64_t(r.height);
  if (pixels > limits_.max_pixels_per_request)
    throw CostError("width*height = " + std::to_string(pixels) + " pixels, over the limit of " +
                    std::to_string(limits_.max_pixels_per_request));
  for (const Object& obj : s.objects) out.triangles += obj.mesh.mesh->triangle_count();
  const auto t1 = std::chrono::steady_clock::now();
  const std::vector<Frame> frames = renderer_.render(s, &out.times);
  const auto t2 = std::chrono::steady_clock::now();
  const Frame& f = frames.at(0);
  std::vector<std::uint8_t> bytes;
  switch (r.image_type) {
    case DrakeImageType::color:
      bytes = encode_png(color_image(f, options_.rig.exposure, options_.rig.srgb), options_.rig.srgb);
      out.content_type = "image/png";
      break;
    case DrakeImageType::depth:
      if (options_.depth == DrakeDepthFormat::tiff32) {
        const std::vector<float> d = depth_image_m(f, r.min_depth, r.max_depth);
        bytes = encode_tiff_float(f.width, f.height, d.data());
        out.content_type = "image/tiff";
      } else {
        bytes = encode_png_gray16(f.width, f.height, depth_image_mm(f, r.min_depth, r.max_depth));
        out.content_type = "image/png";
      }
      break;
    case DrakeImageType::label:
      bytes = encode_png(label_image(f, labels, {255, 255, 255}), false);
      out.content_type = "image/png";
      break;
  }
  out.bytes.assign(bytes.begin(), bytes.end());
  const auto t3 = std::chrono::steady_clock::now();
  out.times["parse"] = Ms(t1 - t0).count();
  out.times["encode"] = Ms(t3 - t2).count();
  return out;
}

}  // namespace clshade::server
