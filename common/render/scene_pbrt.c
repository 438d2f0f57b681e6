#include "render/scene_pbrt.h"

#include <ctype.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "base/array.h"
#include "base/error.h"
#include "base/log.h"
#include "base/path.h"
#include "image/teximage.h"
#include "render/mesh_import.h"
#include "render/spectra.h"
#include "render/texture.h"
#include "render/transform.h"

enum tok_kind { T_EOF, T_IDENT, T_STRING, T_NUMBER, T_LBRACK, T_RBRACK, T_BAD };

struct token {
    enum tok_kind kind;
    const char *s;
    size_t len;
    double num;
    int line;
};

struct param {
    char type[24], name[64];
    int line;
    double *nums;
    size_t count, nums_cap;
    char **strs; /* string and bool values */
    size_t nstr, strs_cap;
    int used;
};

struct params {
    struct param *p;
    size_t count, cap;
};

struct gstate {
    struct mf_transform ctm;
    int reverse;
    int material; /* index into the scene's materials */
    int has_area;
    struct mf_emission area;
};

struct named {
    char name[128];
    int material;
};

/* Textures live in two namespaces, as in pbrt-v4: float and spectrum. */
struct named_texture {
    char name[128];
    int is_float;
    int32_t texture;
};

/* Images read once per (file, encoding). */
struct loaded_image {
    char path[4096];
    int encoding;
    int32_t image;
};

struct parser {
    const char *file, *base_dir, *p;
    const char *root; /* NULL, or the folder every named file must lie in */
    int line;
    struct token look; /* one token of lookahead */
    int have_look;
    char *err;
    size_t err_size;
    struct mf_scene *scene;
    struct gstate gs;
    struct gstate stack[64];
    int depth;
    struct named *names;
    size_t name_count, name_cap;
    struct named_texture *textures;
    size_t texture_count, texture_cap;
    struct loaded_image *images;
    size_t image_count, image_cap;
    /* The camera is built once the whole file is read. */
    int have_camera;
    struct mf_transform world_to_camera;
    double fov;
    int width, height;
    int default_material;
};

__attribute__((format(printf, 3, 4))) static int fail(struct parser *p, int line, const char *fmt,
                                                      ...)
{
    char msg[600];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(msg, sizeof(msg), fmt, ap);
    va_end(ap);
    snprintf(p->err, p->err_size, "%s:%d: %s", p->file, line, msg);
    return MF_ESCENE;
}

static void lex(struct parser *p, struct token *t)
{
    for (;;) {
        while (*p->p && isspace((unsigned char)*p->p)) {
            if (*p->p == '\n')
                p->line++;
            p->p++;
        }
        if (*p->p != '#')
            break;
        while (*p->p && *p->p != '\n')
            p->p++;
    }
    t->line = p->line;
    t->s = p->p;
    char c = *p->p;
    if (c == '\0') {
        t->kind = T_EOF;
        t->len = 0;
    } else if (c == '[' || c == ']') {
        t->kind = c == '[' ? T_LBRACK : T_RBRACK;
        t->len = 1;
        p->p++;
    } else if (c == '"') {
        const char *e = strchr(p->p + 1, '"');
        const char *nl = strchr(p->p + 1, '\n');
        if (e == NULL || (nl && nl < e)) {
            t->kind = T_BAD;
            t->len = 1;
            p->p++;
            return;
        }
        t->kind = T_STRING;
        t->s = p->p + 1;
        t->len = (size_t)(e - p->p - 1);
        p->p = e + 1;
    } else if (isdigit((unsigned char)c) || c == '-' || c == '+' || c == '.') {
        char *end;
        t->num = strtod(p->p, &end);
        t->kind = end == p->p ? T_BAD : T_NUMBER;
        t->len = end == p->p ? 1 : (size_t)(end - p->p);
        p->p += t->len;
    } else if (isalpha((unsigned char)c) || c == '_') {
        const char *q = p->p;
        while (isalnum((unsigned char)*q) || *q == '_')
            q++;
        t->kind = T_IDENT;
        t->len = (size_t)(q - p->p);
        p->p = q;
    } else {
        t->kind = T_BAD;
        t->len = 1;
        p->p++;
    }
}

static void next(struct parser *p, struct token *t)
{
    if (p->have_look) {
        *t = p->look;
        p->have_look = 0;
    } else {
        lex(p, t);
    }
}

static struct token *peek(struct parser *p)
{
    if (!p->have_look) {
        lex(p, &p->look);
        p->have_look = 1;
    }
    return &p->look;
}

static int expect_string(struct parser *p, const char *what, char *out, size_t n)
{
    struct token t;
    next(p, &t);
    if (t.kind != T_STRING)
        return fail(p, t.line, "%s: expected a quoted string", what);
    snprintf(out, n, "%.*s", (int)t.len, t.s);
    return 0;
}

static int read_numbers(struct parser *p, const char *what, double *out, int n)
{
    struct token t;
    int bracket = peek(p)->kind == T_LBRACK;
    if (bracket)
        next(p, &t);
    for (int i = 0; i < n; i++) {
        next(p, &t);
        if (t.kind != T_NUMBER)
            return fail(p, t.line, "%s: expected %d numbers", what, n);
        out[i] = t.num;
    }
    if (bracket) {
        next(p, &t);
        if (t.kind != T_RBRACK)
            return fail(p, t.line, "%s: expected ']' after %d numbers", what, n);
    }
    return 0;
}

static void params_free(struct params *ps)
{
    for (size_t i = 0; i < ps->count; i++) {
        free(ps->p[i].nums);
        for (size_t k = 0; k < ps->p[i].nstr; k++)
            free(ps->p[i].strs[k]);
        free(ps->p[i].strs);
    }
    free(ps->p);
    ps->p = NULL;
    ps->count = ps->cap = 0;
}

static int push_value(struct parser *p, struct param *pr, const struct token *t)
{
    if (t->kind == T_NUMBER) {
        /* Doubling: a mesh's "point3 P" can hold millions of numbers. */
        if (mf_array_reserve((void **)&pr->nums, &pr->nums_cap, pr->count + 1, sizeof(*pr->nums)) <
            0)
            return MF_ENOMEM;
        pr->nums[pr->count++] = t->num;
        return 0;
    }
    if (t->kind == T_STRING || t->kind == T_IDENT) {
        if (mf_array_reserve((void **)&pr->strs, &pr->strs_cap, pr->nstr + 1, sizeof(*pr->strs)) <
            0)
            return MF_ENOMEM;
        pr->strs[pr->nstr] = strndup(t->s, t->len);
        if (pr->strs[pr->nstr] == NULL)
            return MF_ENOMEM;
        pr->nstr++;
        return 0;
    }
    return fail(p, t->line, "parameter \"%s %s\": unexpected token", pr->type, pr->name);
}

/* Reads "type name" value pairs until the next directive. */
static int read_params(struct parser *p, struct params *ps)
{
    ps->p = NULL;
    ps->count = ps->cap = 0;
    while (peek(p)->kind == T_STRING) {
        struct token t;
        next(p, &t);
        struct param pr;
        memset(&pr, 0, sizeof(pr));
        pr.line = t.line;
        char decl[128];
        snprintf(decl, sizeof(decl), "%.*s", (int)t.len, t.s);
        if (sscanf(decl, "%23s %63s", pr.type, pr.name) != 2)
            return fail(p, t.line, "parameter \"%s\": expected \"type name\"", decl);
        if (mf_array_reserve((void **)&ps->p, &ps->cap, ps->count + 1, sizeof(*ps->p)) < 0)
            return MF_ENOMEM;
        ps->p[ps->count] = pr;
        struct param *cur = &ps->p[ps->count++];
        next(p, &t);
        int rc = 0;
        if (t.kind == T_LBRACK) {
            for (;;) {
                next(p, &t);
                if (t.kind == T_RBRACK)
                    break;
                if (t.kind == T_EOF)
                    return fail(p, t.line, "parameter \"%s\": missing ']'", decl);
                if ((rc = push_value(p, cur, &t)) < 0)
                    return rc;
            }
        } else if ((rc = push_value(p, cur, &t)) < 0) {
            return rc;
        }
    }
    return 0;
}

