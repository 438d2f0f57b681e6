#include "render/ply.h"

#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "base/error.h"

/* Counts above these are refused before allocating: a header can claim
 * anything. */
#define PLY_MAX_ELEMENTS ((size_t)1 << 28)
#define PLY_MAX_PROPERTIES 64

enum ply_format { PLY_ASCII, PLY_LE, PLY_BE };

enum vertex_role { R_NONE, R_X, R_Y, R_Z, R_NX, R_NY, R_NZ, R_U, R_V };

struct ply_property {
    int type;     /* byte size of the value: 1, 2, 4 or 8; negative for signed ints */
    int is_float; /* float or double */
    int list;     /* a list: count_type is the type of its length */
    int count_type, count_float;
    int role;
};

struct ply_element {
    char name[32];
    size_t count;
    struct ply_property props[PLY_MAX_PROPERTIES];
    int nprops;
};

struct ply_reader {
    FILE *f;
    /* The body after the header, read at once (NUL-terminated for ASCII). */
    unsigned char *buf;
    size_t len, pos;
    enum ply_format format;
    const char *path;
    char *err;
    size_t err_size;
};

static int fail(struct ply_reader *r, const char *what)
{
    snprintf(r->err, r->err_size, "%s: PLY: %s", r->path, what);
    return MF_ESCENE;
}

/* Size and kind of a PLY scalar type name. */
static int scalar_type(const char *t, int *size, int *is_float)
{
    static const struct {
        const char *name;
        int size, is_float;
    } types[] = {{"char", -1, 0},  {"int8", -1, 0},   {"uchar", 1, 0},  {"uint8", 1, 0},
                 {"short", -2, 0}, {"int16", -2, 0},  {"ushort", 2, 0}, {"uint16", 2, 0},
                 {"int", -4, 0},   {"int32", -4, 0},  {"uint", 4, 0},   {"uint32", 4, 0},
                 {"float", 4, 1},  {"float32", 4, 1}, {"double", 8, 1}, {"float64", 8, 1}};
    for (size_t i = 0; i < sizeof(types) / sizeof(types[0]); i++)
        if (strcmp(t, types[i].name) == 0) {
            *size = types[i].size;
            *is_float = types[i].is_float;
            return 1;
        }
    return 0;
}

static int vertex_role(const char *n)
{
    static const struct {
        const char *name;
        int role;
    } roles[] = {{"x", R_X},         {"y", R_Y},        {"z", R_Z},         {"nx", R_NX},
                 {"ny", R_NY},       {"nz", R_NZ},      {"u", R_U},         {"v", R_V},
                 {"s", R_U},         {"t", R_V},        {"texture_u", R_U}, {"texture_v", R_V},
                 {"texture_s", R_U}, {"texture_t", R_V}};
    for (size_t i = 0; i < sizeof(roles) / sizeof(roles[0]); i++)
        if (strcmp(n, roles[i].name) == 0)
            return roles[i].role;
    return R_NONE;
}

static int read_header(struct ply_reader *r, struct ply_element *els, int *nels)
{
    char line[512];
    *nels = 0;
    if (!fgets(line, sizeof(line), r->f) || strncmp(line, "ply", 3) != 0)
        return fail(r, "not a PLY file");
    int have_format = 0;
    while (fgets(line, sizeof(line), r->f)) {
        char a[64] = "", b[64] = "", c[64] = "", d[64] = "";
        int n = sscanf(line, "%63s %63s %63s %63s", a, b, c, d);
        if (n <= 0 || strcmp(a, "comment") == 0 || strcmp(a, "obj_info") == 0)
            continue;
        if (strcmp(a, "end_header") == 0)
            return have_format ? 0 : fail(r, "no format line");
        if (strcmp(a, "format") == 0) {
            have_format = 1;
            if (strcmp(b, "ascii") == 0)
                r->format = PLY_ASCII;
            else if (strcmp(b, "binary_little_endian") == 0)
                r->format = PLY_LE;
            else if (strcmp(b, "binary_big_endian") == 0)
                r->format = PLY_BE;
            else
                return fail(r, "unknown format");
        } else if (strcmp(a, "element") == 0 && n == 3) {
            if (*nels == 8)
                return fail(r, "too many elements");
            struct ply_element *e = &els[(*nels)++];
            memset(e, 0, sizeof(*e));
            snprintf(e->name, sizeof(e->name), "%s", b);
            char *end;
            unsigned long long cnt = strtoull(c, &end, 10);
            if (*end != '\0' || cnt > PLY_MAX_ELEMENTS)
                return fail(r, "element count out of range");
            e->count = (size_t)cnt;
        } else if (strcmp(a, "property") == 0 && *nels > 0) {
            struct ply_element *e = &els[*nels - 1];
            if (e->nprops == PLY_MAX_PROPERTIES)
                return fail(r, "too many properties");
            struct ply_property *pr = &e->props[e->nprops++];
            memset(pr, 0, sizeof(*pr));
            if (strcmp(b, "list") == 0) {
                pr->list = 1;
                if (n != 4 || !scalar_type(c, &pr->count_type, &pr->count_float) ||
                    pr->count_float || !scalar_type(d, &pr->type, &pr->is_float))
                    return fail(r, "bad list property");
            } else {
                if (n != 3 || !scalar_type(b, &pr->type, &pr->is_float))
                    return fail(r, "bad property");
                if (strcmp(e->name, "vertex") == 0)
                    pr->role = vertex_role(c);
            }
        } else {
            return fail(r, "unexpected header line");
        }
    }
    return fail(r, "truncated header");
}

