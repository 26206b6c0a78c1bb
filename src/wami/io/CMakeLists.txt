wami_module(io
  SOURCES las.cc geotiff_keys.cc ply.cc obj.cc image.cc raster_io.cc dataset_io.cc cameras_io.cc quicklook.cc mesh_io.cc
  DEPS wami_scene GDAL::GDAL opencv_imgcodecs opencv_imgproc TBB::tbb nlohmann_json::nlohmann_json
       tinyobjloader::tinyobjloader_double)
wami_test(io_test
  SOURCES quicklook_test.cc las_test.cc ply_test.cc obj_test.cc image_test.cc raster_io_test.cc dataset_io_test.cc cameras_io_test.cc
  DEPS wami_io)
