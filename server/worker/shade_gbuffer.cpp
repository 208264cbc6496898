// shade_gbuffer: G-buffer in, shaded frame out. The request is rewritten into a scene JSON with a
// one-triangle stand-in object per object index, so parse_scene applies every rule of the contract.
#include "server/worker/shade_gbuffer.h"

#include <set>
#include <vector>

#include "render/error.h"
#include "render/ref/reference.h"
#include "render/scene/scene_json.h"
#include "server/store/sha256.h"

namespace clshade::server {
namespace {

using json = nlohmann::json;

std::string pointer_token(const std::string& key) {
  std::string out;
  for (char c : key) {
    if (c == '~') out += "~0";
    else if (c == '/') out += "~1";
    else out += c;
  }
  return out;
}

// Tracks the JSON pointer of the value being parsed (nlohmann's parser callback sees events only).
struct PathTracker {
  struct Level {
    bool array;
    long index;
    std::string key;
    std::set<std::string> keys;
  };
  std::vector<Level> stack;

  std::string path() const {
    std::string p;
    for (const Level& l : stack) p += "/" + (l.array ? std::to_string(l.index) : pointer_token(l.key));
    return p;
  }
  void element_starts() {
    if (!stack.empty() && stack.back().array) ++stack.back().index;
  }
};

}  // namespace

json parse_strict_json(std::string_view text, const Limits& limits) {
  PathTracker t;
  const int max_depth = limits.max_json_depth;
  json::parser_callback_t cb = [&](int depth, json::parse_event_t event, json& parsed) -> bool {
    switch (event) {
      case json::parse_event_t::object_start:
      case json::parse_event_t::array_start:
        t.element_starts();
        if (depth >= max_depth)
          throw RequestError(t.path(), "nesting deeper than " + std::to_string(max_depth) + " levels");
        t.stack.push_back({event == json::parse_event_t::array_start, -1, {}, {}});
        break;
      case json::parse_event_t::object_end:
      case json::parse_event_t::array_end:
        if (!t.stack.empty()) t.stack.pop_back();
        break;
      case json::parse_event_t::key: {
        PathTracker::Level& l = t.stack.back();
        l.key = parsed.get<std::string>();
        if (!l.keys.insert(l.key).second) throw RequestError(t.path(), "duplicate key");
        break;
      }
      case json::parse_event_t::value:
        t.element_starts();
        break;
    }
    return true;
  };
  try {
    return json::parse(text.begin(), text.end(), cb);
  } catch (const json::parse_error& e) {
    throw RequestError("", "malformed JSON at byte " + std::to_string(e.byte));
  }
}

std::string shade_gbuffer_id(const json& body) {
  if (!body.is_object()) throw RequestError("", "must be an object");
  const auto it = body.find("gbuffer");
  if (it == body.end()) throw RequestError("/gbuffer", "required (the id of an uploaded G-buffer)");
  if (!it->is_string()) throw RequestError("/gbuffer", "must be a string \"sha256:<hex>\"");
  const std::string id = it->get<std::string>();
  if (id.rfind("sha256:", 0) != 0 || !is_sha256_hex(std::string_view(id).substr(7)))
    throw RequestError("/gbuffer", "must be \"sha256:\" followed by 64 lower-case hex digits");
  return id.substr(7);
}

ShadeRequest parse_shade_request(const json& body, int width, int height, const Limits& limits) {
  ShadeRequest req;
  req.gbuffer_hex = shade_gbuffer_id(body);
  static const std::set<std::string> kKeys{"gbuffer", "camera", "lights", "materials", "object_materials",
                                           "ambient", "shading", "outputs", "background"};
  for (const auto& [key, value] : body.items())
    if (!kKeys.count(key)) throw RequestError("/" + pointer_token(key), "unknown key");
  if (!body.contains("camera")) throw RequestError("/camera", "required");

  json scene = json::object();
  scene["width"] = width;
  scene["height"] = height;
  for (const char* k : {"camera", "lights", "materials", "ambient", "shading", "outputs", "background"})
    if (body.contains(k)) scene[k] = body[k];
  if (!body.contains("outputs")) scene["outputs"] = {{"channels", {"rgba"}}};
  if (body.value("shading", std::string()) == "gouraud")
    throw RequestError("/shading", "gouraud interpolates vertex colours, which a G-buffer does not have: use "
                                   "phong, blinn_phong or flat");

  const json stand_in = {{"positions", {0, 0, 0, 1, 0, 0, 0, 1, 0}}, {"indices", {0, 1, 2}}};
  json objects = json::array();
  if (const auto it = body.find("object_materials"); it != body.end()) {
    if (!it->is_array() || it->empty())
      throw RequestError("/object_materials", "must be a non-empty array of material names");
    if (it->size() > static_cast<std::size_t>(limits.max_objects))
      throw RequestError("/object_materials", "more than " + std::to_string(limits.max_objects) + " entries");
    for (std::size_t i = 0; i < it->size(); ++i) {
      if (!(*it)[i].is_string())
        throw RequestError("/object_materials/" + std::to_string(i), "must be a material name");
      objects.push_back({{"mesh", stand_in}, {"material", (*it)[i]}});
    }
  } else {
    req.all_default = true;
    objects.push_back({{"mesh", stand_in}});
  }
  scene["objects"] = std::move(objects);

  try {
    req.scene = parse_scene(scene.dump(), limits);
  } catch (const RequestError& e) {
    const std::string& p = e.path();
    if (p.rfind("/objects/", 0) == 0) {  // /objects/<i>/material -> /object_materials/<i>
      const auto slash = p.find('/', 9);
      throw RequestError("/object_materials/" + p.substr(9, slash == std::string::npos ? p.npos : slash - 9),
                         e.rule());
    }
    throw;
  }
  return req;
}

Frame shade_gbuffer(const Frame& gb, const ShadeRequest& req) {
  const FrameSetup setup = prepare_frame(req.scene, 0);
  const Outputs& outputs = req.scene.outputs;
  for (std::size_t i = 0; i < outputs.channels.size(); ++i) {
    const OutputChannel c = outputs.channels[i];
    if ((c == OutputChannel::z && gb.z.empty()) || (c == OutputChannel::albedo && gb.albedo.empty()))
      throw RequestError("/outputs/channels/" + std::to_string(i), "the G-buffer has no such channel");
  }
  Frame out;
  init_frame(out, setup, outputs);
  const std::size_t np = gb.pixel_count();
  for (std::size_t i = 0; i < np; ++i) {
    const std::uint32_t id = gb.id[i];
    if (id == kEmptyId) continue;  // init_frame filled the background
    std::size_t object = 0;
    if (!req.all_default) {
      if (id >= setup.objects.size())
        throw RequestError("/object_materials", "the G-buffer has object id " + std::to_string(id) + " but only " +
                                                    std::to_string(setup.objects.size()) + " entries are given");
      object = id;
    }
    MaterialSetup m = setup.materials[setup.objects[object].material];
    if (!gb.albedo.empty())
      for (int c = 0; c < 3; ++c) m.kd[c] = gb.albedo[std::size_t(c) * np + i];
    const glm::vec3 n(gb.normal[i], gb.normal[np + i], gb.normal[2 * np + i]);
    const glm::vec3 p(gb.position[i], gb.position[np + i], gb.position[2 * np + i]);
    const glm::vec3 colour = ref::shade_sample(setup, m, n, p);
    if (!out.rgba.empty()) {
      out.rgba[i] = colour.r;
      out.rgba[np + i] = colour.g;
      out.rgba[2 * np + i] = colour.b;
      out.rgba[3 * np + i] = 1.0f;
    }
    if (!out.normal.empty())
      for (int c = 0; c < 3; ++c) out.normal[std::size_t(c) * np + i] = gb.normal[std::size_t(c) * np + i];
    if (!out.position.empty())
      for (int c = 0; c < 3; ++c) out.position[std::size_t(c) * np + i] = gb.position[std::size_t(c) * np + i];
    if (!out.albedo.empty())
      for (int c = 0; c < 3; ++c) out.albedo[std::size_t(c) * np + i] = gb.albedo[std::size_t(c) * np + i];
    if (!out.id.empty()) out.id[i] = id;
    if (!out.z.empty()) out.z[i] = gb.z[i];
  }
  out.world_to_camera = setup.world_to_camera;
  out.world_to_ndc = setup.world_to_ndc;
  out.attributes = gb.attributes;
  out.attributes["backend"] = "reference (relight)";
  out.attributes["device"] = "cpu (reference)";
  return out;
}

}  // namespace clshade::server
