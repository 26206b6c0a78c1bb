wami_module(texture SOURCES texel_atlas.cc render.cc texture_model.cc ground_skirt.cc texture.cc DEPS wami_io wami_raycast TBB::tbb)
wami_test(texture_test SOURCES texture_test.cc DEPS wami_texture)
# TexelsAt16's lane loop vectorises only when float compares may not trap (no FP exceptions are used).
set_source_files_properties(texel_atlas.cc PROPERTIES COMPILE_OPTIONS -fno-trapping-math)
