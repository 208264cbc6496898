// Names of the scene model's enums, as the contract spells them.
#include "render/scene/scene.h"

namespace clshade {

const char* shading_mode_name(ShadingMode m) {
  switch (m) {
    case ShadingMode::phong: return "phong";
    case ShadingMode::blinn_phong: return "blinn_phong";
    case ShadingMode::gouraud: return "gouraud";
    case ShadingMode::flat: return "flat";
  }
  return "?";
}

const char* light_type_name(LightType t) {
  switch (t) {
    case LightType::point: return "point";
    case LightType::directional: return "directional";
    case LightType::spot: return "spot";
    case LightType::area: return "area";
  }
  return "?";
}

const char* projection_kind_name(ProjectionKind k) {
  switch (k) {
    case ProjectionKind::perspective: return "perspective";
    case ProjectionKind::frustum: return "frustum";
    case ProjectionKind::orthographic: return "orthographic";
    case ProjectionKind::angles: return "angles";
    case ProjectionKind::intrinsics: return "intrinsics";
  }
  return "?";
}

}  // namespace clshade
