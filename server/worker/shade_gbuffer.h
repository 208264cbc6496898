// Relighting a stored G-buffer (POST /v1/shade): the request reuses the scene contract's camera,
// lights, materials, ambient, shading and outputs, and shades every covered G-buffer sample with
// the reference's per-sample shading (clshade::ref::shade_sample), albedo overriding kd.
#pragma once
#include <string>
#include <string_view>

#include <nlohmann/json.hpp>

#include "render/scene/frame_setup.h"
#include "render/limits.h"
#include "render/scene/scene.h"

namespace clshade::server {

// Strict JSON parse for request bodies handled outside parse_scene: depth limit and duplicate keys
// at any level throw RequestError naming the JSON pointer; syntax errors name the byte offset.
nlohmann::json parse_strict_json(std::string_view text, const Limits& limits);

struct ShadeRequest {
  std::string gbuffer_hex;    // 64 hex digits of "gbuffer": "sha256:<hex>"
  Scene scene;                // G-buffer size, camera, lights, materials, one object per object_materials entry
  bool all_default = false;   // no object_materials: every object id uses "default"
};

// The G-buffer id of a /v1/shade body (RequestError at /gbuffer if missing or malformed).
std::string shade_gbuffer_id(const nlohmann::json& body);
// Validates the body against the contract (via parse_scene) for a width x height G-buffer.
ShadeRequest parse_shade_request(const nlohmann::json& body, int width, int height, const Limits& limits);
// Shades `gbuffer` (channels P, N, id; albedo optional). Throws RequestError for object ids that
// object_materials does not cover, or for requested output channels the G-buffer lacks.
Frame shade_gbuffer(const Frame& gbuffer, const ShadeRequest& request);

}  // namespace clshade::server
