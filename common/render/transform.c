#include "render/transform.h"

#include <math.h>
#include <string.h>

struct mf_transform mf_transform_identity(void)
{
    struct mf_transform t;
    memset(&t, 0, sizeof(t));
    for (int i = 0; i < 4; i++)
        t.m[i][i] = 1.0;
    return t;
}

struct mf_transform mf_transform_translate(double x, double y, double z)
{
    struct mf_transform t = mf_transform_identity();
    t.m[0][3] = x;
    t.m[1][3] = y;
    t.m[2][3] = z;
    return t;
}

struct mf_transform mf_transform_scale(double x, double y, double z)
{
    struct mf_transform t = mf_transform_identity();
    t.m[0][0] = x;
    t.m[1][1] = y;
    t.m[2][2] = z;
    return t;
}

struct mf_transform mf_transform_rotate(double angle_deg, struct mf_v3 axis)
{
    double ax = axis.x, ay = axis.y, az = axis.z;
    double len = sqrt(ax * ax + ay * ay + az * az);
    double x = ax / len, y = ay / len, z = az / len;
    double a = angle_deg * 3.14159265358979323846 / 180.0, c = cos(a), s = sin(a);
    struct mf_transform t = mf_transform_identity();
    t.m[0][0] = x * x + (1 - x * x) * c;
    t.m[0][1] = x * y * (1 - c) - z * s;
    t.m[0][2] = x * z * (1 - c) + y * s;
    t.m[1][0] = x * y * (1 - c) + z * s;
    t.m[1][1] = y * y + (1 - y * y) * c;
    t.m[1][2] = y * z * (1 - c) - x * s;
    t.m[2][0] = x * z * (1 - c) - y * s;
    t.m[2][1] = y * z * (1 - c) + x * s;
    t.m[2][2] = z * z + (1 - z * z) * c;
    return t;
}

struct mf_transform mf_transform_mul(const struct mf_transform *a, const struct mf_transform *b)
{
    struct mf_transform r;
    for (int i = 0; i < 4; i++)
        for (int j = 0; j < 4; j++) {
            double s = 0.0;
            for (int k = 0; k < 4; k++)
                s += a->m[i][k] * b->m[k][j];
            r.m[i][j] = s;
        }
    return r;
}

struct mf_v3 mf_transform_point(const struct mf_transform *t, struct mf_v3 p)
{
    double v[3], x = p.x, y = p.y, z = p.z;
    for (int i = 0; i < 3; i++)
        v[i] = t->m[i][0] * x + t->m[i][1] * y + t->m[i][2] * z + t->m[i][3];
    return mf_v3((float)v[0], (float)v[1], (float)v[2]);
}

struct mf_v3 mf_transform_vector(const struct mf_transform *t, struct mf_v3 p)
{
    double v[3], x = p.x, y = p.y, z = p.z;
    for (int i = 0; i < 3; i++)
        v[i] = t->m[i][0] * x + t->m[i][1] * y + t->m[i][2] * z;
    return mf_v3((float)v[0], (float)v[1], (float)v[2]);
}

int mf_transform_is_affine(const struct mf_transform *t)
{
    for (int i = 0; i < 4; i++)
        for (int j = 0; j < 4; j++)
            if (!isfinite(t->m[i][j]))
                return 0;
    return t->m[3][0] == 0.0 && t->m[3][1] == 0.0 && t->m[3][2] == 0.0 && t->m[3][3] == 1.0;
}

int mf_transform_uniform_scale(const struct mf_transform *t, double *out)
{
    /* Columns of a similarity are orthogonal and of equal length. */
    double g[3][3];
    for (int i = 0; i < 3; i++)
        for (int j = 0; j < 3; j++) {
            g[i][j] = 0.0;
            for (int k = 0; k < 3; k++)
                g[i][j] += t->m[k][i] * t->m[k][j];
        }
    double s2 = (g[0][0] + g[1][1] + g[2][2]) / 3.0;
    if (!(s2 > 0.0) || !isfinite(s2))
        return 0;
    for (int i = 0; i < 3; i++)
        for (int j = 0; j < 3; j++)
            if (fabs(g[i][j] - (i == j ? s2 : 0.0)) > 1e-4 * s2)
                return 0;
    *out = sqrt(s2);
    return 1;
}

int mf_transform_frame(const struct mf_transform *t, struct mf_frame *out)
{
    double scale;
    if (!mf_transform_uniform_scale(t, &scale))
        return 0;
    out->s = mf_v3_normalize(mf_transform_vector(t, mf_v3(1, 0, 0)));
    out->t = mf_v3_normalize(mf_transform_vector(t, mf_v3(0, 1, 0)));
    out->n = mf_v3_normalize(mf_transform_vector(t, mf_v3(0, 0, 1)));
    return 1;
}

int mf_transform_inverse(const struct mf_transform *t, struct mf_transform *out)
{
    /* Gauss-Jordan elimination with partial pivoting on [t | I]. */
    double a[4][8];
    for (int i = 0; i < 4; i++)
        for (int j = 0; j < 4; j++) {
            a[i][j] = t->m[i][j];
            a[i][j + 4] = i == j ? 1.0 : 0.0;
        }
    for (int c = 0; c < 4; c++) {
        int piv = c;
        for (int r = c + 1; r < 4; r++)
            if (fabs(a[r][c]) > fabs(a[piv][c]))
                piv = r;
        if (!(fabs(a[piv][c]) > 1e-300))
            return 0;
        for (int j = 0; j < 8; j++) {
            double tmp = a[c][j];
            a[c][j] = a[piv][j];
            a[piv][j] = tmp;
        }
        double inv = 1.0 / a[c][c];
        for (int j = 0; j < 8; j++)
            a[c][j] *= inv;
        for (int r = 0; r < 4; r++) {
            if (r == c)
                continue;
            double f = a[r][c];
            for (int j = 0; j < 8; j++)
                a[r][j] -= f * a[c][j];
        }
    }
    for (int i = 0; i < 4; i++)
        for (int j = 0; j < 4; j++)
            out->m[i][j] = a[i][j + 4];
    return 1;
}
