wami_module(texture SOURCES texel_atlas.cc render.cc texture_model.cc texture.cc DEPS wami_io wami_raycast TBB::tbb)
wami_test(texture_test SOURCES texture_test.cc DEPS wami_texture)