/* A directive of the form  Name "type" params... : reads both. On failure
 * ps is already freed. */
static int read_typed(struct parser *p, const char *directive, char *type, size_t type_size,
                      struct params *ps)
{
    int rc = expect_string(p, directive, type, type_size);
    if (rc < 0) {
        ps->p = NULL;
        ps->count = ps->cap = 0;
        return rc;
    }
    if ((rc = read_params(p, ps)) < 0)
        params_free(ps);
    return rc;
}

static struct param *find(struct params *ps, const char *name)
{
    for (size_t i = 0; i < ps->count; i++)
        if (strcmp(ps->p[i].name, name) == 0) {
            ps->p[i].used = 1;
            return &ps->p[i];
        }
    return NULL;
}

static int get_float(struct parser *p, struct params *ps, const char *name, double *v)
{
    struct param *pr = find(ps, name);
    if (pr == NULL)
        return 0;
    if ((strcmp(pr->type, "float") && strcmp(pr->type, "integer")) || pr->count != 1)
        return fail(p, pr->line, "parameter \"%s\": expected one float", name);
    *v = pr->nums[0];
    return 0;
}

static int get_bool(struct parser *p, struct params *ps, const char *name, int *v)
{
    struct param *pr = find(ps, name);
    if (pr == NULL)
        return 0;
    if (strcmp(pr->type, "bool") || pr->nstr != 1 ||
        (strcmp(pr->strs[0], "true") && strcmp(pr->strs[0], "false")))
        return fail(p, pr->line, "parameter \"%s\": expected true or false", name);
    *v = strcmp(pr->strs[0], "true") == 0;
    return 0;
}

/* An RGB parameter; one float is grey. Spectra are not supported. */
static int get_rgb(struct parser *p, struct params *ps, const char *name, struct mf_rgb *v)
{
    struct param *pr = find(ps, name);
    if (pr == NULL)
        return 0;
    if (strcmp(pr->type, "rgb") == 0 && pr->count == 3) {
        *v = mf_rgb((float)pr->nums[0], (float)pr->nums[1], (float)pr->nums[2]);
        return 0;
    }
    if (strcmp(pr->type, "float") == 0 && pr->count == 1) {
        *v = mf_rgb((float)pr->nums[0], (float)pr->nums[0], (float)pr->nums[0]);
        return 0;
    }
    if (strcmp(pr->type, "spectrum") == 0 && pr->nstr == 1 && mf_spectrum_named_rgb(pr->strs[0], v))
        return 0;
    return fail(p, pr->line,
                "parameter \"%s %s\": only \"rgb\" values and the named metal spectra "
                "(\"metal-Ag-eta\", ...) are supported (sampled spectra and blackbodies are "
                "not yet)",
                pr->type, name);
}

/* Warns about parameters nothing read. */
static void warn_unused(struct parser *p, struct params *ps, const char *directive)
{
    for (size_t i = 0; i < ps->count; i++)
        if (!ps->p[i].used)
            mf_log_warn("%s:%d: %s: parameter \"%s %s\" is not supported and was ignored", p->file,
                        ps->p[i].line, directive, ps->p[i].type, ps->p[i].name);
}

static void apply(struct parser *p, struct mf_transform t)
{
    p->gs.ctm = mf_transform_mul(&p->gs.ctm, &t);
}

/* pbrt lists matrices column by column. */
static struct mf_transform from_pbrt(const double *m)
{
    struct mf_transform t;
    for (int i = 0; i < 4; i++)
        for (int j = 0; j < 4; j++)
            t.m[i][j] = m[j * 4 + i];
    return t;
}

static int do_transform(struct parser *p, int line, int concat)
{
    double m[16];
    int rc = read_numbers(p, concat ? "ConcatTransform" : "Transform", m, 16);
    if (rc < 0)
        return rc;
    struct mf_transform t = from_pbrt(m);
    if (!mf_transform_is_affine(&t))
        return fail(p, line, "%s: only affine transforms are supported",
                    concat ? "ConcatTransform" : "Transform");
    if (concat)
        apply(p, t);
    else
        p->gs.ctm = t;
    return 0;
}

static int do_lookat(struct parser *p, int line)
{
    double v[9];
    int rc = read_numbers(p, "LookAt", v, 9);
    if (rc < 0)
        return rc;
    struct mf_v3 eye = mf_v3((float)v[0], (float)v[1], (float)v[2]);
    struct mf_v3 at = mf_v3((float)v[3], (float)v[4], (float)v[5]);
    struct mf_v3 up = mf_v3((float)v[6], (float)v[7], (float)v[8]);
    struct mf_v3 dir = mf_v3_normalize(mf_v3_sub(at, eye));
    struct mf_v3 right = mf_v3_cross(mf_v3_normalize(up), dir);
    if (mf_v3_length(right) == 0.0f || mf_v3_length(dir) == 0.0f)
        return fail(p, line, "LookAt: the up vector is parallel to the view, or eye equals look");
    right = mf_v3_normalize(right);
    struct mf_v3 nu = mf_v3_cross(dir, right);
    /* Camera-to-world has columns right, up, dir, eye (pbrt's LookAt). */
    struct mf_transform c2w = mf_transform_identity();
    struct mf_v3 cols[4] = {right, nu, dir, eye};
    for (int c = 0; c < 4; c++) {
        c2w.m[0][c] = cols[c].x;
        c2w.m[1][c] = cols[c].y;
        c2w.m[2][c] = cols[c].z;
    }
    struct mf_transform w2c;
    if (!mf_transform_inverse(&c2w, &w2c))
        return fail(p, line, "LookAt: degenerate");
    apply(p, w2c);
    return 0;
}

static int32_t find_texture(const struct parser *p, const char *name, int is_float)
{
    for (size_t i = p->texture_count; i-- > 0;)
        if (p->textures[i].is_float == is_float && strcmp(p->textures[i].name, name) == 0)
            return p->textures[i].texture;
    return -1;
}

/* A parameter that is either a value or a named texture: a texture sets
 * the material's slot, a value goes to *value (untouched when absent).
 * Returns 1 when the parameter was given as a texture. */
static int texture_ref(struct parser *p, struct params *ps, const char *name, int is_float,
                       struct mf_material *m, enum mf_material_slot slot)
{
    struct param *pr = find(ps, name);
    if (pr == NULL || strcmp(pr->type, "texture") != 0)
        return 0;
    if (pr->nstr != 1)
        return fail(p, pr->line, "parameter \"texture %s\": expected one texture name", name);
    int32_t t = find_texture(p, pr->strs[0], is_float);
    if (t < 0)
        return fail(p, pr->line, "parameter \"texture %s\": no %s texture \"%s\" was made", name,
                    is_float ? "float" : "spectrum", pr->strs[0]);
    m->tex[slot] = t;
    m->textured = 1;
    return 1;
}

static int material_rgb(struct parser *p, struct params *ps, const char *name,
                        struct mf_material *m, enum mf_material_slot slot, struct mf_rgb *value)
{
    int rc = texture_ref(p, ps, name, 0, m, slot);
    return rc != 0 ? (rc < 0 ? rc : 0) : get_rgb(p, ps, name, value);
}

/* One roughness parameter (a float or a float texture) into alpha slot. */
static int roughness_param(struct parser *p, struct params *ps, const char *name,
                           struct mf_material *m, enum mf_material_slot slot, double *value,
                           int *given)
{
    int rc = texture_ref(p, ps, name, 1, m, slot);
    if (rc != 0)
        return rc < 0 ? rc : (*given = 1, 0);
    struct param *pr = find(ps, name);
    if (pr == NULL)
        return 0;
    *given = 1;
    m->tex[slot] = -1;
    return get_float(p, ps, name, value);
}

