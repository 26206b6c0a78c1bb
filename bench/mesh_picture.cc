// Pictures of a reconstruction for the documentation: the DEM height-coloured with hillshade and an
// oblique view of the mesh. Usage: wami_mesh_picture RECONSTRUCT_DIR OUT_PREFIX [AZIMUTH_DEG ELEVATION_DEG]
// writes OUT_PREFIX_dem.png and OUT_PREFIX_mesh.png.
#include <iostream>

#include "wami/io/image.h"
#include "wami/io/ply.h"
#include "wami/io/quicklook.h"
#include "wami/io/raster_io.h"
#include "wami/pipeline/mesh_view.h"

int main(int argc, char** argv) {
  if (argc < 3) {
    std::cerr << "usage: wami_mesh_picture RECONSTRUCT_DIR OUT_PREFIX [AZIMUTH_DEG ELEVATION_DEG]\n";
    return 2;
  }
  try {
    const std::filesystem::path dir = argv[1];
    const std::string prefix = argv[2];
    const double azimuth = argc > 3 ? std::stod(argv[3]) : 210, elevation = argc > 4 ? std::stod(argv[4]) : 40;
    wami::WriteImage(prefix + "_dem.png", wami::ColourDem(wami::ReadRaster(dir / "dem.tif")));
    wami::WriteImage(prefix + "_mesh.png", wami::RenderMeshView(wami::ReadPlyMesh(dir / "mesh.ply"), azimuth, elevation, 900));
  } catch (const std::exception& e) {
    std::cerr << "wami_mesh_picture: " << e.what() << "\n";
    return 1;
  }
  return 0;
}
