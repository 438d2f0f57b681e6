/* The pbrt-v4 importer's internals, shared by its four files and nothing
 * else: scene_pbrt.c (lexer, parameters, transforms, settings, the
 * directive table and the entry points), pbrt_material.c (materials and
 * textures), pbrt_shape.c (shapes and area lights) and pbrt_light.c (light
 * sources). The parser is single-threaded and owns what it collects until
 * the scene is finalized. */
#ifndef MF_RENDER_PBRT_PARSE_H
#define MF_RENDER_PBRT_PARSE_H

#include <stddef.h>
#include <stdint.h>

#include "render/loader.h"
#include "render/scene.h"
#include "render/transform.h"

enum mf_pbrt_tok {
    MF_PBRT_T_EOF,
    MF_PBRT_T_IDENT,
    MF_PBRT_T_STRING,
    MF_PBRT_T_NUMBER,
    MF_PBRT_T_LBRACK,
    MF_PBRT_T_RBRACK,
    MF_PBRT_T_BAD
};

struct mf_pbrt_token {
    enum mf_pbrt_tok kind;
    const char *s;
    size_t len;
    double num;
    int line;
};

struct mf_pbrt_param {
    char type[24], name[64];
    int line;
    double *nums;
    size_t count, nums_cap;
    char **strs; /* string and bool values */
    size_t nstr, strs_cap;
    int used;
};

struct mf_pbrt_params {
    struct mf_pbrt_param *p;
    size_t count, cap;
};

struct mf_pbrt_gstate {
    struct mf_transform ctm;
    int reverse;
    int material; /* index into the scene's materials */
    int has_area;
    struct mf_emission area;
    double area_power; /* pbrt-v4's "power" of each shape's light, or <= 0 */
};

struct mf_pbrt_named {
    char name[128];
    int material;
};

/* Textures live in two namespaces, as in pbrt-v4: float and spectrum. */
struct mf_pbrt_named_texture {
    char name[128];
    int is_float;
    int32_t texture;
};

struct mf_pbrt_parser {
    const char *file, *base_dir, *p;
    const char *root; /* NULL, or the folder every named file must lie in */
    int line;
    struct mf_pbrt_token look; /* one token of lookahead */
    int have_look;
    char *err;
    size_t err_size;
    struct mf_scene *scene;
    struct mf_pbrt_gstate gs;
    struct mf_pbrt_gstate stack[64];
    int depth;
    struct mf_pbrt_named *names;
    size_t name_count, name_cap;
    struct mf_pbrt_named_texture *textures;
    size_t texture_count, texture_cap;
    struct mf_loader_images images;
    /* The camera is built once the whole file is read. */
    int have_camera;
    struct mf_transform world_to_camera;
    double fov;
    int width, height;
    int default_material;
};

/* Reports a failure at line of the file into p->err; returns MF_ESCENE. */
__attribute__((format(printf, 3, 4))) int mf_pbrt_fail(struct mf_pbrt_parser *p, int line,
                                                       const char *fmt, ...);
int mf_pbrt_expect_string(struct mf_pbrt_parser *p, const char *what, char *out, size_t n);
/* Reads "type name" value pairs until the next directive. */
int mf_pbrt_read_params(struct mf_pbrt_parser *p, struct mf_pbrt_params *ps);
/* A directive of the form  Name "type" params... : reads both. On failure
 * ps is already freed. */
int mf_pbrt_read_typed(struct mf_pbrt_parser *p, const char *directive, char *type,
                       size_t type_size, struct mf_pbrt_params *ps);
void mf_pbrt_params_free(struct mf_pbrt_params *ps);
/* The named parameter (marked used), or NULL. */
struct mf_pbrt_param *mf_pbrt_find(struct mf_pbrt_params *ps, const char *name);
/* Typed getters: leave *v alone when the parameter is absent; a parameter
 * of the wrong type or count fails naming it. */
int mf_pbrt_float(struct mf_pbrt_parser *p, struct mf_pbrt_params *ps, const char *name, double *v);
int mf_pbrt_bool(struct mf_pbrt_parser *p, struct mf_pbrt_params *ps, const char *name, int *v);
int mf_pbrt_rgb(struct mf_pbrt_parser *p, struct mf_pbrt_params *ps, const char *name,
                struct mf_rgb *v);
int mf_pbrt_string(struct mf_pbrt_parser *p, struct mf_pbrt_params *ps, const char *name, char *out,
                   size_t n);
/* Warns about parameters nothing read. */
void mf_pbrt_warn_unused(struct mf_pbrt_parser *p, struct mf_pbrt_params *ps,
                         const char *directive);
/* A file named in the scene, relative to the scene's folder, into out.
 * Returns a negative code (and no path) for one outside p->root when the
 * parser has one (mf_path_resolve_inside): a scene names only its files. */
int mf_pbrt_resolve(const struct mf_pbrt_parser *p, const char *name, char *out, size_t n);

/* The directives each file handles (line: the directive's). */
int mf_pbrt_texture(struct mf_pbrt_parser *p, int line);             /* pbrt_material.c */
int mf_pbrt_material(struct mf_pbrt_parser *p, int line, int named); /* pbrt_material.c */
int mf_pbrt_named_material(struct mf_pbrt_parser *p, int line);      /* pbrt_material.c */
int mf_pbrt_shape(struct mf_pbrt_parser *p, int line);               /* pbrt_shape.c */
int mf_pbrt_area_light(struct mf_pbrt_parser *p, int line);          /* pbrt_shape.c */
int mf_pbrt_light(struct mf_pbrt_parser *p, int line);               /* pbrt_light.c */

#endif
