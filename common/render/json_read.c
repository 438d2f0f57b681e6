/* The JSON scene format's values: errors that name the key, numbers,
 * vectors, colours, required keys and transforms. */
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <string.h>

#include "base/error.h"
#include "base/log.h"
#include "render/json_parse.h"

int mf_json_fail(struct mf_json_parser *p, const char *key, const char *fmt, ...)
{
    char msg[512];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(msg, sizeof(msg), fmt, ap);
    va_end(ap);
    snprintf(p->err, p->err_size, "%s: %s: %s", p->file, key, msg);
    return MF_ESCENE;
}

/* Warns about keys of obj that are not in the NULL-terminated list. */
void mf_json_check_keys(struct mf_json_parser *p, const char *path, json_t *obj,
                        const char *const *known)
{
    const char *key;
    json_t *val;
    json_object_foreach(obj, key, val)
    {
        int ok = 0;
        for (const char *const *k = known; *k && !ok; k++)
            ok = strcmp(*k, key) == 0;
        if (!ok)
            mf_log_warn("%s: %s%s%s: unknown key, ignored", p->file, path, path[0] ? "." : "", key);
    }
}

void mf_json_join(char *out, size_t n, const char *path, const char *key)
{
    snprintf(out, n, "%s.%s", path, key);
}

int mf_json_number(struct mf_json_parser *p, const char *key, json_t *v, double *out)
{
    if (!json_is_number(v))
        return mf_json_fail(p, key, "expected a number");
    double d = json_number_value(v);
    if (!isfinite(d))
        return mf_json_fail(p, key, "expected a finite number");
    *out = d;
    return 0;
}

int mf_json_vec3(struct mf_json_parser *p, const char *key, json_t *v, struct mf_v3 *out)
{
    if (!json_is_array(v) || json_array_size(v) != 3)
        return mf_json_fail(p, key, "expected an array of three numbers");
    double c[3];
    for (size_t i = 0; i < 3; i++) {
        char k[300];
        snprintf(k, sizeof(k), "%s[%zu]", key, i);
        int rc = mf_json_number(p, k, json_array_get(v, i), &c[i]);
        if (rc < 0)
            return rc;
        if (fabs(c[i]) > 1e30)
            return mf_json_fail(p, k, "number out of range for single precision");
    }
    *out = mf_v3((float)c[0], (float)c[1], (float)c[2]);
    return 0;
}

/* An RGB triple, or one number for grey. */
int mf_json_rgb(struct mf_json_parser *p, const char *key, json_t *v, struct mf_rgb *out)
{
    if (json_is_number(v)) {
        double d;
        int rc = mf_json_number(p, key, v, &d);
        if (rc < 0)
            return rc;
        if (fabs(d) > 1e30)
            return mf_json_fail(p, key, "number out of range for single precision");
        *out = mf_rgb((float)d, (float)d, (float)d);
        return 0;
    }
    struct mf_v3 c;
    int rc = mf_json_vec3(p, key, v, &c);
    if (rc < 0)
        return mf_json_fail(p, key, "expected a number or an array of three numbers (r, g, b)");
    *out = mf_rgb(c.x, c.y, c.z);
    return 0;
}

int mf_json_require(struct mf_json_parser *p, const char *path, json_t *obj, const char *key,
                    json_t **out)
{
    *out = json_object_get(obj, key);
    if (*out == NULL) {
        char k[300];
        mf_json_join(k, sizeof(k), path, key);
        return mf_json_fail(p, k, "required key is missing");
    }
    return 0;
}

/* An optional non-negative colour under key (default: def). */
int mf_json_colour(struct mf_json_parser *p, const char *path, json_t *l, const char *key,
                   struct mf_rgb def, struct mf_rgb *out)
{
    char k[320];
    json_t *v = json_object_get(l, key);
    *out = def;
    mf_json_join(k, sizeof(k), path, key);
    int rc = v ? mf_json_rgb(p, k, v, out) : 0;
    if (rc == 0 && !(out->r >= 0 && out->g >= 0 && out->b >= 0))
        return mf_json_fail(p, k, "must not be negative");
    return rc;
}

static int parse_transform_step(struct mf_json_parser *p, const char *key, json_t *step,
                                struct mf_transform *out)
{
    if (!json_is_object(step) || json_object_size(step) != 1)
        return mf_json_fail(p, key,
                            "expected an object with one of translate, rotate, scale, matrix");
    const char *op = json_object_iter_key(json_object_iter(step));
    json_t *v = json_object_iter_value(json_object_iter(step));
    char k[300];
    mf_json_join(k, sizeof(k), key, op);
    struct mf_v3 a;
    int rc;
    if (strcmp(op, "translate") == 0) {
        if ((rc = mf_json_vec3(p, k, v, &a)) < 0)
            return rc;
        *out = mf_transform_translate(a.x, a.y, a.z);
    } else if (strcmp(op, "scale") == 0) {
        double s;
        if (json_is_number(v)) {
            if ((rc = mf_json_number(p, k, v, &s)) < 0)
                return rc;
            a = mf_v3((float)s, (float)s, (float)s);
        } else if ((rc = mf_json_vec3(p, k, v, &a)) < 0) {
            return rc;
        }
        *out = mf_transform_scale(a.x, a.y, a.z);
    } else if (strcmp(op, "rotate") == 0) {
        double angle;
        json_t *axis, *ang;
        if (!json_is_object(v))
            return mf_json_fail(p, k, "expected {\"axis\": [x, y, z], \"angle\": degrees}");
        if ((rc = mf_json_require(p, k, v, "axis", &axis)) < 0 ||
            (rc = mf_json_require(p, k, v, "angle", &ang)) < 0)
            return rc;
        if ((rc = mf_json_vec3(p, k, axis, &a)) < 0 || (rc = mf_json_number(p, k, ang, &angle)) < 0)
            return rc;
        if (mf_v3_length(a) == 0.0f)
            return mf_json_fail(p, k, "the rotation axis must not be zero");
        *out = mf_transform_rotate(angle, a);
    } else if (strcmp(op, "matrix") == 0) {
        if (!json_is_array(v) || json_array_size(v) != 16)
            return mf_json_fail(p, k, "expected 16 numbers, row by row");
        for (int i = 0; i < 16; i++) {
            char ki[320];
            snprintf(ki, sizeof(ki), "%s[%d]", k, i);
            if ((rc = mf_json_number(p, ki, json_array_get(v, (size_t)i), &out->m[i / 4][i % 4])) <
                0)
                return rc;
        }
        if (!mf_transform_is_affine(out))
            return mf_json_fail(p, k, "the last row must be 0 0 0 1 (affine transforms only)");
    } else {
        return mf_json_fail(p, k,
                            "unknown transform step (expected translate, rotate, scale or matrix)");
    }
    return 0;
}

/* A list of steps applied in order, or a single step. */
int mf_json_transform(struct mf_json_parser *p, const char *key, json_t *v,
                      struct mf_transform *out)
{
    *out = mf_transform_identity();
    if (v == NULL)
        return 0;
    if (json_is_object(v))
        return parse_transform_step(p, key, v, out);
    if (!json_is_array(v))
        return mf_json_fail(p, key, "expected a list of transform steps");
    for (size_t i = 0; i < json_array_size(v); i++) {
        char k[300];
        snprintf(k, sizeof(k), "%s[%zu]", key, i);
        struct mf_transform step;
        int rc = parse_transform_step(p, k, json_array_get(v, i), &step);
        if (rc < 0)
            return rc;
        *out = mf_transform_mul(&step, out);
    }
    return 0;
}