/* roughness / uroughness / vroughness and remaproughness, as pbrt-v4 reads
 * them for conductors, dielectrics and coats. */
static int material_roughness(struct parser *p, struct params *ps, const char *type, int line,
                              struct mf_material *m)
{
    double r = 0.0, ru = 0.0, rv = 0.0;
    int gr = 0, gu = 0, gv = 0, remap = 1, rc;
    if ((rc = roughness_param(p, ps, "roughness", m, MF_SLOT_ALPHA_U, &r, &gr)) < 0)
        return rc;
    m->tex[MF_SLOT_ALPHA_V] = m->tex[MF_SLOT_ALPHA_U];
    if ((rc = roughness_param(p, ps, "uroughness", m, MF_SLOT_ALPHA_U, &ru, &gu)) < 0 ||
        (rc = roughness_param(p, ps, "vroughness", m, MF_SLOT_ALPHA_V, &rv, &gv)) < 0 ||
        (rc = get_bool(p, ps, "remaproughness", &remap)) < 0)
        return rc;
    double au = gu ? ru : r, av = gv ? rv : r;
    if (remap) {
        /* pbrt-v4's RoughnessToAlpha. */
        au = sqrt(fmax(au, 0.0));
        av = sqrt(fmax(av, 0.0));
    }
    if (au < 0 || av < 0 || au > 1 || av > 1)
        return fail(p, line, "Material \"%s\": roughness must give an alpha in [0, 1]", type);
    m->alpha_u = (float)au;
    m->alpha_v = (float)av;
    m->remap_roughness = remap;
    (void)gr;
    return 0;
}

static int material_conductor(struct parser *p, struct params *ps, int line, struct mf_material *m)
{
    m->albedo = mf_rgb(1, 1, 1);
    /* pbrt-v4's default conductor is copper. */
    m->eta = mf_rgb(0.200438f, 0.924033f, 1.10221f);
    m->k = mf_rgb(3.91295f, 2.45285f, 2.14219f);
    if (find(ps, "reflectance"))
        return fail(p, line,
                    "Material \"conductor\": \"reflectance\" is not supported yet; give "
                    "\"eta\" and \"k\"");
    int rc;
    if ((rc = get_rgb(p, ps, "eta", &m->eta)) < 0 || (rc = get_rgb(p, ps, "k", &m->k)) < 0)
        return rc;
    return material_roughness(p, ps, "conductor", line, m);
}

static int material_dielectric(struct parser *p, struct params *ps, int line, struct mf_material *m)
{
    double eta = 1.5;
    int rc;
    struct param *e = find(ps, "eta");
    if (e && strcmp(e->type, "spectrum") == 0)
        return fail(p, line,
                    "Material \"dielectric\": a dispersive (spectrum) eta is not "
                    "supported yet; give \"float eta\"");
    if ((rc = get_float(p, ps, "eta", &eta)) < 0 ||
        (rc = material_roughness(p, ps, "dielectric", line, m)) < 0)
        return rc;
    if (!(eta > 0.0) || eta == 1.0)
        return fail(p, line, "Material \"dielectric\": eta must be positive and not 1");
    m->ior = (float)eta;
    return 0;
}

static int material_coated(struct parser *p, struct params *ps, int line, struct mf_material *m)
{
    double eta = 1.5, thickness = 0.01, g = 0.0, ignored;
    struct mf_rgb albedo = mf_rgb(0, 0, 0);
    m->albedo = mf_rgb(0.5f, 0.5f, 0.5f);
    int rc;
    if ((rc = material_rgb(p, ps, "reflectance", m, MF_SLOT_ALBEDO, &m->albedo)) < 0 ||
        (rc = material_roughness(p, ps, "coateddiffuse", line, m)) < 0 ||
        (rc = get_float(p, ps, "eta", &eta)) < 0 ||
        (rc = get_float(p, ps, "thickness", &thickness)) < 0 ||
        (rc = get_rgb(p, ps, "albedo", &albedo)) < 0 || (rc = get_float(p, ps, "g", &g)) < 0 ||
        (rc = get_float(p, ps, "maxdepth", &ignored)) < 0 ||
        (rc = get_float(p, ps, "nsamples", &ignored)) < 0)
        return rc;
    if (!mf_rgb_is_black(albedo))
        return fail(p, line,
                    "Material \"coateddiffuse\": a scattering coat (\"albedo\" > 0) is "
                    "not supported yet");
    if (!(eta > 0.0) || eta == 1.0 || !(thickness >= 0.0))
        return fail(p, line,
                    "Material \"coateddiffuse\": eta must be positive and not 1, "
                    "thickness not negative");
    m->ior = (float)eta;
    m->thickness = (float)thickness;
    return 0;
}

static int material_transmission(struct parser *p, struct params *ps, struct mf_material *m)
{
    double scale = 1.0;
    m->albedo = m->transmittance = mf_rgb(0.25f, 0.25f, 0.25f);
    int rc;
    if ((rc = material_rgb(p, ps, "reflectance", m, MF_SLOT_ALBEDO, &m->albedo)) < 0 ||
        (rc = material_rgb(p, ps, "transmittance", m, MF_SLOT_TRANSMITTANCE, &m->transmittance)) <
            0 ||
        (rc = get_float(p, ps, "scale", &scale)) < 0)
        return rc;
    m->albedo = mf_rgb_scale(m->albedo, (float)scale);
    m->transmittance = mf_rgb_scale(m->transmittance, (float)scale);
    /* A textured slot is scaled by a scale texture over it. */
    static const enum mf_material_slot slots[] = {MF_SLOT_ALBEDO, MF_SLOT_TRANSMITTANCE};
    for (int i = 0; i < 2 && scale != 1.0; i++) {
        if (m->tex[slots[i]] < 0)
            continue;
        struct mf_texture k = {.type = MF_TEXTURE_CONSTANT,
                               .value = {(float)scale, (float)scale, (float)scale}};
        int c = mf_scene_add_texture(p->scene, &k);
        struct mf_texture t = {.type = MF_TEXTURE_SCALE, .a = m->tex[slots[i]], .b = c};
        int idx = c < 0 ? c : mf_scene_add_texture(p->scene, &t);
        if (idx < 0)
            return idx;
        m->tex[slots[i]] = idx;
    }
    return 0;
}

static int add_material(struct parser *p, struct params *ps, const char *type, int line, int *out)
{
    struct mf_material m;
    int rc = 0;
    if (strcmp(type, "diffuse") == 0) {
        mf_material_init(&m, MF_MATERIAL_DIFFUSE);
        m.albedo = mf_rgb(0.5f, 0.5f, 0.5f);
        rc = material_rgb(p, ps, "reflectance", &m, MF_SLOT_ALBEDO, &m.albedo);
    } else if (strcmp(type, "conductor") == 0) {
        mf_material_init(&m, MF_MATERIAL_CONDUCTOR);
        rc = material_conductor(p, ps, line, &m);
    } else if (strcmp(type, "dielectric") == 0) {
        mf_material_init(&m, MF_MATERIAL_DIELECTRIC);
        rc = material_dielectric(p, ps, line, &m);
    } else if (strcmp(type, "coateddiffuse") == 0) {
        mf_material_init(&m, MF_MATERIAL_COATED_DIFFUSE);
        rc = material_coated(p, ps, line, &m);
    } else if (strcmp(type, "diffusetransmission") == 0) {
        mf_material_init(&m, MF_MATERIAL_DIFFUSE_TRANSMISSION);
        rc = material_transmission(p, ps, &m);
    } else {
        return fail(p, line,
                    "Material \"%s\" is not supported yet (diffuse, coateddiffuse, "
                    "diffusetransmission, conductor and dielectric are)",
                    type);
    }
    if (rc < 0)
        return rc;
    if ((rc = texture_ref(p, ps, "displacement", 1, &m, MF_SLOT_BUMP)) < 0)
        return rc;
    if (rc == 0 && find(ps, "displacement"))
        return fail(p, line, "Material \"%s\": \"displacement\" must be a float texture", type);
    if (find(ps, "normalmap"))
        return fail(p, line, "Material \"%s\": \"normalmap\" is not supported yet", type);
    warn_unused(p, ps, "Material");
    int idx = mf_scene_add_material(p->scene, &m);
    if (idx < 0)
        return idx;
    *out = idx;
    return 0;
}

