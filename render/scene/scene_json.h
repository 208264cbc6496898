// Parses and validates a scene JSON request (the contract, docs/scene.md) into a Scene.
#pragma once
#include <functional>
#include <string_view>

#include "render/limits.h"
#include "render/scene/scene.h"

namespace clshade {

// Parses `text` strictly: unknown keys, duplicate keys, wrong types, out-of-range or non-finite
// numbers, and bad derived values (zero up vector, up parallel to the view direction, eye == target,
// near >= far, ...) all throw RequestError naming the JSON pointer and the rule.
// Inline meshes are parsed and validated here (limits apply); stored/part references are left
// for resolve_meshes.
Scene parse_scene(std::string_view text, const Limits& limits);

// Looks up each non-inline mesh reference. `lookup` returns nullptr for unknown keys, which throws
// RequestError at "/objects/<i>/mesh". Also enforces limits.max_scene_triangles.
using MeshLookup = std::function<std::shared_ptr<const Mesh>(const MeshRef&)>;
void resolve_meshes(Scene& scene, const MeshLookup& lookup, const Limits& limits);

}  // namespace clshade
