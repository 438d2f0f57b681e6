/* Stands in for render/mesh_import.c in the scene fuzz targets: every mesh
 * file is one triangle, so the parsers' mesh paths run without the file
 * system or assimp. */
#include <stdlib.h>

#include "base/error.h"
#include "render/mesh_import.h"

int mf_mesh_import(struct mf_mesh *mesh, const char *path, char *err, size_t err_size)
{
    (void)path;
    (void)err;
    (void)err_size;
    mesh->positions = calloc(3, sizeof(*mesh->positions));
    mesh->indices = malloc(3 * sizeof(*mesh->indices));
    if (mesh->positions == NULL || mesh->indices == NULL) {
        mf_mesh_close(mesh);
        return MF_ENOMEM;
    }
    mesh->positions[1].x = 1.0f;
    mesh->positions[2].y = 1.0f;
    for (uint32_t i = 0; i < 3; i++)
        mesh->indices[i] = i;
    mesh->vertex_count = 3;
    mesh->triangle_count = 1;
    return 0;
}

void mf_mesh_close(struct mf_mesh *mesh)
{
    free(mesh->positions);
    free(mesh->indices);
    mesh->positions = NULL;
    mesh->indices = NULL;
    mesh->vertex_count = mesh->triangle_count = 0;
}
