// The fields of one Drake render request (docs/drake.md), as plain values: what the server reads
// from the form (read_drake_form) and sends to a worker (protocol::DrakeRenderRequest).
#pragma once
#include <string>

namespace clshade::server {

enum class DrakeImageType { color, depth, label };
const char* drake_image_type_name(DrakeImageType t);
bool drake_image_type_from_name(const std::string& name, DrakeImageType* out);

// focal_*, center_* are Drake's CameraInfo (pixels, OpenCV convention: the centre of the top-left
// pixel is (0, 0)); fov_* are accepted and checked but the focal lengths are what is used.
struct DrakeRequest {
  DrakeImageType image_type = DrakeImageType::color;
  int width = 0, height = 0;
  double near = 0, far = 0, focal_x = 0, focal_y = 0, fov_x = 0, fov_y = 0, center_x = 0, center_y = 0;
  double min_depth = 0, max_depth = 0;  // depth only
  std::string scene_sha256;             // 64 lowercase hex digits, checked against the scene's bytes
};

}  // namespace clshade::server