/* Reads one scalar of the given type as a double. Returns 0 at end of
 * file or on malformed data. */
static int read_value(struct ply_reader *r, int type, int is_float, double *out)
{
    if (r->format == PLY_ASCII) {
        char *end;
        *out = strtod((const char *)r->buf + r->pos, &end);
        if (end == (const char *)r->buf + r->pos)
            return 0;
        r->pos = (size_t)((unsigned char *)end - r->buf);
        return 1;
    }
    int size = type < 0 ? -type : type;
    unsigned char b[8];
    if (r->len - r->pos < (size_t)size)
        return 0;
    memcpy(b, r->buf + r->pos, (size_t)size);
    r->pos += (size_t)size;
    if (r->format == PLY_BE)
        for (int i = 0; i < size / 2; i++) {
            unsigned char t = b[i];
            b[i] = b[size - 1 - i];
            b[size - 1 - i] = t;
        }
    if (is_float) {
        if (size == 4) {
            float f;
            memcpy(&f, b, 4);
            *out = (double)f;
        } else {
            memcpy(out, b, 8);
        }
        return 1;
    }
    uint64_t u = 0;
    for (int i = size; i-- > 0;)
        u = (u << 8) | b[i];
    if (type < 0 && (u >> (8 * size - 1)) & 1)
        *out = (double)(int64_t)(u | (~(uint64_t)0 << (8 * size - 1)));
    else
        *out = (double)u;
    return 1;
}

static int read_vertices(struct ply_reader *r, const struct ply_element *e, struct mf_mesh *m)
{
    int roles = 0;
    for (int i = 0; i < e->nprops; i++)
        roles |= 1 << e->props[i].role;
    if ((roles & (1 << R_X | 1 << R_Y | 1 << R_Z)) != (1 << R_X | 1 << R_Y | 1 << R_Z))
        return fail(r, "vertices need x, y and z");
    const int want_n = 1 << R_NX | 1 << R_NY | 1 << R_NZ, want_uv = 1 << R_U | 1 << R_V;
    int has_n = (roles & want_n) == want_n, has_uv = (roles & want_uv) == want_uv;
    size_t n = e->count ? e->count : 1;
    m->positions = calloc(n, sizeof(*m->positions));
    if (has_n)
        m->normals = calloc(n, sizeof(*m->normals));
    if (has_uv)
        m->uvs = calloc(2 * n, sizeof(*m->uvs));
    if (m->positions == NULL || (has_n && m->normals == NULL) || (has_uv && m->uvs == NULL))
        return MF_ENOMEM;
    for (size_t v = 0; v < e->count; v++) {
        float val[9] = {0};
        for (int i = 0; i < e->nprops; i++) {
            const struct ply_property *pr = &e->props[i];
            double x, cnt;
            if (pr->list) {
                if (!read_value(r, pr->count_type, 0, &cnt) || cnt < 0 || cnt > 64)
                    return fail(r, "truncated or malformed vertex list");
                for (int k = 0; k < (int)cnt; k++)
                    if (!read_value(r, pr->type, pr->is_float, &x))
                        return fail(r, "truncated vertex data");
                continue;
            }
            if (!read_value(r, pr->type, pr->is_float, &x))
                return fail(r, "truncated vertex data");
            val[pr->role] = (float)x;
        }
        m->positions[v] = mf_v3(val[R_X], val[R_Y], val[R_Z]);
        if (m->normals)
            m->normals[v] = mf_v3(val[R_NX], val[R_NY], val[R_NZ]);
        if (m->uvs) {
            m->uvs[2 * v] = val[R_U];
            m->uvs[2 * v + 1] = val[R_V];
        }
    }
    m->vertex_count = e->count;
    return 0;
}

