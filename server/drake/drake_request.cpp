// Names of Drake's image types (drake_request.h), shared by the form reader and the worker protocol.
#include "server/drake/drake_request.h"

namespace clshade::server {

const char* drake_image_type_name(DrakeImageType t) {
  switch (t) {
    case DrakeImageType::color: return "color";
    case DrakeImageType::depth: return "depth";
    case DrakeImageType::label: return "label";
  }
  return "?";
}

bool drake_image_type_from_name(const std::string& name, DrakeImageType* out) {
  for (DrakeImageType t : {DrakeImageType::color, DrakeImageType::depth, DrakeImageType::label})
    if (name == drake_image_type_name(t)) {
      *out = t;
      return true;
    }
  return false;
}

}  // namespace clshade::server
