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
#include "render/pbrt_parse.h"
#include "render/spectra.h"

int mf_pbrt_fail(struct mf_pbrt_parser *p, int line, const char *fmt, ...)
{
    char msg[600];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(msg, sizeof(msg), fmt, ap);
    va_end(ap);
    snprintf(p->err, p->err_size, "%s:%d: %s", p->file, line, msg);
    return MF_ESCENE;
}

static void lex(struct mf_pbrt_parser *p, struct mf_pbrt_token *t)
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
        t->kind = MF_PBRT_T_EOF;
        t->len = 0;
    } else if (c == '[' || c == ']') {
        t->kind = c == '[' ? MF_PBRT_T_LBRACK : MF_PBRT_T_RBRACK;
        t->len = 1;
        p->p++;
    } else if (c == '"') {
        const char *e = strchr(p->p + 1, '"');
        const char *nl = strchr(p->p + 1, '\n');
        if (e == NULL || (nl && nl < e)) {
            t->kind = MF_PBRT_T_BAD;
            t->len = 1;
            p->p++;
            return;
        }
        t->kind = MF_PBRT_T_STRING;
        t->s = p->p + 1;
        t->len = (size_t)(e - p->p - 1);
        p->p = e + 1;
    } else if (isdigit((unsigned char)c) || c == '-' || c == '+' || c == '.') {
        char *end;
        t->num = strtod(p->p, &end);
        t->kind = end == p->p ? MF_PBRT_T_BAD : MF_PBRT_T_NUMBER;
        t->len = end == p->p ? 1 : (size_t)(end - p->p);
        p->p += t->len;
    } else if (isalpha((unsigned char)c) || c == '_') {
        const char *q = p->p;
        while (isalnum((unsigned char)*q) || *q == '_')
            q++;
        t->kind = MF_PBRT_T_IDENT;
        t->len = (size_t)(q - p->p);
        p->p = q;
    } else {
        t->kind = MF_PBRT_T_BAD;
        t->len = 1;
        p->p++;
    }
}

static void next(struct mf_pbrt_parser *p, struct mf_pbrt_token *t)
{
    if (p->have_look) {
        *t = p->look;
        p->have_look = 0;
    } else {
        lex(p, t);
    }
}

static struct mf_pbrt_token *peek(struct mf_pbrt_parser *p)
{
    if (!p->have_look) {
        lex(p, &p->look);
        p->have_look = 1;
    }
    return &p->look;
}

int mf_pbrt_expect_string(struct mf_pbrt_parser *p, const char *what, char *out, size_t n)
{
    struct mf_pbrt_token t;
    next(p, &t);
    if (t.kind != MF_PBRT_T_STRING)
        return mf_pbrt_fail(p, t.line, "%s: expected a quoted string", what);
    snprintf(out, n, "%.*s", (int)t.len, t.s);
    return 0;
}

static int read_numbers(struct mf_pbrt_parser *p, const char *what, double *out, int n)
{
    struct mf_pbrt_token t;
    int bracket = peek(p)->kind == MF_PBRT_T_LBRACK;
    if (bracket)
        next(p, &t);
    for (int i = 0; i < n; i++) {
        next(p, &t);
        if (t.kind != MF_PBRT_T_NUMBER)
            return mf_pbrt_fail(p, t.line, "%s: expected %d numbers", what, n);
        out[i] = t.num;
    }
    if (bracket) {
        next(p, &t);
        if (t.kind != MF_PBRT_T_RBRACK)
            return mf_pbrt_fail(p, t.line, "%s: expected ']' after %d numbers", what, n);
    }
    return 0;
}

void mf_pbrt_params_free(struct mf_pbrt_params *ps)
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

static int push_value(struct mf_pbrt_parser *p, struct mf_pbrt_param *pr,
                      const struct mf_pbrt_token *t)
{
    if (t->kind == MF_PBRT_T_NUMBER) {
        /* Doubling: a mesh's "point3 P" can hold millions of numbers. */
        if (mf_array_reserve((void **)&pr->nums, &pr->nums_cap, pr->count + 1, sizeof(*pr->nums)) <
            0)
            return MF_ENOMEM;
        pr->nums[pr->count++] = t->num;
        return 0;
    }
    if (t->kind == MF_PBRT_T_STRING || t->kind == MF_PBRT_T_IDENT) {
        if (mf_array_reserve((void **)&pr->strs, &pr->strs_cap, pr->nstr + 1, sizeof(*pr->strs)) <
            0)
            return MF_ENOMEM;
        pr->strs[pr->nstr] = strndup(t->s, t->len);
        if (pr->strs[pr->nstr] == NULL)
            return MF_ENOMEM;
        pr->nstr++;
        return 0;
    }
    return mf_pbrt_fail(p, t->line, "parameter \"%s %s\": unexpected token", pr->type, pr->name);
}