static int push_triangle(struct mf_mesh *m, size_t *cap, uint32_t a, uint32_t b, uint32_t c)
{
    if (m->triangle_count == *cap) {
        size_t ncap = *cap ? 2 * *cap : 1024;
        uint32_t *p = realloc(m->indices, ncap * 3 * sizeof(uint32_t));
        if (p == NULL)
            return MF_ENOMEM;
        m->indices = p;
        *cap = ncap;
    }
    uint32_t *t = m->indices + 3 * m->triangle_count++;
    t[0] = a;
    t[1] = b;
    t[2] = c;
    return 0;
}

/* Faces: the vertex_indices (or vertex_index) list, split into fans. */
static int read_faces(struct ply_reader *r, const struct ply_element *e, struct mf_mesh *m)
{
    size_t cap = 0;
    uint32_t poly[64];
    for (size_t f = 0; f < e->count; f++) {
        for (int i = 0; i < e->nprops; i++) {
            const struct ply_property *pr = &e->props[i];
            double x, cnt = 1;
            if (pr->list && !read_value(r, pr->count_type, 0, &cnt))
                return fail(r, "truncated face data");
            if (!(cnt >= 0 && cnt <= 64))
                return fail(r, "a face with more than 64 vertices");
            int is_index = pr->list && i == 0;
            for (int k = 0; k < (int)cnt; k++) {
                if (!read_value(r, pr->type, pr->is_float, &x))
                    return fail(r, "truncated face data");
                if (is_index && !(x >= 0 && x < (double)m->vertex_count))
                    return fail(r, "a face index is out of range");
                if (is_index)
                    poly[k] = (uint32_t)x;
            }
            int rc;
            for (int k = 2; is_index && k < (int)cnt; k++)
                if ((rc = push_triangle(m, &cap, poly[0], poly[k - 1], poly[k])) < 0)
                    return rc;
        }
    }
    return 0;
}

/* Skips an element this reader does not use. */
static int skip_element(struct ply_reader *r, const struct ply_element *e)
{
    for (size_t j = 0; j < e->count; j++)
        for (int i = 0; i < e->nprops; i++) {
            const struct ply_property *pr = &e->props[i];
            double x, cnt = 1;
            if (pr->list && (!read_value(r, pr->count_type, 0, &cnt) || cnt < 0 || cnt > 1e6))
                return fail(r, "truncated data");
            for (long k = 0; k < (long)cnt; k++)
                if (!read_value(r, pr->type, pr->is_float, &x))
                    return fail(r, "truncated data");
        }
    return 0;
}

/* Reads everything after the header in one call: per-value reads through
 * stdio cost a hundred times the file's reading (measured). */
static int read_body(struct ply_reader *r)
{
    long start = ftell(r->f);
    if (start < 0 || fseek(r->f, 0, SEEK_END) != 0)
        return fail(r, "cannot seek");
    long end = ftell(r->f);
    if (end < start || fseek(r->f, start, SEEK_SET) != 0)
        return fail(r, "cannot seek");
    r->len = (size_t)(end - start);
    r->buf = malloc(r->len + 1);
    if (r->buf == NULL)
        return MF_ENOMEM;
    if (fread(r->buf, 1, r->len, r->f) != r->len)
        return fail(r, "truncated file");
    r->buf[r->len] = '\0';
    return 0;
}

int mf_ply_is_ply(const char *path)
{
    FILE *f = fopen(path, "rb");
    if (f == NULL)
        return 0;
    char magic[4] = {0};
    size_t n = fread(magic, 1, 4, f);
    fclose(f);
    return n == 4 && memcmp(magic, "ply", 3) == 0 && (magic[3] == '\n' || magic[3] == '\r');
}

int mf_ply_read(struct mf_mesh *m, const char *path, char *err, size_t err_size)
{
    memset(m, 0, sizeof(*m));
    struct ply_reader r = {.path = path, .err = err, .err_size = err_size};
    r.f = fopen(path, "rb");
    if (r.f == NULL) {
        snprintf(err, err_size, "%s: cannot open mesh file", path);
        return MF_EIO;
    }
    struct ply_element *els = calloc(8, sizeof(*els));
    int nels = 0, rc = els ? read_header(&r, els, &nels) : MF_ENOMEM;
    if (rc == 0)
        rc = read_body(&r);
    int have_vertices = 0;
    for (int i = 0; rc == 0 && i < nels; i++) {
        if (strcmp(els[i].name, "vertex") == 0 && !have_vertices) {
            rc = read_vertices(&r, &els[i], m);
            have_vertices = 1;
        } else if (strcmp(els[i].name, "face") == 0 && have_vertices) {
            rc = read_faces(&r, &els[i], m);
        } else {
            rc = skip_element(&r, &els[i]);
        }
    }
    free(els);
    free(r.buf);
    fclose(r.f);
    if (rc < 0)
        mf_mesh_close(m);
    return rc;
}
