#include "render/mesh_import.h"

#include <assimp/cimport.h>
#include <assimp/postprocess.h>
#include <assimp/scene.h>
#include <stdio.h>
#include <stdlib.h>

#include "base/error.h"
#include "render/ply.h"

/* Copies a part's normals and first UV channel, when the file has them. */
static void copy_attributes(struct mf_mesh *m, const struct aiMesh *a, size_t base)
{
    for (unsigned v = 0; m->normals && a->mNormals && v < a->mNumVertices; v++)
        m->normals[base + v] = mf_v3(a->mNormals[v].x, a->mNormals[v].y, a->mNormals[v].z);
    for (unsigned v = 0; m->uvs && a->mTextureCoords[0] && v < a->mNumVertices; v++) {
        m->uvs[2 * (base + v)] = a->mTextureCoords[0][v].x;
        m->uvs[2 * (base + v) + 1] = a->mTextureCoords[0][v].y;
    }
}

static int copy_meshes(struct mf_mesh *m, const struct aiScene *sc)
{
    size_t nv = 0, nt = 0;
    int normals = 0, uvs = 0;
    for (unsigned i = 0; i < sc->mNumMeshes; i++) {
        const struct aiMesh *a = sc->mMeshes[i];
        if (!(a->mPrimitiveTypes & aiPrimitiveType_TRIANGLE))
            continue;
        nv += a->mNumVertices;
        nt += a->mNumFaces;
        normals |= a->mNormals != NULL;
        uvs |= a->mTextureCoords[0] != NULL;
    }
    m->positions = malloc((nv ? nv : 1) * sizeof(*m->positions));
    m->indices = malloc((nt ? nt : 1) * 3 * sizeof(uint32_t));
    if (normals)
        m->normals = calloc(nv ? nv : 1, sizeof(*m->normals));
    if (uvs)
        m->uvs = calloc(nv ? 2 * nv : 2, sizeof(*m->uvs));
    if (m->positions == NULL || m->indices == NULL || (normals && m->normals == NULL) ||
        (uvs && m->uvs == NULL))
        return MF_ENOMEM;
    for (unsigned i = 0; i < sc->mNumMeshes; i++) {
        const struct aiMesh *a = sc->mMeshes[i];
        if (!(a->mPrimitiveTypes & aiPrimitiveType_TRIANGLE))
            continue;
        size_t base = m->vertex_count;
        copy_attributes(m, a, base);
        for (unsigned v = 0; v < a->mNumVertices; v++)
            m->positions[m->vertex_count++] =
                mf_v3(a->mVertices[v].x, a->mVertices[v].y, a->mVertices[v].z);
        for (unsigned f = 0; f < a->mNumFaces; f++) {
            const struct aiFace *face = &a->mFaces[f];
            if (face->mNumIndices != 3)
                continue;
            uint32_t *t = m->indices + 3 * m->triangle_count++;
            for (int k = 0; k < 3; k++)
                t[k] = (uint32_t)(base + face->mIndices[k]);
        }
    }
    return 0;
}

int mf_mesh_import(struct mf_mesh *m, const char *path, char *err, size_t err_size)
{
    m->positions = m->normals = NULL;
    m->uvs = NULL;
    m->indices = NULL;
    m->vertex_count = m->triangle_count = 0;
    FILE *f = fopen(path, "rb");
    if (f == NULL) {
        snprintf(err, err_size, "%s: cannot open mesh file", path);
        return MF_EIO;
    }
    fclose(f);
    /* PLY by our own one-pass reader: assimp's triangulation asserts on
     * some published PLY files, and its vertex joining is slow on large
     * ones. */
    int rc;
    if (mf_ply_is_ply(path)) {
        rc = mf_ply_read(m, path, err, err_size);
    } else {
        const struct aiScene *sc =
            aiImportFile(path, aiProcess_Triangulate | aiProcess_JoinIdenticalVertices |
                                   aiProcess_PreTransformVertices | aiProcess_SortByPType);
        if (sc == NULL) {
            snprintf(err, err_size, "%s: cannot read mesh: %s", path, aiGetErrorString());
            return MF_ESCENE;
        }
        rc = copy_meshes(m, sc);
        aiReleaseImport(sc);
    }
    if (rc == 0 && m->triangle_count == 0) {
        snprintf(err, err_size, "%s: the file holds no triangles", path);
        rc = MF_ESCENE;
    }
    if (rc < 0)
        mf_mesh_close(m);
    return rc;
}

void mf_mesh_close(struct mf_mesh *m)
{
    free(m->positions);
    free(m->normals);
    free(m->uvs);
    free(m->indices);
    m->positions = m->normals = NULL;
    m->uvs = NULL;
    m->indices = NULL;
}
