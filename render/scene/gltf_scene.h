// glTF 2.0 files as scenes (docs/scene.md, "glTF scenes"): the node hierarchy, TRIANGLES primitives,
// materials, cameras and KHR_lights_punctual mapped onto the scene contract's model, every mapping
// rule written in docs/scene.md. The file itself is read by import_gltf_asset (render/mesh/).
#pragma once
#include <cstdint>
#include <span>
#include <string>
#include <vector>

#include "render/limits.h"
#include "render/mesh/gltf_asset.h"
#include "render/scene/scene.h"

namespace clshade {

struct GltfSceneOptions {
  int width = 640, height = 480;  // glTF carries no image size
  int camera = -1;                // index into the file's camera instances; -1: all of them
  bool require_camera = true;     // false: a scene without cameras is returned with none (the caller adds one)
};

struct GltfScene {
  Scene scene;
  std::vector<GltfAsset::CameraInstance> camera_instances;  // as the file placed them (camera -> world)
  bool file_has_lights = false;
  std::vector<std::string> warnings;  // what was skipped or approximated, one line each
};

// Maps an imported file onto a Scene (meshes shared, not copied). Throws RequestError (an option or
// a camera that cannot be used), MeshError (no triangles to draw), CostError (over a limit).
GltfScene gltf_to_scene(const GltfAsset& asset, const GltfSceneOptions& options, const Limits& limits);

// import_gltf_asset, then gltf_to_scene. `resources`: image files next to the glTF (the CLI's
// folder_resources); empty (a server): image URIs that are not data: URIs are refused.
GltfScene load_gltf_scene(std::span<const std::uint8_t> bytes, bool binary, const GltfSceneOptions& options,
                          const Limits& limits, const MeshResources& resources = {});

// The Phong material glTF's metallic-roughness material maps onto (docs/scene.md).
Material material_from_gltf(const GltfAsset::Material& m);
// A KHR_lights_punctual light placed by `world` (the node's transform).
Light light_from_gltf(const GltfAsset::Light& l, const glm::dmat4& world);

}  // namespace clshade
