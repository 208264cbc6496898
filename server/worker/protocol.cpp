// to_json / from_json of every protocol struct. Readers go through Fields, which checks presence
// and JSON type before reading (no .value() defaults, no silent float->int conversions) and reports
// the first bad field as "/name: rule"; the only exception type used stays inside this file.
#include "server/worker/protocol.h"

#include "render/error.h"
#include "render/image/image_decode.h"

#include <cmath>
#include <limits>

namespace clshade::server::protocol {
namespace {

struct Malformed {
  std::string why;
};

[[noreturn]] void malformed(const std::string& path, const std::string& rule) { throw Malformed{path + ": " + rule}; }

// Checked access to the members of one JSON object at `path`.
class Fields {
 public:
  Fields(const json& j, std::string path) : j_(j), path_(std::move(path)) {
    if (!j_.is_object()) malformed(path_.empty() ? "/" : path_, "must be an object");
  }

  const json& at(const char* key) const {
    const auto it = j_.find(key);
    if (it == j_.end()) malformed(child(key), "missing");
    return *it;
  }
  std::string child(const char* key) const { return path_ + "/" + key; }

  std::string str(const char* key) const {
    const json& v = at(key);
    if (!v.is_string()) malformed(child(key), "must be a string");
    return v.get<std::string>();
  }
  bool boolean(const char* key) const {
    const json& v = at(key);
    if (!v.is_boolean()) malformed(child(key), "must be a boolean");
    return v.get<bool>();
  }
  std::uint64_t u64(const char* key) const {
    const json& v = at(key);
    if (v.is_number_unsigned()) return v.get<std::uint64_t>();
    if (v.is_number_integer() && v.get<std::int64_t>() >= 0) return static_cast<std::uint64_t>(v.get<std::int64_t>());
    malformed(child(key), "must be an unsigned integer");
  }
  std::int64_t i64(const char* key) const {
    const json& v = at(key);
    if (v.is_number_integer() && !v.is_number_unsigned()) return v.get<std::int64_t>();
    if (v.is_number_unsigned() && v.get<std::uint64_t>() <= std::uint64_t(std::numeric_limits<std::int64_t>::max()))
      return static_cast<std::int64_t>(v.get<std::uint64_t>());
    malformed(child(key), "must be an integer");
  }
  int int32(const char* key) const {
    const std::int64_t v = i64(key);
    if (v < std::numeric_limits<int>::min() || v > std::numeric_limits<int>::max())
      malformed(child(key), "must be a 32-bit integer");
    return static_cast<int>(v);
  }
  double real(const char* key) const {
    const json& v = at(key);
    if (!v.is_number()) malformed(child(key), "must be a number");
    const double x = v.get<double>();
    if (!std::isfinite(x)) malformed(child(key), "must be finite");
    return x;
  }
  const json& array(const char* key) const {
    const json& v = at(key);
    if (!v.is_array()) malformed(child(key), "must be an array");
    return v;
  }
  std::vector<std::uint64_t> u64s(const char* key) const {
    std::vector<std::uint64_t> out;
    const json& a = array(key);
    for (std::size_t i = 0; i < a.size(); ++i) {
      if (!a[i].is_number_unsigned() && !(a[i].is_number_integer() && a[i].get<std::int64_t>() >= 0))
        malformed(child(key) + "/" + std::to_string(i), "must be an unsigned integer");
      out.push_back(a[i].get<std::uint64_t>());
    }
    return out;
  }
  std::vector<std::string> strings(const char* key) const {
    std::vector<std::string> out;
    const json& a = array(key);
    for (std::size_t i = 0; i < a.size(); ++i) {
      if (!a[i].is_string()) malformed(child(key) + "/" + std::to_string(i), "must be a string");
      out.push_back(a[i].get<std::string>());
    }
    return out;
  }
  std::array<double, 3> vec3(const json& a, const std::string& path) const {
    if (!a.is_array() || a.size() != 3) malformed(path, "must be an array of 3 numbers");
    std::array<double, 3> out{};
    for (std::size_t i = 0; i < 3; ++i) {
      if (!a[i].is_number() || !std::isfinite(a[i].get<double>()))
        malformed(path + "/" + std::to_string(i), "must be a finite number");
      out[i] = a[i].get<double>();
    }
    return out;
  }

