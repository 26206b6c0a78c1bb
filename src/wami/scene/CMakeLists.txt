wami_module(scene SOURCES point_cloud.cc raster.cc dataset.cc DEPS wami_sensor opencv_core)
