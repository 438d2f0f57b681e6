/* The JSON scene format's internals, shared by its files and nothing else:
 * scene_json.c (entry points, camera, integrator, the top level),
 * json_read.c (values, errors and transforms), json_texture.c
 * (textures), json_material.c (materials), json_shape.c (shapes and their
 * emission) and json_light.c (light sources). The parser is single-threaded; jansson values are
 * borrowed from the document for the call. */
#ifndef MF_RENDER_JSON_PARSE_H
#define MF_RENDER_JSON_PARSE_H

#include <jansson.h>
#include <stddef.h>

#include "render/loader.h"
#include "render/scene.h"
#include "render/transform.h"

struct mf_json_parser {
    const char *file;
    const char *base_dir;
    const char *root; /* NULL, or the folder every named file must lie in */
    char *err;
    size_t err_size;
    struct mf_scene *scene;
    json_t *material_names; /* name -> index */
    json_t *textures;       /* the "textures" section (borrowed), or NULL */
    json_t *texture_names;  /* name -> index, or -1 while it is being read */
    int texture_depth;      /* textures being read, one inside the other */
    struct mf_loader_images images;
};

/* Reports a failure at key (a path such as shapes[2].material) into
 * p->err; returns MF_ESCENE. */
__attribute__((format(printf, 3, 4))) int mf_json_fail(struct mf_json_parser *p, const char *key,
                                                       const char *fmt, ...);
/* Warns about keys of obj that are not in the NULL-terminated list. */
void mf_json_check_keys(struct mf_json_parser *p, const char *path, json_t *obj,
                        const char *const *known);
/* path.key into out. */
void mf_json_join(char *out, size_t n, const char *path, const char *key);
/* The typed readers fail naming key when v is not what they read. */
int mf_json_number(struct mf_json_parser *p, const char *key, json_t *v, double *out);
int mf_json_vec3(struct mf_json_parser *p, const char *key, json_t *v, struct mf_v3 *out);
/* An RGB triple, or one number for grey. */
int mf_json_rgb(struct mf_json_parser *p, const char *key, json_t *v, struct mf_rgb *out);
/* obj's key into *out, or a failure naming path.key. */
int mf_json_require(struct mf_json_parser *p, const char *path, json_t *obj, const char *key,
                    json_t **out);
/* An optional non-negative colour under key (default: def). */
int mf_json_colour(struct mf_json_parser *p, const char *path, json_t *l, const char *key,
                   struct mf_rgb def, struct mf_rgb *out);
/* A list of transform steps applied in order, or a single step; v NULL is
 * the identity. */
int mf_json_transform(struct mf_json_parser *p, const char *key, json_t *v,
                      struct mf_transform *out);

/* The texture textures.NAME, read the first time it is named (key: where
 * it is named, for messages). */
int mf_json_texture(struct mf_json_parser *p, const char *key, const char *name, int32_t *out);

/* The top-level sections each file reads (v NULL: the section is absent). */
int mf_json_textures(struct mf_json_parser *p, json_t *v);  /* json_texture.c */
int mf_json_materials(struct mf_json_parser *p, json_t *v); /* json_material.c */
int mf_json_shapes(struct mf_json_parser *p, json_t *v,
                   const struct mf_transform *world); /* json_shape.c */
int mf_json_lights(struct mf_json_parser *p, json_t *v,
                   const struct mf_transform *world); /* json_light.c */

#endif
