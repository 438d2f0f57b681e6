add_library(mf_image STATIC exr.c png.c)
target_link_libraries(mf_image PUBLIC mf_base PRIVATE PkgConfig::OPENEXR PkgConfig::PNG)