/* Reads "type name" value pairs until the next directive. */
int mf_pbrt_read_params(struct mf_pbrt_parser *p, struct mf_pbrt_params *ps)
{
    ps->p = NULL;
    ps->count = ps->cap = 0;
    while (peek(p)->kind == MF_PBRT_T_STRING) {
        struct mf_pbrt_token t;
        next(p, &t);
        struct mf_pbrt_param pr;
        memset(&pr, 0, sizeof(pr));
        pr.line = t.line;
        char decl[128];
        snprintf(decl, sizeof(decl), "%.*s", (int)t.len, t.s);
        if (sscanf(decl, "%23s %63s", pr.type, pr.name) != 2)
            return mf_pbrt_fail(p, t.line, "parameter \"%s\": expected \"type name\"", decl);
        if (mf_array_reserve((void **)&ps->p, &ps->cap, ps->count + 1, sizeof(*ps->p)) < 0)
            return MF_ENOMEM;
        ps->p[ps->count] = pr;
        struct mf_pbrt_param *cur = &ps->p[ps->count++];
        next(p, &t);
        int rc = 0;
        if (t.kind == MF_PBRT_T_LBRACK) {
            for (;;) {
                next(p, &t);
                if (t.kind == MF_PBRT_T_RBRACK)
                    break;
                if (t.kind == MF_PBRT_T_EOF)
                    return mf_pbrt_fail(p, t.line, "parameter \"%s\": missing ']'", decl);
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
int mf_pbrt_read_typed(struct mf_pbrt_parser *p, const char *directive, char *type,
                       size_t type_size, struct mf_pbrt_params *ps)
{
    int rc = mf_pbrt_expect_string(p, directive, type, type_size);
    if (rc < 0) {
        ps->p = NULL;
        ps->count = ps->cap = 0;
        return rc;
    }
    if ((rc = mf_pbrt_read_params(p, ps)) < 0)
        mf_pbrt_params_free(ps);
    return rc;
}

struct mf_pbrt_param *mf_pbrt_find(struct mf_pbrt_params *ps, const char *name)
{
    for (size_t i = 0; i < ps->count; i++)
        if (strcmp(ps->p[i].name, name) == 0) {
            ps->p[i].used = 1;
            return &ps->p[i];
        }
    return NULL;
}

int mf_pbrt_float(struct mf_pbrt_parser *p, struct mf_pbrt_params *ps, const char *name, double *v)
{
    struct mf_pbrt_param *pr = mf_pbrt_find(ps, name);
    if (pr == NULL)
        return 0;
    if ((strcmp(pr->type, "float") && strcmp(pr->type, "integer")) || pr->count != 1)
        return mf_pbrt_fail(p, pr->line, "parameter \"%s\": expected one float", name);
    *v = pr->nums[0];
    return 0;
}

int mf_pbrt_bool(struct mf_pbrt_parser *p, struct mf_pbrt_params *ps, const char *name, int *v)
{
    struct mf_pbrt_param *pr = mf_pbrt_find(ps, name);
    if (pr == NULL)
        return 0;
    if (strcmp(pr->type, "bool") || pr->nstr != 1 ||
        (strcmp(pr->strs[0], "true") && strcmp(pr->strs[0], "false")))
        return mf_pbrt_fail(p, pr->line, "parameter \"%s\": expected true or false", name);
    *v = strcmp(pr->strs[0], "true") == 0;
    return 0;
}

/* An RGB parameter; one float is grey. Spectra are not supported. */
int mf_pbrt_rgb(struct mf_pbrt_parser *p, struct mf_pbrt_params *ps, const char *name,
                struct mf_rgb *v)
{
    struct mf_pbrt_param *pr = mf_pbrt_find(ps, name);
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
    return mf_pbrt_fail(
        p, pr->line,
        "parameter \"%s %s\": only \"rgb\" values and the named metal spectra "
        "(\"metal-Ag-eta\", ...) are supported (sampled spectra and blackbodies are "
        "not yet)",
        pr->type, name);
}

/* Warns about parameters nothing read. */
void mf_pbrt_warn_unused(struct mf_pbrt_parser *p, struct mf_pbrt_params *ps, const char *directive)
{
    for (size_t i = 0; i < ps->count; i++)
        if (!ps->p[i].used)
            mf_log_warn("%s:%d: %s: parameter \"%s %s\" is not supported and was ignored", p->file,
                        ps->p[i].line, directive, ps->p[i].type, ps->p[i].name);
}

static void apply(struct mf_pbrt_parser *p, struct mf_transform t)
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

static int do_transform(struct mf_pbrt_parser *p, int line, int concat)
{
    double m[16];
    int rc = read_numbers(p, concat ? "ConcatTransform" : "Transform", m, 16);
    if (rc < 0)
        return rc;
    struct mf_transform t = from_pbrt(m);
    if (!mf_transform_is_affine(&t))
        return mf_pbrt_fail(p, line, "%s: only affine transforms are supported",
                            concat ? "ConcatTransform" : "Transform");
    if (concat)
        apply(p, t);
    else
        p->gs.ctm = t;
    return 0;
}

static int do_lookat(struct mf_pbrt_parser *p, int line)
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
        return mf_pbrt_fail(p, line,
                            "LookAt: the up vector is parallel to the view, or eye equals look");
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
        return mf_pbrt_fail(p, line, "LookAt: degenerate");
    apply(p, w2c);
    return 0;
}

int mf_pbrt_string(struct mf_pbrt_parser *p, struct mf_pbrt_params *ps, const char *name, char *out,
                   size_t n)
{
    struct mf_pbrt_param *pr = mf_pbrt_find(ps, name);
    if (pr == NULL)
        return 0;
    if (strcmp(pr->type, "string") || pr->nstr != 1)
        return mf_pbrt_fail(p, pr->line, "parameter \"%s\": expected one string", name);
    snprintf(out, n, "%s", pr->strs[0]);
    return 0;
}

int mf_pbrt_resolve(const struct mf_pbrt_parser *p, const char *name, char *out, size_t n)
{
    return mf_path_resolve_inside(p->base_dir, name, p->root, out, n);
}

/* Camera, Film and Integrator: the settings this renderer has. */
static int do_setting(struct mf_pbrt_parser *p, const char *directive, int line)
{
    char type[64];
    struct mf_pbrt_params ps;
    int rc = mf_pbrt_read_typed(p, directive, type, sizeof(type), &ps);
    if (rc < 0)
        return rc;
    double v;
    if (strcmp(directive, "Camera") == 0) {
        if (strcmp(type, "perspective") != 0)
            rc = mf_pbrt_fail(p, line, "Camera \"%s\" is not supported yet (\"perspective\" is)",
                              type);
        double lens = 0.0;
        p->fov = 90.0;
        if (rc == 0 && (rc = mf_pbrt_float(p, &ps, "fov", &p->fov)) == 0 &&
            (rc = mf_pbrt_float(p, &ps, "lensradius", &lens)) == 0 && lens > 0.0)
            rc = mf_pbrt_fail(p, line, "Camera: depth of field (lensradius) is not supported yet");
        if (rc == 0 && (mf_pbrt_find(&ps, "screenwindow") || mf_pbrt_find(&ps, "frameaspectratio")))
            rc = mf_pbrt_fail(p, line,
                              "Camera: screenwindow and frameaspectratio are not supported");
        mf_pbrt_find(&ps, "focaldistance");
        p->world_to_camera = p->gs.ctm;
        p->have_camera = 1;
    } else if (strcmp(directive, "Film") == 0) {
        if (mf_pbrt_find(&ps, "cropwindow") || mf_pbrt_find(&ps, "pixelbounds"))
            rc = mf_pbrt_fail(p, line, "Film: crop windows are not supported");
        mf_pbrt_find(&ps, "filename");
        /* Ranges are checked on the doubles: converting one outside int's
         * range (or NaN) to int is undefined. */
        double w = p->width, h = p->height;
        if (rc == 0 && (rc = mf_pbrt_float(p, &ps, "xresolution", &w)) == 0 &&
            (rc = mf_pbrt_float(p, &ps, "yresolution", &h)) == 0 &&
            !(w >= 1 && h >= 1 && w < 32769 && h < 32769))
            rc = mf_pbrt_fail(p, line, "Film: resolution out of range");
        if (rc == 0) {
            p->width = (int)w;
            p->height = (int)h;
        }
    } else {
        v = 5;
        if ((rc = mf_pbrt_float(p, &ps, "maxdepth", &v)) == 0 && !(v >= 0 && v <= 4096))
            rc = mf_pbrt_fail(p, line, "Integrator: maxdepth must be between 0 and 4096");
        if (rc == 0)
            p->scene->integrator.max_depth = (int)v;
    }
    if (rc == 0)
        mf_pbrt_warn_unused(p, &ps, directive);
    mf_pbrt_params_free(&ps);
    return rc;
}

/* Directives whose effect this renderer does not need: skipped with a
 * warning (they change noise, not the expected image). */
static int do_skip(struct mf_pbrt_parser *p, const char *directive, int line)
{
    char type[128];
    struct mf_pbrt_params ps;
    int rc = mf_pbrt_read_typed(p, directive, type, sizeof(type), &ps);
    if (rc == 0)
        mf_pbrt_params_free(&ps);
    if (rc == 0)
        mf_log_warn("%s:%d: %s \"%s\" ignored (metrofarm chooses its own)", p->file, line,
                    directive, type);
    return rc;
}

static int directive(struct mf_pbrt_parser *p, const struct mf_pbrt_token *t)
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
            return mf_pbrt_fail(p, line, "Rotate: the axis must not be zero");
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
            return mf_pbrt_fail(p, line, "%s: nested more than 64 deep", name);
        p->stack[p->depth++] = p->gs;
        return 0;
    }
    if (strcmp(name, "AttributeEnd") == 0 || strcmp(name, "TransformEnd") == 0) {
        if (p->depth == 0)
            return mf_pbrt_fail(p, line, "%s without a matching begin", name);
        struct mf_pbrt_gstate saved = p->stack[--p->depth];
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
        return mf_pbrt_material(p, line, name[0] == 'M' && name[1] == 'a' && name[2] == 'k');
    if (strcmp(name, "NamedMaterial") == 0)
        return mf_pbrt_named_material(p, line);
    if (strcmp(name, "Texture") == 0)
        return mf_pbrt_texture(p, line);
    if (strcmp(name, "Shape") == 0)
        return mf_pbrt_shape(p, line);
    if (strcmp(name, "AreaLightSource") == 0)
        return mf_pbrt_area_light(p, line);
    if (strcmp(name, "LightSource") == 0)
        return mf_pbrt_light(p, line);
    return mf_pbrt_fail(p, line, "directive %s is not supported yet", name);
}

static int finish_camera(struct mf_pbrt_parser *p)
{
    if (!p->have_camera) {
        p->world_to_camera = mf_transform_identity();
        p->fov = 90.0;
    }
    struct mf_transform c2w;
    if (!mf_transform_inverse(&p->world_to_camera, &c2w))
        return mf_pbrt_fail(p, 1, "Camera: the camera transform is singular");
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
        return mf_pbrt_fail(p, 1, "Camera: degenerate camera (fov %g)", fov);
    return 0;
}

static int parse_all(struct mf_pbrt_parser *p)
{
    for (;;) {
        struct mf_pbrt_token t;
        next(p, &t);
        if (t.kind == MF_PBRT_T_EOF)
            break;
        if (t.kind != MF_PBRT_T_IDENT)
            return mf_pbrt_fail(p, t.line, "expected a directive, found '%.*s'", (int)t.len, t.s);
        int rc = directive(p, &t);
        if (rc < 0)
            return rc;
    }
    if (p->depth != 0)
        return mf_pbrt_fail(p, p->line,
                            "AttributeBegin without AttributeEnd at the end of the file");
    int rc = finish_camera(p);
    if (rc < 0)
        return rc;
    char why[400];
    if ((rc = mf_scene_finalize(p->scene, why, sizeof(why))) < 0)
        return rc == MF_ESCENE ? mf_pbrt_fail(p, p->line, "%s", why) : rc;
    if (p->scene->light_count == 0)
        mf_log_warn("%s: the scene has no emitters; the image will be black", p->file);
    return 0;
}

static int parse_text(struct mf_scene **out, const char *text, const char *name,
                      const char *base_dir, const char *root, char *err, size_t err_size)
{
    struct mf_pbrt_parser p;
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
    mf_loader_images_close(&p.images);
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
