#include "wami/scene/dataset.h"

namespace wami {

const CameraRecord* Dataset::FindCamera(int id) const {
  for (const auto& c : cameras)
    if (c.id == id) return &c;
  return nullptr;
}

}  // namespace wami
