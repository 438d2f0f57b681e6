add_library(mf_render STATIC
  bdpt.c bsdf.c bvh.c camera.c coated.c film.c ggx.c light.c mesh_import.c mlt.c ply.c pss.c pt.c runner.c sds.c spectra.c surface.c texture.c
  sampler.c scene.c scene_file.c scene_json.c scene_pbrt.c transform.c)
target_link_libraries(mf_render PUBLIC mf_base mf_image Threads::Threads
  PRIVATE embree PkgConfig::JANSSON PkgConfig::ASSIMP)
# Embree is private to bvh.c, assimp to mesh_import.c, jansson to scene_json.c.