/* The value of a texture's operand parameter as a texture: a named texture
 * of the same kind, a given value, or the default, made constant. */
static int operand(struct parser *p, struct params *ps, const char *name, int is_float, float def,
                   int32_t *out)
{
    struct param *pr = find(ps, name);
    if (pr != NULL && strcmp(pr->type, "texture") == 0) {
        if (pr->nstr != 1 || (*out = find_texture(p, pr->strs[0], is_float)) < 0)
            return fail(p, pr->line, "parameter \"texture %s\": no %s texture \"%s\" was made",
                        name, is_float ? "float" : "spectrum", pr->nstr ? pr->strs[0] : "");
        return 0;
    }
    struct mf_texture t = {.type = MF_TEXTURE_CONSTANT, .value = {def, def, def}};
    int rc = get_rgb(p, ps, name, &t.value);
    if (rc < 0)
        return rc;
    if ((rc = mf_scene_add_texture(p->scene, &t)) < 0)
        return rc;
    *out = rc;
    return 0;
}

static int string_param(struct parser *p, struct params *ps, const char *name, char *out, size_t n)
{
    struct param *pr = find(ps, name);
    if (pr == NULL)
        return 0;
    if (strcmp(pr->type, "string") || pr->nstr != 1)
        return fail(p, pr->line, "parameter \"%s\": expected one string", name);
    snprintf(out, n, "%s", pr->strs[0]);
    return 0;
}

/* Reads an image file once per (path, encoding) and adds it to the scene. */
static int load_image(struct parser *p, int line, const char *file, const char *encoding,
                      int32_t *out)
{
    char full[4096], why[700];
    if (mf_path_resolve_inside(p->base_dir, file, p->root, full, sizeof(full)) < 0)
        return fail(p, line, "Texture: image \"%.300s\" is not one of the scene's files", file);
    enum mf_teximage_encoding enc = MF_TEXIMAGE_SRGB;
    float gamma = 1.0f;
    if (strcmp(encoding, "linear") == 0)
        enc = MF_TEXIMAGE_LINEAR;
    else if (strncmp(encoding, "gamma ", 6) == 0 && (gamma = strtof(encoding + 6, NULL)) > 0.0f)
        enc = MF_TEXIMAGE_GAMMA;
    else if (strcmp(encoding, "sRGB") != 0)
        return fail(p, line, "Texture: encoding \"%s\" is not one of sRGB, linear, gamma G",
                    encoding);
    for (size_t i = 0; i < p->image_count; i++)
        if (p->images[i].encoding == (int)enc && strcmp(p->images[i].path, full) == 0) {
            *out = p->images[i].image;
            return 0;
        }
    struct mf_teximage img;
    memset(&img, 0, sizeof(img));
    if (mf_teximage_read(full, enc, gamma, &img, why, sizeof(why)) < 0)
        return fail(p, line, "Texture: %s", why);
    struct mf_image im = {img.width, img.height, img.channels, img.pixels};
    int rc = mf_scene_add_image(p->scene, &im);
    if (rc < 0 || mf_scene_add_file(p->scene, full) < 0)
        return MF_ENOMEM;
    if (mf_array_reserve((void **)&p->images, &p->image_cap, p->image_count + 1,
                         sizeof(*p->images)) < 0)
        return MF_ENOMEM;
    struct loaded_image *li = &p->images[p->image_count++];
    snprintf(li->path, sizeof(li->path), "%s", full);
    li->encoding = (int)enc;
    li->image = rc;
    *out = rc;
    return 0;
}

static int texture_imagemap(struct parser *p, struct params *ps, int line, struct mf_texture *t)
{
    char file[2048] = "", encoding[64] = "sRGB", wrap[32] = "repeat";
    double scale = 1.0;
    int invert = 0, rc;
    if ((rc = string_param(p, ps, "filename", file, sizeof(file))) < 0 ||
        (rc = string_param(p, ps, "encoding", encoding, sizeof(encoding))) < 0 ||
        (rc = string_param(p, ps, "wrap", wrap, sizeof(wrap))) < 0 ||
        (rc = get_float(p, ps, "scale", &scale)) < 0 ||
        (rc = get_bool(p, ps, "invert", &invert)) < 0)
        return rc;
    /* Filtering changes only how the image is blurred: bilinear here. */
    find(ps, "filter");
    find(ps, "maxanisotropy");
    if (file[0] == '\0')
        return fail(p, line, "Texture \"imagemap\": needs \"string filename\"");
    t->type = MF_TEXTURE_IMAGE;
    t->scale = (float)scale;
    t->invert = invert;
    if (strcmp(wrap, "repeat") == 0)
        t->wrap = MF_WRAP_REPEAT;
    else if (strcmp(wrap, "clamp") == 0)
        t->wrap = MF_WRAP_CLAMP;
    else if (strcmp(wrap, "black") == 0)
        t->wrap = MF_WRAP_BLACK;
    else
        return fail(p, line, "Texture \"imagemap\": wrap \"%s\" is not supported yet", wrap);
    return load_image(p, line, file, encoding, &t->image);
}

static int texture_class(struct parser *p, struct params *ps, const char *cls, int is_float,
                         int line, struct mf_texture *t)
{
    double dim = 2.0;
    int rc;
    if (strcmp(cls, "imagemap") == 0)
        return texture_imagemap(p, ps, line, t);
    if (strcmp(cls, "checkerboard") == 0) {
        t->type = MF_TEXTURE_CHECKER;
        if ((rc = get_float(p, ps, "dimension", &dim)) < 0)
            return rc;
        if (dim != 2.0)
            return fail(p, line, "Texture \"checkerboard\": only \"dimension\" 2 is supported");
        if ((rc = operand(p, ps, "tex1", is_float, 1.0f, &t->a)) < 0)
            return rc;
        return operand(p, ps, "tex2", is_float, 0.0f, &t->b);
    }
    if (strcmp(cls, "scale") == 0) {
        t->type = MF_TEXTURE_SCALE;
        if ((rc = operand(p, ps, "tex", is_float, 1.0f, &t->a)) < 0)
            return rc;
        return operand(p, ps, "scale", 1, 1.0f, &t->b);
    }
    if (strcmp(cls, "mix") == 0) {
        t->type = MF_TEXTURE_MIX;
        if ((rc = operand(p, ps, "tex1", is_float, 0.0f, &t->a)) < 0 ||
            (rc = operand(p, ps, "tex2", is_float, 1.0f, &t->b)) < 0)
            return rc;
        return operand(p, ps, "amount", 1, 0.5f, &t->c);
    }
    if (strcmp(cls, "constant") == 0) {
        t->type = MF_TEXTURE_CONSTANT;
        t->value = mf_rgb(1, 1, 1);
        return get_rgb(p, ps, "value", &t->value);
    }
    return fail(p, line,
                "Texture class \"%s\" is not supported yet (imagemap, checkerboard, scale, mix "
                "and constant are)",
                cls);
}

