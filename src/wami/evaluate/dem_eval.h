// A reconstructed DEM against the simulator's true DSM (evaluation only), after an optional
// georegistration: per true-DSM pixel the registered DEM's height minus the true height, overall and per
// surface class of the truth, as statistics and as an error map on the truth's grid.
#pragma once

#include <map>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>

#include "wami/evaluate/lidar_to_mesh.h"
#include "wami/geometry/rigid3.h"
#include "wami/scene/raster.h"

namespace wami {

struct DemAccuracy {
  DistanceSummary abs_error;                      // |DEM - truth|, m
  DistanceSummary signed_error;                   // DEM - truth, m (quantiles of the signed values)
  std::map<std::string, DistanceSummary> by_class;  // |DEM - truth| per truth surface class
  Raster error_map;                               // DEM - truth on the truth grid (float32, NaN nodata)
  nlohmann::ordered_json ToJson() const;
};

// `ref_from_model`: the georegistration (CRS units) applied to the DEM first; `classes`: the truth's
// surface classes on the DSM's grid (optional). Throws wami::Error when the rasters do not overlap or
// are not north-up, or their CRSs differ.
DemAccuracy EvaluateDem(const Raster& dem, const Raster& truth_dsm, const Raster* classes = nullptr,
                        const std::optional<Sim3d>& ref_from_model = std::nullopt);

}  // namespace wami