 private:
  const json& j_;
  std::string path_;
};

// Runs a reader; a Malformed becomes false + why. Nothing else is expected, but a reader must
// never let an exception out, so any other one is reported the same way.
template <class Fn>
bool guarded(std::string& why, Fn&& fn) {
  try {
    fn();
    return true;
  } catch (const Malformed& m) {
    why = m.why;
  } catch (const std::exception& e) {
    why = std::string("unreadable: ") + e.what();
  }
  return false;
}

const char* encoding_name(ImageEncoding e) { return e == ImageEncoding::png ? "png" : "exr"; }
ImageEncoding encoding_from(const Fields& f, const char* key) {
  const std::string s = f.str(key);
  if (s == "exr") return ImageEncoding::exr;
  if (s == "png") return ImageEncoding::png;
  malformed(f.child(key), "must be \"exr\" or \"png\"");
}

json channels_to_json(const std::vector<OutputChannel>& channels) {
  json a = json::array();
  for (OutputChannel c : channels) a.push_back(output_channel_name(c));
  return a;
}
std::vector<OutputChannel> channels_from(const Fields& f, const char* key) {
  std::vector<OutputChannel> out;
  const std::vector<std::string> names = f.strings(key);
  for (std::size_t i = 0; i < names.size(); ++i) {
    OutputChannel c;
    if (!output_channel_from_name(names[i], &c)) malformed(f.child(key) + "/" + std::to_string(i), "unknown channel");
    out.push_back(c);
  }
  return out;
}

Outputs read_outputs(const json& j, const std::string& path) {
  const Fields f(j, path);
  Outputs o;
  o.channels = channels_from(f, "channels");
  if (!pixel_type_from_name(f.str("pixel_type"), &o.pixel_type)) malformed(f.child("pixel_type"), "unknown pixel type");
  o.compression = f.str("compression");
  return o;
}

Limits read_limits(const json& j, const std::string& path) {
  const Fields f(j, path);
  Limits l;
  l.max_json_depth = f.int32("max_json_depth");
  l.max_json_bytes = f.u64("max_json_bytes");
  l.max_image_side = f.int32("max_image_side");
  l.max_pixels_per_request = f.u64("max_pixels_per_request");
  l.max_lights = f.int32("max_lights");
  l.max_objects = f.int32("max_objects");
  l.max_cameras = f.int32("max_cameras");
  l.max_materials = f.int32("max_materials");
  l.max_rigs = f.int32("max_rigs");
  l.max_mesh_bytes = f.u64("max_mesh_bytes");
  l.max_vertices = f.u64("max_vertices");
  l.max_triangles = f.u64("max_triangles");
  l.max_scene_triangles = f.u64("max_scene_triangles");
  l.max_texture_side = f.int32("max_texture_side");
  l.max_scene_texels = f.u64("max_scene_texels");
  l.max_texture_decoded_bytes = f.u64("max_texture_decoded_bytes");
  l.max_abs_coordinate = f.real("max_abs_coordinate");
  return l;
}

}  // namespace

const char* op_name(Op op) {
  switch (op) {
    case Op::init: return "init";
    case Op::mesh_import: return "mesh_import";
    case Op::scene_check: return "scene_check";
    case Op::render: return "render";
    case Op::assemble: return "assemble";
    case Op::gbuffer_import: return "gbuffer_import";
    case Op::shade: return "shade";
    case Op::preview: return "preview";
    case Op::drake_render: return "drake_render";
    case Op::texture_import: return "texture_import";
    case Op::job_frames: return "job_frames";
    case Op::scene_import: return "scene_import";
  }
  return "?";
}

bool op_from_name(std::string_view name, Op* out) {
  for (Op op : {Op::init, Op::mesh_import, Op::scene_check, Op::render, Op::assemble, Op::gbuffer_import, Op::shade,
                Op::preview, Op::drake_render, Op::texture_import, Op::job_frames, Op::scene_import})
    if (name == op_name(op)) {
      *out = op;
      return true;
    }
  return false;
}

const char* image_content_type(ImageEncoding e) { return e == ImageEncoding::png ? "image/png" : "image/x-exr"; }

// --- shared parts ----------------------------------------------------------------------------------

json limits_to_json(const Limits& l) {
  return {{"max_json_depth", l.max_json_depth},
          {"max_json_bytes", l.max_json_bytes},
          {"max_image_side", l.max_image_side},
          {"max_pixels_per_request", l.max_pixels_per_request},
          {"max_lights", l.max_lights},
          {"max_objects", l.max_objects},
          {"max_cameras", l.max_cameras},
          {"max_materials", l.max_materials},
          {"max_rigs", l.max_rigs},
          {"max_mesh_bytes", l.max_mesh_bytes},
          {"max_vertices", l.max_vertices},
          {"max_triangles", l.max_triangles},
          {"max_scene_triangles", l.max_scene_triangles},
          {"max_texture_side", l.max_texture_side},
          {"max_scene_texels", l.max_scene_texels},
          {"max_texture_decoded_bytes", l.max_texture_decoded_bytes},
          {"max_abs_coordinate", l.max_abs_coordinate}};
}
bool limits_from_json(const json& j, Limits& out, std::string& why) {
  return guarded(why, [&] { out = read_limits(j, ""); });
}

json outputs_to_json(const Outputs& o) {
  return {{"channels", channels_to_json(o.channels)},
          {"pixel_type", pixel_type_name(o.pixel_type)},
          {"compression", o.compression}};
}
bool outputs_from_json(const json& j, Outputs& out, std::string& why) {
  return guarded(why, [&] { out = read_outputs(j, ""); });
}

// --- error -------------------------------------------------------------------------------------------

json to_json(const ErrorReply& r) {
  return {{"status", r.status}, {"error", r.error}, {"message", r.message}, {"path", r.path}, {"restart", r.restart}};
}
bool from_json(const json& j, ErrorReply& out, std::string& why) {
  return guarded(why, [&] {
    const Fields f(j, "");
    ErrorReply r;
    r.status = f.int32("status");
    r.error = f.str("error");
    r.message = f.str("message");
    r.path = f.str("path");
    r.restart = f.boolean("restart");
    out = std::move(r);
  });
}

// --- init --------------------------------------------------------------------------------------------

json to_json(const InitRequest& r) {
  return {{"limits", limits_to_json(r.limits)},
          {"store", r.store},
          {"backend", r.backend},
          {"cl_device", r.cl_device},
          {"cl_binary_cache", r.cl_binary_cache},
          {"test_hooks", r.test_hooks},
          {"memory_limit_bytes", r.memory_limit_bytes},
          {"gbuffer_cache_bytes", r.gbuffer_cache_bytes},
          {"texture_cache_bytes", r.texture_cache_bytes},
          {"encode_threads", r.encode_threads},
          {"drake", {{"lights", r.drake.lights},
                     {"depth", r.drake.depth},
                     {"cache_entries", r.drake.cache_entries},
                     {"cache_bytes", r.drake.cache_bytes}}}};
}
bool from_json(const json& j, InitRequest& out, std::string& why) {
  return guarded(why, [&] {
    const Fields f(j, "");
    InitRequest r;
    r.limits = read_limits(f.at("limits"), "/limits");
    r.store = f.str("store");
    r.backend = f.str("backend");
    r.cl_device = f.str("cl_device");
    r.cl_binary_cache = f.str("cl_binary_cache");
    r.test_hooks = f.boolean("test_hooks");
    r.memory_limit_bytes = f.u64("memory_limit_bytes");
    r.gbuffer_cache_bytes = f.u64("gbuffer_cache_bytes");
    r.texture_cache_bytes = f.u64("texture_cache_bytes");
    r.encode_threads = int(f.i64("encode_threads"));
    if (r.encode_threads < 0 || r.encode_threads > 256) malformed("/encode_threads", "must be 0..256");
    const Fields d(f.at("drake"), "/drake");
    r.drake.lights = d.str("lights");
    r.drake.depth = d.str("depth");
    if (r.drake.depth != "tiff32" && r.drake.depth != "png16") malformed("/drake/depth", "must be tiff32 or png16");
    r.drake.cache_entries = d.u64("cache_entries");
    r.drake.cache_bytes = d.u64("cache_bytes");
    out = std::move(r);
  });
}

json to_json(const InitReply& r) { return {{"backend", r.backend}, {"device", r.device}, {"pid", r.pid}}; }
bool from_json(const json& j, InitReply& out, std::string& why) {
  return guarded(why, [&] {
    const Fields f(j, "");
    out = InitReply{f.str("backend"), f.str("device"), f.i64("pid")};
  });
}

// --- mesh_import -------------------------------------------------------------------------------------

json to_json(const MeshImportRequest& r) { return {{"format", r.format}, {"hook", r.hook}}; }
bool from_json(const json& j, MeshImportRequest& out, std::string& why) {
  return guarded(why, [&] {
    const Fields f(j, "");
    out = MeshImportRequest{f.str("format"), f.str("hook")};
  });
}

json to_json(const MeshImportReply& r) {
  return {{"format", r.format},
          {"vertices", r.vertices},
          {"triangles", r.triangles},
          {"materials", r.materials},
          {"textures", r.textures},
          {"bounds", {r.bounds_min, r.bounds_max}},
          {"warnings", r.warnings}};
}
bool from_json(const json& j, MeshImportReply& out, std::string& why) {
  return guarded(why, [&] {
    const Fields f(j, "");
    MeshImportReply r;
    r.format = f.str("format");
    r.vertices = f.u64("vertices");
    r.triangles = f.u64("triangles");
    r.materials = f.u64("materials");
    r.textures = f.u64("textures");
    r.warnings = f.strings("warnings");
    const json& b = f.array("bounds");
    if (b.size() != 2) malformed("/bounds", "must be [min, max]");
    r.bounds_min = f.vec3(b[0], "/bounds/0");
    r.bounds_max = f.vec3(b[1], "/bounds/1");
    out = r;
  });
}

// --- scene_check ---------------------------------------------------------------------------------------

json to_json(const SceneCheckRequest& r) { return {{"holders", r.holders}}; }
bool from_json(const json& j, SceneCheckRequest& out, std::string& why) {
  return guarded(why, [&] {
    const Fields f(j, "");
    SceneCheckRequest r;
    r.holders = f.strings("holders");
    out = std::move(r);
  });
}

json to_json(const SceneCheckReply& r) {
  return {{"frames", r.frames},       {"width", r.width},   {"height", r.height},
          {"batch", r.batch},         {"triangles", r.triangles}, {"lights", r.lights},
          {"pixels", r.pixels},       {"outputs", outputs_to_json(r.outputs)}, {"meshes", r.meshes},
          {"relight", r.relight},     {"gbuffers", r.gbuffers}, {"scenes", r.scenes}};
}
bool from_json(const json& j, SceneCheckReply& out, std::string& why) {
  return guarded(why, [&] {
    const Fields f(j, "");
    SceneCheckReply r;
    r.frames = f.u64("frames");
    r.width = f.int32("width");
    r.height = f.int32("height");
    r.batch = f.boolean("batch");
    r.triangles = f.u64("triangles");
    r.lights = f.u64("lights");
    r.pixels = f.u64("pixels");
    r.outputs = read_outputs(f.at("outputs"), "/outputs");
    r.meshes = f.strings("meshes");
    r.relight = f.boolean("relight");
    r.gbuffers = f.strings("gbuffers");
    r.scenes = f.strings("scenes");
    out = std::move(r);
  });
}

// --- render / shade ------------------------------------------------------------------------------------

json to_json(const RenderRequest& r) {
  return {{"accept", encoding_name(r.accept)}, {"cache_key", r.cache_key}, {"hook", r.hook},
          {"holders", r.holders}, {"format", r.format}, {"width", r.width}, {"height", r.height},
          {"camera", r.camera}};
}
bool from_json(const json& j, RenderRequest& out, std::string& why) {
  return guarded(why, [&] {
    const Fields f(j, "");
    RenderRequest r;
    r.accept = encoding_from(f, "accept");
    r.cache_key = f.str("cache_key");
    r.hook = f.str("hook");
    r.holders = f.strings("holders");
    r.format = f.str("format");
    if (r.format != "json" && r.format != "gltf" && r.format != "glb") malformed("/format", "must be json, gltf or glb");
    r.width = f.int32("width");
    r.height = f.int32("height");
    r.camera = f.i64("camera");
    out = std::move(r);
  });
}

json to_json(const RenderReply& r) {
  json timings = json::object();
  for (const auto& [phase, ms] : r.timings) timings[phase] = ms;
  return {{"timings", timings},        {"frames", r.frames},   {"triangles", r.triangles},
          {"pixels", r.pixels},        {"backend", r.backend}, {"device", r.device},
          {"encoding", encoding_name(r.encoding)}, {"gbuffer_cache", r.gbuffer_cache},
          {"scene_cache", r.scene_cache},
          {"texture_cache", {{"hits", r.texture_cache_hits}, {"misses", r.texture_cache_misses},
                             {"evictions", r.texture_cache_evictions}}},
          {"warnings", r.warnings},    {"worker_ms", r.worker_ms}};
}
bool from_json(const json& j, RenderReply& out, std::string& why) {
  return guarded(why, [&] {
    const Fields f(j, "");
    RenderReply r;
    const json& t = f.at("timings");
    if (!t.is_object()) malformed("/timings", "must be an object");
    for (const auto& [phase, ms] : t.items()) {
      if (!ms.is_number() || !std::isfinite(ms.get<double>())) malformed("/timings/" + phase, "must be a number");
      r.timings[phase] = ms.get<double>();
    }
    r.frames = f.u64("frames");
    r.triangles = f.u64("triangles");
    r.pixels = f.u64("pixels");
    r.backend = f.str("backend");
    r.device = f.str("device");
    r.encoding = encoding_from(f, "encoding");
    r.gbuffer_cache = f.str("gbuffer_cache");
    if (!r.gbuffer_cache.empty() && r.gbuffer_cache != "hit" && r.gbuffer_cache != "miss")
      malformed("/gbuffer_cache", "must be hit, miss or empty");
    r.scene_cache = f.str("scene_cache");
    if (!r.scene_cache.empty() && r.scene_cache != "hit" && r.scene_cache != "miss")
      malformed("/scene_cache", "must be hit, miss or empty");
    const Fields tc(f.at("texture_cache"), "/texture_cache");
    r.texture_cache_hits = tc.u64("hits");
    r.texture_cache_misses = tc.u64("misses");
    r.texture_cache_evictions = tc.u64("evictions");
    r.worker_ms = f.real("worker_ms");
    r.warnings = f.strings("warnings");
    out = std::move(r);
  });
}

json to_json(const ShadeRequest& r) {
  return {{"accept", encoding_name(r.accept)}, {"hook", r.hook}, {"holders", r.holders}};
}
bool from_json(const json& j, ShadeRequest& out, std::string& why) {
  return guarded(why, [&] {
    const Fields f(j, "");
    ShadeRequest r;
    r.accept = encoding_from(f, "accept");
    r.hook = f.str("hook");
    r.holders = f.strings("holders");
    out = std::move(r);
  });
}

// --- job_frames ------------------------------------------------------------------------------------

json to_json(const JobFramesRequest& r) {
  return {{"relight", r.relight}, {"frames", r.frames},       {"files", r.files}, {"tmp_dir", r.tmp_dir},
          {"cache_key", r.cache_key}, {"hook", r.hook}, {"holders", r.holders}};
}
bool from_json(const json& j, JobFramesRequest& out, std::string& why) {
  return guarded(why, [&] {
    const Fields f(j, "");
    JobFramesRequest r;
    r.relight = f.boolean("relight");
    r.frames = f.u64s("frames");
    r.files = f.strings("files");
    if (r.files.size() != r.frames.size()) malformed("/files", "must name one file per frame");
    for (std::size_t i = 1; i < r.frames.size(); ++i)
      if (r.frames[i] <= r.frames[i - 1]) malformed("/frames/" + std::to_string(i), "must be increasing");
    r.tmp_dir = f.str("tmp_dir");
    r.cache_key = f.str("cache_key");
    r.hook = f.str("hook");
    r.holders = f.strings("holders");
    out = std::move(r);
  });
}

// --- assemble / preview --------------------------------------------------------------------------------

json to_json(const AssembleRequest& r) { return {{"files", r.files}, {"outputs", outputs_to_json(r.outputs)}}; }
bool from_json(const json& j, AssembleRequest& out, std::string& why) {
  return guarded(why, [&] {
    const Fields f(j, "");
    AssembleRequest r;
    r.files = f.strings("files");
    r.outputs = read_outputs(f.at("outputs"), "/outputs");
    out = std::move(r);
  });
}
json to_json(const AssembleReply&) { return json::object(); }
bool from_json(const json& j, AssembleReply& out, std::string& why) {
  return guarded(why, [&] {
    const Fields f(j, "");
    out = AssembleReply{};
  });
}

json to_json(const PreviewRequest& r) { return {{"file", r.file}}; }
bool from_json(const json& j, PreviewRequest& out, std::string& why) {
  return guarded(why, [&] {
    const Fields f(j, "");
    out = PreviewRequest{f.str("file")};
  });
}
json to_json(const PreviewReply&) { return json::object(); }
bool from_json(const json& j, PreviewReply& out, std::string& why) {
  return guarded(why, [&] {
    const Fields f(j, "");
    out = PreviewReply{};
  });
}

// --- gbuffer_import --------------------------------------------------------------------------------------

json to_json(const GbufferImportRequest& r) { return {{"hook", r.hook}}; }
bool from_json(const json& j, GbufferImportRequest& out, std::string& why) {
  return guarded(why, [&] {
    const Fields f(j, "");
    out = GbufferImportRequest{f.str("hook")};
  });
}

json to_json(const GbufferImportReply& r) {
  return {{"width", r.width}, {"height", r.height}, {"channels", channels_to_json(r.channels)}};
}
bool from_json(const json& j, GbufferImportReply& out, std::string& why) {
  return guarded(why, [&] {
    const Fields f(j, "");
    GbufferImportReply r;
    r.width = f.int32("width");
    r.height = f.int32("height");
    r.channels = channels_from(f, "channels");
    out = std::move(r);
  });
}

// --- scene_import --------------------------------------------------------------------------------------

json to_json(const SceneImportRequest& r) { return {{"format", r.format}, {"hook", r.hook}}; }
bool from_json(const json& j, SceneImportRequest& out, std::string& why) {
  return guarded(why, [&] {
    const Fields f(j, "");
    SceneImportRequest r;
    r.format = f.str("format");
    if (r.format != "gltf" && r.format != "glb") malformed("/format", "must be gltf or glb");
    r.hook = f.str("hook");
    out = std::move(r);
  });
}

json to_json(const SceneImportReply& r) {
  return {{"format", r.format},   {"cameras", r.cameras},     {"lights", r.lights},
          {"objects", r.objects}, {"triangles", r.triangles}, {"warnings", r.warnings}};
}
bool from_json(const json& j, SceneImportReply& out, std::string& why) {
  return guarded(why, [&] {
    const Fields f(j, "");
    SceneImportReply r;
    r.format = f.str("format");
    r.cameras = f.u64("cameras");
    r.lights = f.u64("lights");
    r.objects = f.u64("objects");
    r.triangles = f.u64("triangles");
    r.warnings = f.strings("warnings");
    out = std::move(r);
  });
}

// --- texture_import ------------------------------------------------------------------------------------

json to_json(const TextureImportRequest& r) { return {{"hook", r.hook}}; }
bool from_json(const json& j, TextureImportRequest& out, std::string& why) {
  return guarded(why, [&] {
    const Fields f(j, "");
    out = TextureImportRequest{f.str("hook")};
  });
}

json to_json(const TextureImportReply& r) {
  return {{"format", r.format}, {"width", r.width}, {"height", r.height}, {"channels", r.channels}, {"bits", r.bits}};
}
bool from_json(const json& j, TextureImportReply& out, std::string& why) {
  return guarded(why, [&] {
    const Fields f(j, "");
    TextureImportReply r;
    r.format = f.str("format");
    r.width = f.int32("width");
    r.height = f.int32("height");
    r.channels = f.int32("channels");
    r.bits = f.int32("bits");
    out = std::move(r);
  });
}

// --- envelopes ---------------------------------------------------------------------------------------------

bool request_op(const WireMessage& m, Op* out) {
  const auto it = m.header.find("op");
  return it != m.header.end() && it->is_string() && op_from_name(it->get_ref<const std::string&>(), out);
}

WireMessage error_message(const ErrorReply& e) {
  WireMessage m;
  m.header = to_json(e);
  m.header["ok"] = false;
  return m;
}

std::optional<ErrorReply> library_error(const std::exception& e) {
  if (const auto* r = dynamic_cast<const RequestError*>(&e))
    return ErrorReply{400, "invalid_request", r->what(), r->path().empty() ? "/" : r->path()};
  if (dynamic_cast<const CostError*>(&e)) return ErrorReply{422, "over_limit", e.what(), ""};
  if (dynamic_cast<const MeshError*>(&e)) return ErrorReply{422, "invalid_mesh", e.what(), ""};
  if (const auto* i = dynamic_cast<const ImageError*>(&e))
    return ErrorReply{422, i->over_limit() ? "over_limit" : "invalid_texture", e.what(), ""};
  return std::nullopt;
}

ReplyKind reply_envelope(const WireMessage& m, std::string& why) {
  const auto it = m.header.find("ok");
  if (it == m.header.end() || !it->is_boolean()) {
    why = "/ok: missing or not a boolean";
    return ReplyKind::malformed;
  }
  return it->get<bool>() ? ReplyKind::ok : ReplyKind::refused;
}

json to_json(const DrakeRenderRequest& r) {
  const DrakeRequest& d = r.request;
  return {{"image_type", drake_image_type_name(d.image_type)},
          {"width", d.width},
          {"height", d.height},
          {"near", d.near},
          {"far", d.far},
          {"focal_x", d.focal_x},
          {"focal_y", d.focal_y},
          {"fov_x", d.fov_x},
          {"fov_y", d.fov_y},
          {"center_x", d.center_x},
          {"center_y", d.center_y},
          {"min_depth", d.min_depth},
          {"max_depth", d.max_depth},
          {"scene_sha256", d.scene_sha256},
          {"hook", r.hook}};
}
bool from_json(const json& j, DrakeRenderRequest& out, std::string& why) {
  return guarded(why, [&] {
    const Fields f(j, "");
    DrakeRenderRequest r;
    DrakeRequest& d = r.request;
    if (!drake_image_type_from_name(f.str("image_type"), &d.image_type))
      malformed("/image_type", "must be color, depth or label");
    d.width = f.int32("width");
    d.height = f.int32("height");
    d.near = f.real("near");
    d.far = f.real("far");
    d.focal_x = f.real("focal_x");
    d.focal_y = f.real("focal_y");
    d.fov_x = f.real("fov_x");
    d.fov_y = f.real("fov_y");
    d.center_x = f.real("center_x");
    d.center_y = f.real("center_y");
    d.min_depth = f.real("min_depth");
    d.max_depth = f.real("max_depth");
    d.scene_sha256 = f.str("scene_sha256");
    r.hook = f.str("hook");
    out = std::move(r);
  });
}

json to_json(const DrakeRenderReply& r) {
  json timings = json::object();
  for (const auto& [phase, ms] : r.timings) timings[phase] = ms;
  return {{"timings", timings},         {"cache_hit", r.cache_hit}, {"triangles", r.triangles},
          {"pixels", r.pixels},         {"backend", r.backend},     {"content_type", r.content_type}};
}
bool from_json(const json& j, DrakeRenderReply& out, std::string& why) {
  return guarded(why, [&] {
    const Fields f(j, "");
    DrakeRenderReply r;
    const json& t = f.at("timings");
    if (!t.is_object()) malformed("/timings", "must be an object");
    for (const auto& [phase, ms] : t.items()) {
      if (!ms.is_number() || !std::isfinite(ms.get<double>())) malformed("/timings/" + phase, "must be a number");
      r.timings[phase] = ms.get<double>();
    }
    r.cache_hit = f.boolean("cache_hit");
    r.triangles = f.u64("triangles");
    r.pixels = f.u64("pixels");
    r.backend = f.str("backend");
    r.content_type = f.str("content_type");
    if (r.content_type != "image/png" && r.content_type != "image/tiff")
      malformed("/content_type", "must be image/png or image/tiff");
    out = std::move(r);
  });
}

}  // namespace clshade::server::protocol