/* Texture "name" "float"|"spectrum" "class" params... */
static int do_texture(struct parser *p, int line)
{
    char name[128], kind[32], cls[64], mapping[32] = "uv";
    int rc;
    if ((rc = expect_string(p, "Texture", name, sizeof(name))) < 0 ||
        (rc = expect_string(p, "Texture", kind, sizeof(kind))) < 0 ||
        (rc = expect_string(p, "Texture", cls, sizeof(cls))) < 0)
        return rc;
    int is_float = strcmp(kind, "float") == 0;
    if (!is_float && strcmp(kind, "spectrum") != 0)
        return fail(p, line, "Texture \"%s\": type \"%s\" is not float or spectrum", name, kind);
    struct params ps;
    if ((rc = read_params(p, &ps)) < 0) {
        params_free(&ps);
        return rc;
    }
    struct mf_texture t = {.su = 1, .sv = 1, .scale = 1, .image = -1, .a = -1, .b = -1, .c = -1};
    double su = 1, sv = 1, du = 0, dv = 0;
    if ((rc = string_param(p, &ps, "mapping", mapping, sizeof(mapping))) == 0 &&
        strcmp(mapping, "uv") != 0)
        rc = fail(p, line, "Texture \"%s\": mapping \"%s\" is not supported yet (uv is)", name,
                  mapping);
    if (rc == 0 && (rc = get_float(p, &ps, "uscale", &su)) == 0 &&
        (rc = get_float(p, &ps, "vscale", &sv)) == 0 &&
        (rc = get_float(p, &ps, "udelta", &du)) == 0 &&
        (rc = get_float(p, &ps, "vdelta", &dv)) == 0)
        rc = texture_class(p, &ps, cls, is_float, line, &t);
    if (rc == 0)
        warn_unused(p, &ps, "Texture");
    params_free(&ps);
    if (rc < 0)
        return rc;
    t.su = (float)su;
    t.sv = (float)sv;
    t.du = (float)du;
    t.dv = (float)dv;
    if ((rc = mf_scene_add_texture(p->scene, &t)) < 0)
        return rc;
    if (mf_array_reserve((void **)&p->textures, &p->texture_cap, p->texture_count + 1,
                         sizeof(*p->textures)) < 0)
        return MF_ENOMEM;
    struct named_texture *nt = &p->textures[p->texture_count++];
    snprintf(nt->name, sizeof(nt->name), "%s", name);
    nt->is_float = is_float;
    nt->texture = rc;
    return 0;
}

static int do_material(struct parser *p, int line, int named)
{
    char name[128] = "", type[64];
    int rc;
    if (named && (rc = expect_string(p, "MakeNamedMaterial", name, sizeof(name))) < 0)
        return rc;
    if (!named && (rc = expect_string(p, "Material", type, sizeof(type))) < 0)
        return rc;
    struct params ps;
    if ((rc = read_params(p, &ps)) < 0) {
        params_free(&ps);
        return rc;
    }
    if (named) {
        struct param *t = find(&ps, "type");
        if (t == NULL || t->nstr != 1) {
            params_free(&ps);
            return fail(p, line, "MakeNamedMaterial \"%s\": needs \"string type\"", name);
        }
        snprintf(type, sizeof(type), "%s", t->strs[0]);
    }
    int idx = 0;
    rc = add_material(p, &ps, type, line, &idx);
    params_free(&ps);
    if (rc < 0)
        return rc;
    if (!named) {
        p->gs.material = idx;
        return 0;
    }
    if (mf_array_reserve((void **)&p->names, &p->name_cap, p->name_count + 1, sizeof(*p->names)) <
        0)
        return MF_ENOMEM;
    snprintf(p->names[p->name_count].name, sizeof(p->names[0].name), "%s", name);
    p->names[p->name_count++].material = idx;
    return mf_scene_name_material(p->scene, (size_t)idx, name);
}

static int do_named_material(struct parser *p, int line)
{
    char name[128];
    int rc = expect_string(p, "NamedMaterial", name, sizeof(name));
    if (rc < 0)
        return rc;
    for (size_t i = p->name_count; i-- > 0;)
        if (strcmp(p->names[i].name, name) == 0) {
            p->gs.material = p->names[i].material;
            return 0;
        }
    return fail(p, line, "NamedMaterial \"%s\": no such material was made", name);
}

static double det3(const struct mf_transform *t)
{
    const double(*m)[4] = t->m;
    return m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1]) -
           m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0]) +
           m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0]);
}

static const struct mf_emission *current_emission(const struct parser *p)
{
    return p->gs.has_area ? &p->gs.area : NULL;
}

/* Orients each triangle as pbrt-v4 does: facing its shading normals when
 * the mesh has them (then the geometric normal follows the shading one),
 * else flipped by ReverseOrientation and by a handedness-swapping
 * transform. Normals are already in world space. */
static void orient(struct parser *p, const struct mf_v3 *pos, uint32_t *idx, size_t nt,
                   const struct mf_v3 *normals)
{
    int flip = p->gs.reverse ^ (det3(&p->gs.ctm) < 0.0);
    for (size_t i = 0; i < nt; i++) {
        uint32_t *t = idx + 3 * i;
        int f = flip;
        if (normals) {
            struct mf_v3 ng =
                mf_v3_cross(mf_v3_sub(pos[t[1]], pos[t[0]]), mf_v3_sub(pos[t[2]], pos[t[0]]));
            struct mf_v3 n = mf_v3_add(mf_v3_add(normals[t[0]], normals[t[1]]), normals[t[2]]);
            f = mf_v3_dot(ng, n) < 0.0f;
        }
        if (f) {
            uint32_t tmp = t[1];
            t[1] = t[2];
            t[2] = tmp;
        }
    }
}

/* Object-space normals to world space (by the inverse transpose), unit
 * length; a zero or non-finite normal stays zero (no shading normal). */
static int transform_normals(struct parser *p, int line, struct mf_v3 *n, size_t nv)
{
    struct mf_transform inv;
    if (!mf_transform_inverse(&p->gs.ctm, &inv))
        return fail(p, line, "Shape: the transform is singular");
    for (size_t i = 0; i < nv; i++) {
        double w[3];
        for (int c = 0; c < 3; c++)
            w[c] = inv.m[0][c] * (double)n[i].x + inv.m[1][c] * (double)n[i].y +
                   inv.m[2][c] * (double)n[i].z;
        struct mf_v3 v = mf_v3((float)w[0], (float)w[1], (float)w[2]);
        float len = mf_v3_length(v);
        n[i] = len > 0.0f && isfinite(len) ? mf_v3_scale(v, 1.0f / len) : mf_v3(0, 0, 0);
    }
    return 0;
}

/* Adds a mesh in object space; transforms positions and normals (both
 * changed in place). normals and uvs may be NULL. */
static int add_mesh(struct parser *p, int line, struct mf_v3 *pos, size_t nv, uint32_t *idx,
                    size_t nt, struct mf_v3 *normals, const float *uvs)
{
    for (size_t i = 0; i < nv; i++) {
        pos[i] = mf_transform_point(&p->gs.ctm, pos[i]);
        if (!mf_v3_is_finite(pos[i]))
            return fail(p, line, "Shape: the transform makes vertex %zu non-finite", i);
    }
    int rc;
    if (normals && (rc = transform_normals(p, line, normals, nv)) < 0)
        return rc;
    orient(p, pos, idx, nt, normals);
    size_t before = p->scene->degenerate_dropped;
    struct mf_scene_mesh m = {.positions = pos,
                              .normals = normals,
                              .uvs = uvs,
                              .vertex_count = nv,
                              .indices = idx,
                              .triangle_count = nt};
    rc = mf_scene_add_mesh(p->scene, &m, (uint32_t)p->gs.material, current_emission(p));
    if (rc == MF_EINVAL)
        return fail(p, line, "Shape: a vertex index is out of range");
    if (p->scene->degenerate_dropped > before)
        mf_log_warn("%s:%d: %zu zero-area triangles left out", p->file, line,
                    p->scene->degenerate_dropped - before);
    return rc;
}

/* "normal N" and "point2 uv" of a trianglemesh as floats (NULL if absent). */
static int mesh_attributes(struct parser *p, struct params *ps, int line, size_t nv,
                           struct mf_v3 **normals, float **uvs)
{
    struct param *N = find(ps, "N"), *UV = find(ps, "uv");
    if (UV == NULL)
        UV = find(ps, "st");
    *normals = NULL;
    *uvs = NULL;
    if (N && N->count != 3 * nv)
        return fail(p, line, "Shape \"trianglemesh\": \"normal N\" needs one normal a vertex");
    if (UV && UV->count != 2 * nv)
        return fail(p, line, "Shape \"trianglemesh\": \"point2 uv\" needs one pair a vertex");
    if (N && (*normals = malloc(nv * sizeof(**normals))) == NULL)
        return MF_ENOMEM;
    if (UV && (*uvs = malloc(2 * nv * sizeof(**uvs))) == NULL)
        return MF_ENOMEM;
    for (size_t i = 0; N && i < nv; i++)
        (*normals)[i] =
            mf_v3((float)N->nums[3 * i], (float)N->nums[3 * i + 1], (float)N->nums[3 * i + 2]);
    for (size_t i = 0; UV && i < 2 * nv; i++)
        (*uvs)[i] = (float)UV->nums[i];
    return 0;
}

