// A picture of a mesh for people: an orthographic oblique view (Embree ray casting), coloured by height
// (Turbo between the 2nd and 98th percentile) and shaded by a sun from the north-west.
#pragma once

#include <opencv2/core.hpp>

#include "wami/scene/point_cloud.h"

namespace wami {

// Seen from azimuth `azimuth_deg` (clockwise from north: 180 = from the south) at `elevation_deg` above
// the horizon; `width` pixels wide, the height following the mesh's extent. 8-bit BGR.
cv::Mat RenderMeshView(const TriangleMesh& mesh, double azimuth_deg, double elevation_deg, int width);

}  // namespace wami
