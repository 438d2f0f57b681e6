add_library(mf_render STATIC
  bdpt.c bsdf.c bvh.c camera.c caustic.c caustic_map.c coated.c distrib2d.c envmap.c film.c ggx.c light.c mesh_import.c
  loader.c mlt.c pbrt_light.c pbrt_material.c pbrt_shape.c ply.c pss.c pt.c runner.c sds.c sobol.c spectra.c surface.c texture.c
  sampler.c scene.c scene_file.c scene_json.c json_read.c json_texture.c json_material.c
  json_shape.c json_light.c scene_pbrt.c transform.c)
target_link_libraries(mf_render PUBLIC mf_base mf_image Threads::Threads
  PRIVATE embree PkgConfig::JANSSON PkgConfig::ASSIMP)
# Embree is private to bvh.c, assimp to mesh_import.c, jansson to scene_json.c and json_*.c; mf_image
# (texture and environment images) is used by loader.c (for both scene loaders) and envmap.c.