static int shape_trianglemesh(struct parser *p, struct params *ps, int line)
{
    struct param *P = find(ps, "P"), *I = find(ps, "indices");
    if (P == NULL || P->count == 0 || P->count % 3)
        return fail(p, line, "Shape \"trianglemesh\": needs \"point3 P\" with 3 numbers a vertex");
    size_t nv = P->count / 3;
    if (I == NULL && nv != 3)
        return fail(p, line, "Shape \"trianglemesh\": needs \"integer indices\"");
    size_t nt = I ? I->count / 3 : 1;
    if (I && I->count % 3)
        return fail(p, line, "Shape \"trianglemesh\": indices must come in threes");
    struct mf_v3 *normals = NULL;
    float *uvs = NULL;
    int rc = mesh_attributes(p, ps, line, nv, &normals, &uvs);
    struct mf_v3 *pos = malloc(nv * sizeof(*pos));
    uint32_t *idx = malloc(nt * 3 * sizeof(*idx));
    if (rc == 0 && (pos == NULL || idx == NULL))
        rc = MF_ENOMEM;
    for (size_t i = 0; rc == 0 && i < nv; i++)
        pos[i] = mf_v3((float)P->nums[3 * i], (float)P->nums[3 * i + 1], (float)P->nums[3 * i + 2]);
    for (size_t i = 0; rc == 0 && i < 3 * nt; i++) {
        double v = I ? I->nums[i] : (double)i;
        if (!(v >= 0 && v < (double)nv))
            rc = fail(p, line, "Shape \"trianglemesh\": index %g out of range", v);
        else
            idx[i] = (uint32_t)v;
    }
    if (rc == 0)
        rc = add_mesh(p, line, pos, nv, idx, nt, normals, uvs);
    free(pos);
    free(idx);
    free(normals);
    free(uvs);
    return rc;
}

static int shape_plymesh(struct parser *p, struct params *ps, int line)
{
    struct param *f = find(ps, "filename");
    if (f == NULL || f->nstr != 1)
        return fail(p, line, "Shape \"plymesh\": needs \"string filename\"");
    if (find(ps, "displacement"))
        return fail(p, line, "Shape \"plymesh\": displacement is not supported yet");
    char full[4096], why[600];
    if (mf_path_resolve_inside(p->base_dir, f->strs[0], p->root, full, sizeof(full)) < 0)
        return fail(p, line, "Shape \"plymesh\": \"%.300s\" is not one of the scene's files",
                    f->strs[0]);
    struct mf_mesh m;
    if (mf_mesh_import(&m, full, why, sizeof(why)) < 0)
        return fail(p, line, "Shape \"plymesh\": %s", why);
    if (mf_scene_add_file(p->scene, full) < 0) {
        mf_mesh_close(&m);
        return fail(p, line, "out of memory");
    }
    int rc = add_mesh(p, line, m.positions, m.vertex_count, m.indices, m.triangle_count, m.normals,
                      m.uvs);
    mf_mesh_close(&m);
    return rc;
}

static int shape_sphere(struct parser *p, struct params *ps, int line)
{
    double r = 1.0, zmin = -1e30, zmax = 1e30, phimax = 360.0, scale;
    int rc;
    if ((rc = get_float(p, ps, "radius", &r)) < 0 || (rc = get_float(p, ps, "zmin", &zmin)) < 0 ||
        (rc = get_float(p, ps, "zmax", &zmax)) < 0 ||
        (rc = get_float(p, ps, "phimax", &phimax)) < 0)
        return rc;
    if (zmin > -r || zmax < r || phimax < 360.0)
        return fail(p, line,
                    "Shape \"sphere\": partial spheres (zmin, zmax, phimax) are not "
                    "supported");
    if (!(r > 0.0))
        return fail(p, line, "Shape \"sphere\": the radius must be positive");
    if (!mf_transform_uniform_scale(&p->gs.ctm, &scale))
        return fail(p, line, "Shape \"sphere\": only rotations, translations and uniform scales");
    if (p->gs.has_area && (p->gs.reverse ^ (det3(&p->gs.ctm) < 0.0)))
        return fail(p, line, "Shape \"sphere\": inward-facing sphere lights are not supported");
    struct mf_v3 c = mf_transform_point(&p->gs.ctm, mf_v3(0, 0, 0));
    rc = mf_scene_add_sphere(p->scene, c, (float)(r * scale), (uint32_t)p->gs.material,
                             current_emission(p));
    return rc == MF_EINVAL ? fail(p, line, "Shape \"sphere\": degenerate after the transform") : rc;
}

/* A disk (or annulus) in the z = height plane, normal +z, as a fan of
 * DISK_SEGMENTS triangles: its area is short of the circle's by
 * (2 pi / N)^2 / 6 = 2.5e-5 (relative), below any render's noise. UVs are
 * pbrt-v4's: u = phi / phimax, v = (radius - r) / (radius - innerradius). */
#define DISK_SEGMENTS 512

static int shape_disk(struct parser *p, struct params *ps, int line)
{
    double h = 0.0, r = 1.0, ri = 0.0, phimax = 360.0;
    int rc;
    if ((rc = get_float(p, ps, "height", &h)) < 0 || (rc = get_float(p, ps, "radius", &r)) < 0 ||
        (rc = get_float(p, ps, "innerradius", &ri)) < 0 ||
        (rc = get_float(p, ps, "phimax", &phimax)) < 0)
        return rc;
    if (!(r > 0.0) || !(ri >= 0.0) || !(ri < r) || !(phimax > 0.0 && phimax <= 360.0))
        return fail(p, line,
                    "Shape \"disk\": needs 0 <= innerradius < radius and 0 < phimax <= 360");
    int n = (int)ceil(DISK_SEGMENTS * phimax / 360.0);
    size_t nv = 2 * (size_t)(n + 1), nt = 2 * (size_t)n;
    struct mf_v3 *pos = malloc(nv * sizeof(*pos)), *nrm = malloc(nv * sizeof(*nrm));
    float *uv = malloc(2 * nv * sizeof(*uv));
    uint32_t *idx = malloc(3 * nt * sizeof(*idx));
    rc = pos && nrm && uv && idx ? 0 : MF_ENOMEM;
    for (int i = 0; rc == 0 && i <= n; i++) {
        double phi = phimax * M_PI / 180.0 * i / n;
        for (int k = 0; k < 2; k++) {
            double rr = k == 0 ? r : ri;
            size_t v = 2 * (size_t)i + (size_t)k;
            pos[v] = mf_v3((float)(rr * cos(phi)), (float)(rr * sin(phi)), (float)h);
            nrm[v] = mf_v3(0, 0, 1);
            uv[2 * v] = (float)i / (float)n;
            uv[2 * v + 1] = (float)((r - rr) / (r - ri));
        }
    }
    /* Each segment is a quad between the rims, counter-clockwise seen from
     * +z; for a full disk only its outer half (the inner one has no area). */
    size_t t = 0;
    for (int i = 0; rc == 0 && i < n; i++) {
        uint32_t o0 = (uint32_t)(2 * i), i0 = o0 + 1, o1 = o0 + 2, i1 = o0 + 3;
        uint32_t tri[6] = {o0, o1, i1, o0, i1, i0};
        int count = ri > 0.0 ? 6 : 3;
        for (int k = 0; k < count; k++)
            idx[t++] = tri[k];
    }
    if (rc == 0)
        rc = add_mesh(p, line, pos, nv, idx, t / 3, nrm, uv);
    free(pos);
    free(nrm);
    free(uv);
    free(idx);
    return rc;
}

