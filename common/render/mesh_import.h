/* Triangle meshes from files (OBJ, PLY, glTF and whatever else assimp
 * reads). The only module that uses assimp. */
#ifndef MF_RENDER_MESH_IMPORT_H
#define MF_RENDER_MESH_IMPORT_H

#include <stddef.h>
#include <stdint.h>

#include "base/v3.h"

struct mf_mesh {
    struct mf_v3 *positions;
    struct mf_v3 *normals; /* per vertex (zero where a part has none), or NULL */
    float *uvs;            /* two per vertex (first UV channel), or NULL */
    size_t vertex_count;
    uint32_t *indices; /* three per triangle */
    size_t triangle_count;
};

/* Loads every triangle of the file, with the file's node transforms
 * applied. On failure writes a reason (naming the file) to err. */
int mf_mesh_import(struct mf_mesh *mesh, const char *path, char *err, size_t err_size);
void mf_mesh_close(struct mf_mesh *mesh);

#endif
