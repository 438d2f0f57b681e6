/* PLY meshes (ASCII and binary of either byte order), read in one pass
 * into flat arrays: positions, and normals and UVs when the file has them
 * (nx/ny/nz; u/v, s/t, texture_u/texture_v or texture_s/texture_t, the
 * names pbrt-v4 accepts). Polygons are split into fans. */
#ifndef MF_RENDER_PLY_H
#define MF_RENDER_PLY_H

#include "render/mesh_import.h"

/* 1 when the file starts with the PLY magic line. */
int mf_ply_is_ply(const char *path);

/* Reads path into mesh (arrays owned by the caller, freed by
 * mf_mesh_close). On failure writes a reason naming the file to err. A
 * file without faces reads as an empty mesh (mf_mesh_import refuses it). */
int mf_ply_read(struct mf_mesh *mesh, const char *path, char *err, size_t err_size);

#endif