/* pbrt-v4's "alpha": a constant 1 changes nothing and a constant 0 hides
 * the shape; a texture would need cut-outs. Returns 1 to skip the shape. */
static int shape_alpha(struct parser *p, struct params *ps, int line)
{
    struct param *a = find(ps, "alpha");
    if (a == NULL)
        return 0;
    if (strcmp(a->type, "float") == 0 && a->count == 1 && (a->nums[0] == 1.0 || a->nums[0] == 0.0))
        return a->nums[0] == 0.0;
    return fail(p, line, "Shape: alpha cut-outs (\"%s alpha\") are not supported yet", a->type);
}

static int do_shape(struct parser *p, int line)
{
    char type[64];
    struct params ps;
    int rc = read_typed(p, "Shape", type, sizeof(type), &ps);
    if (rc < 0)
        return rc;
    if ((rc = shape_alpha(p, &ps, line)) != 0) {
        params_free(&ps);
        return rc < 0 ? rc : 0;
    }
    if (strcmp(type, "trianglemesh") == 0)
        rc = shape_trianglemesh(p, &ps, line);
    else if (strcmp(type, "plymesh") == 0)
        rc = shape_plymesh(p, &ps, line);
    else if (strcmp(type, "sphere") == 0)
        rc = shape_sphere(p, &ps, line);
    else if (strcmp(type, "disk") == 0)
        rc = shape_disk(p, &ps, line);
    else
        rc = fail(p, line,
                  "Shape \"%s\" is not supported yet (trianglemesh, plymesh, sphere and disk "
                  "are)",
                  type);
    if (rc == 0)
        warn_unused(p, &ps, "Shape");
    params_free(&ps);
    return rc;
}

static int do_area_light(struct parser *p, int line)
{
    char type[64];
    struct params ps;
    int rc = read_typed(p, "AreaLightSource", type, sizeof(type), &ps);
    if (rc < 0)
        return rc;
    if (strcmp(type, "diffuse") != 0) {
        params_free(&ps);
        return fail(p, line, "AreaLightSource \"%s\" is not supported yet (\"diffuse\" is)", type);
    }
    struct mf_rgb l = mf_rgb(1, 1, 1);
    double scale = 1.0;
    int two = 0;
    if (find(&ps, "power") || find(&ps, "filename"))
        rc = fail(p, line, "AreaLightSource: \"power\" and image emission are not supported");
    if (rc == 0 && (rc = get_rgb(p, &ps, "L", &l)) == 0 &&
        (rc = get_float(p, &ps, "scale", &scale)) == 0 &&
        (rc = get_bool(p, &ps, "twosided", &two)) == 0)
        warn_unused(p, &ps, "AreaLightSource");
    params_free(&ps);
    if (rc < 0)
        return rc;
    p->gs.has_area = 1;
    p->gs.area.radiance = mf_rgb_scale(l, (float)scale);
    p->gs.area.two_sided = two;
    if (!(l.r >= 0 && l.g >= 0 && l.b >= 0 && scale >= 0))
        return fail(p, line, "AreaLightSource: radiance must not be negative");
    return 0;
}

static int do_light(struct parser *p, int line)
{
    char type[64];
    struct params ps;
    int rc = read_typed(p, "LightSource", type, sizeof(type), &ps);
    if (rc < 0)
        return rc;
    if (strcmp(type, "point") != 0) {
        params_free(&ps);
        return fail(p, line, "LightSource \"%s\" is not supported (\"point\" is)", type);
    }
    struct mf_rgb in = mf_rgb(1, 1, 1);
    double scale = 1.0, from[3] = {0, 0, 0};
    struct param *f = find(&ps, "from");
    if (f && f->count == 3)
        memcpy(from, f->nums, sizeof(from));
    else if (f)
        rc = fail(p, line, "LightSource \"point\": \"point3 from\" needs three numbers");
    if (rc == 0 && find(&ps, "power"))
        rc = fail(p, line, "LightSource \"point\": \"power\" is not supported; give \"I\"");
    if (rc == 0 && (rc = get_rgb(p, &ps, "I", &in)) == 0 &&
        (rc = get_float(p, &ps, "scale", &scale)) == 0)
        warn_unused(p, &ps, "LightSource");
    params_free(&ps);
    if (rc < 0)
        return rc;
    struct mf_v3 at =
        mf_transform_point(&p->gs.ctm, mf_v3((float)from[0], (float)from[1], (float)from[2]));
    return mf_scene_add_point_light(p->scene, at, mf_rgb_scale(in, (float)scale));
}

/* Camera, Film and Integrator: the settings this renderer has. */
static int do_setting(struct parser *p, const char *directive, int line)
{
    char type[64];
    struct params ps;
    int rc = read_typed(p, directive, type, sizeof(type), &ps);
    if (rc < 0)
        return rc;
    double v;
    if (strcmp(directive, "Camera") == 0) {
        if (strcmp(type, "perspective") != 0)
            rc = fail(p, line, "Camera \"%s\" is not supported yet (\"perspective\" is)", type);
        double lens = 0.0;
        p->fov = 90.0;
        if (rc == 0 && (rc = get_float(p, &ps, "fov", &p->fov)) == 0 &&
            (rc = get_float(p, &ps, "lensradius", &lens)) == 0 && lens > 0.0)
            rc = fail(p, line, "Camera: depth of field (lensradius) is not supported yet");
        if (rc == 0 && (find(&ps, "screenwindow") || find(&ps, "frameaspectratio")))
            rc = fail(p, line, "Camera: screenwindow and frameaspectratio are not supported");
        find(&ps, "focaldistance");
        p->world_to_camera = p->gs.ctm;
        p->have_camera = 1;
    } else if (strcmp(directive, "Film") == 0) {
        if (find(&ps, "cropwindow") || find(&ps, "pixelbounds"))
            rc = fail(p, line, "Film: crop windows are not supported");
        find(&ps, "filename");
        if (rc == 0 && (v = p->width, rc = get_float(p, &ps, "xresolution", &v)) == 0)
            p->width = (int)v;
        if (rc == 0 && (v = p->height, rc = get_float(p, &ps, "yresolution", &v)) == 0)
            p->height = (int)v;
        if (rc == 0 && (p->width <= 0 || p->height <= 0 || p->width > 32768 || p->height > 32768))
            rc = fail(p, line, "Film: resolution out of range");
    } else {
        v = 5;
        if ((rc = get_float(p, &ps, "maxdepth", &v)) == 0) {
            if (v < 0 || v > 4096)
                rc = fail(p, line, "Integrator: maxdepth must be between 0 and 4096");
            p->scene->integrator.max_depth = (int)v;
        }
    }
    if (rc == 0)
        warn_unused(p, &ps, directive);
    params_free(&ps);
    return rc;
}

/* Directives whose effect this renderer does not need: skipped with a
 * warning (they change noise, not the expected image). */
static int do_skip(struct parser *p, const char *directive, int line)
{
    char type[128];
    struct params ps;
    int rc = read_typed(p, directive, type, sizeof(type), &ps);
    if (rc == 0)
        params_free(&ps);
    if (rc == 0)
        mf_log_warn("%s:%d: %s \"%s\" ignored (metrofarm chooses its own)", p->file, line,
                    directive, type);
    return rc;
}

