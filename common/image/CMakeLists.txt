add_library(mf_image STATIC exr.c png.c teximage.c)
target_link_libraries(mf_image PUBLIC mf_base PRIVATE PkgConfig::OPENEXR PkgConfig::PNG)
# SYSTEM: the project's warnings do not apply to stb_image's own code.
target_include_directories(mf_image SYSTEM PRIVATE ${STB_INCLUDE_DIRS})