static int directive(struct parser *p, const struct token *t)
{
    int line = t->line;
    char name[64];
    snprintf(name, sizeof(name), "%.*s", (int)(t->len < 63 ? t->len : 63), t->s);
    double v[4];
    int rc;
    if (strcmp(name, "Transform") == 0 || strcmp(name, "ConcatTransform") == 0)
        return do_transform(p, line, name[0] == 'C');
    if (strcmp(name, "Translate") == 0 || strcmp(name, "Scale") == 0) {
        if ((rc = read_numbers(p, name, v, 3)) < 0)
            return rc;
        apply(p, name[0] == 'T' ? mf_transform_translate(v[0], v[1], v[2])
                                : mf_transform_scale(v[0], v[1], v[2]));
        return 0;
    }
    if (strcmp(name, "Rotate") == 0) {
        if ((rc = read_numbers(p, name, v, 4)) < 0)
            return rc;
        if (v[1] == 0 && v[2] == 0 && v[3] == 0)
            return fail(p, line, "Rotate: the axis must not be zero");
        apply(p, mf_transform_rotate(v[0], mf_v3((float)v[1], (float)v[2], (float)v[3])));
        return 0;
    }
    if (strcmp(name, "LookAt") == 0)
        return do_lookat(p, line);
    if (strcmp(name, "Identity") == 0) {
        p->gs.ctm = mf_transform_identity();
        return 0;
    }
    if (strcmp(name, "WorldBegin") == 0) {
        p->gs.ctm = mf_transform_identity();
        return 0;
    }
    if (strcmp(name, "AttributeBegin") == 0 || strcmp(name, "TransformBegin") == 0) {
        if (p->depth == 64)
            return fail(p, line, "%s: nested more than 64 deep", name);
        p->stack[p->depth++] = p->gs;
        return 0;
    }
    if (strcmp(name, "AttributeEnd") == 0 || strcmp(name, "TransformEnd") == 0) {
        if (p->depth == 0)
            return fail(p, line, "%s without a matching begin", name);
        struct gstate saved = p->stack[--p->depth];
        if (name[0] == 'T')
            p->gs.ctm = saved.ctm;
        else
            p->gs = saved;
        return 0;
    }
    if (strcmp(name, "ReverseOrientation") == 0) {
        p->gs.reverse = !p->gs.reverse;
        return 0;
    }
    if (strcmp(name, "Camera") == 0 || strcmp(name, "Film") == 0 || strcmp(name, "Integrator") == 0)
        return do_setting(p, name, line);
    if (strcmp(name, "Sampler") == 0 || strcmp(name, "PixelFilter") == 0 ||
        strcmp(name, "ColorSpace") == 0 || strcmp(name, "Accelerator") == 0)
        return do_skip(p, name, line);
    if (strcmp(name, "MakeNamedMaterial") == 0 || strcmp(name, "Material") == 0)
        return do_material(p, line, name[0] == 'M' && name[1] == 'a' && name[2] == 'k');
    if (strcmp(name, "NamedMaterial") == 0)
        return do_named_material(p, line);
    if (strcmp(name, "Texture") == 0)
        return do_texture(p, line);
    if (strcmp(name, "Shape") == 0)
        return do_shape(p, line);
    if (strcmp(name, "AreaLightSource") == 0)
        return do_area_light(p, line);
    if (strcmp(name, "LightSource") == 0)
        return do_light(p, line);
    return fail(p, line, "directive %s is not supported yet", name);
}

static int finish_camera(struct parser *p)
{
    if (!p->have_camera) {
        p->world_to_camera = mf_transform_identity();
        p->fov = 90.0;
    }
    struct mf_transform c2w;
    if (!mf_transform_inverse(&p->world_to_camera, &c2w))
        return fail(p, 1, "Camera: the camera transform is singular");
    struct mf_v3 pos = mf_transform_point(&c2w, mf_v3(0, 0, 0));
    struct mf_v3 right = mf_v3_normalize(mf_transform_vector(&c2w, mf_v3(1, 0, 0)));
    struct mf_v3 up = mf_v3_normalize(mf_transform_vector(&c2w, mf_v3(0, 1, 0)));
    struct mf_v3 fwd = mf_v3_normalize(mf_transform_vector(&c2w, mf_v3(0, 0, 1)));
    /* pbrt's fov spans the shorter image axis; ours is vertical. */
    double fov = p->fov;
    if (p->width < p->height)
        fov = 2.0 * atan(tan(fov * M_PI / 360.0) * p->height / p->width) * 180.0 / M_PI;
    if (mf_camera_init_frame(&p->scene->camera, pos, right, up, fwd, (float)fov, p->width,
                             p->height) < 0)
        return fail(p, 1, "Camera: degenerate camera (fov %g)", fov);
    return 0;
}

static int parse_all(struct parser *p)
{
    for (;;) {
        struct token t;
        next(p, &t);
        if (t.kind == T_EOF)
            break;
        if (t.kind != T_IDENT)
            return fail(p, t.line, "expected a directive, found '%.*s'", (int)t.len, t.s);
        int rc = directive(p, &t);
        if (rc < 0)
            return rc;
    }
    if (p->depth != 0)
        return fail(p, p->line, "AttributeBegin without AttributeEnd at the end of the file");
    int rc = finish_camera(p);
    if (rc < 0)
        return rc;
    char why[400];
    if ((rc = mf_scene_finalize(p->scene, why, sizeof(why))) < 0)
        return rc == MF_ESCENE ? fail(p, p->line, "%s", why) : rc;
    if (p->scene->light_count == 0)
        mf_log_warn("%s: the scene has no emitters; the image will be black", p->file);
    return 0;
}

static int parse_text(struct mf_scene **out, const char *text, const char *name,
                      const char *base_dir, const char *root, char *err, size_t err_size)
{
    struct parser p;
    memset(&p, 0, sizeof(p));
    p.file = name;
    p.base_dir = base_dir;
    p.root = root;
    p.p = text;
    p.line = 1;
    p.err = err;
    p.err_size = err_size;
    p.width = 1280;
    p.height = 720;
    int rc = mf_scene_create(&p.scene);
    if (rc < 0)
        return rc;
    p.scene->integrator.max_depth = 5;
    p.gs.ctm = mf_transform_identity();
    struct mf_material def;
    mf_material_init(&def, MF_MATERIAL_DIFFUSE);
    def.albedo = mf_rgb(0.5f, 0.5f, 0.5f);
    p.gs.material = mf_scene_add_material(p.scene, &def);
    rc = p.gs.material < 0 ? p.gs.material : parse_all(&p);
    free(p.names);
    free(p.textures);
    free(p.images);
    if (rc < 0) {
        if (rc == MF_ENOMEM)
            snprintf(err, err_size, "%s: out of memory", name);
        mf_scene_destroy(p.scene);
        return rc;
    }
    *out = p.scene;
    return 0;
}

int mf_scene_pbrt_parse(struct mf_scene **out, const char *text, const char *name,
                        const char *base_dir, char *err, size_t err_size)
{
    return parse_text(out, text, name, base_dir, NULL, err, err_size);
}

int mf_scene_pbrt_load(struct mf_scene **out, const char *path, char *err, size_t err_size)
{
    return mf_scene_pbrt_load_in(out, path, NULL, err, err_size);
}

int mf_scene_pbrt_load_in(struct mf_scene **out, const char *path, const char *root, char *err,
                          size_t err_size)
{
    FILE *f = fopen(path, "rb");
    if (f == NULL) {
        snprintf(err, err_size, "%s: cannot open the file", path);
        return MF_ESCENE;
    }
    fseek(f, 0, SEEK_END);
    long n = ftell(f);
    fseek(f, 0, SEEK_SET);
    if (n < 0 || n > (1L << 30)) {
        fclose(f);
        snprintf(err, err_size, "%s: cannot read the file", path);
        return MF_ESCENE;
    }
    char *text = malloc((size_t)n + 1);
    if (text == NULL) {
        fclose(f);
        return MF_ENOMEM;
    }
    size_t got = fread(text, 1, (size_t)n, f);
    fclose(f);
    text[got] = '\0';
    if (memchr(text, '\0', got) != NULL) {
        free(text);
        snprintf(err, err_size, "%s: binary data in a pbrt text file", path);
        return MF_ESCENE;
    }
    char dir[4096];
    mf_path_dirname(path, dir, sizeof(dir));
    int rc = parse_text(out, text, path, dir, root, err, err_size);
    free(text);
    return rc;
}
