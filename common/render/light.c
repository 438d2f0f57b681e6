#include "render/light.h"

#include <float.h>

#include "render/envmap.h"
#include "render/warp.h"

int mf_light_choose(const struct mf_scene *s, float u, float *pmf)
{
    if (s->light_count == 0) {
        *pmf = 0.0f;
        return -1;
    }
    if (s->light_count == 1) {
        /* One light: nothing to search (the same answer as the search). */
        *pmf = s->light_cdf[1] - s->light_cdf[0];
        return 0;
    }
    size_t lo = 0, hi = s->light_count;
    /* First i with cdf[i + 1] > u. */
    while (lo < hi) {
        size_t mid = (lo + hi) / 2;
        if (s->light_cdf[mid + 1] <= u)
            lo = mid + 1;
        else
            hi = mid;
    }
    if (lo >= s->light_count)
        lo = s->light_count - 1;
    /* A light whose share rounds to zero is never chosen by the search. */
    *pmf = s->light_cdf[lo + 1] - s->light_cdf[lo];
    return (int)lo;
}

float mf_light_pmf(const struct mf_scene *s, int light)
{
    if (light < 0 || (size_t)light >= s->light_count)
        return 0.0f;
    return s->light_cdf[light + 1] - s->light_cdf[light];
}

void mf_light_sample_point(const struct mf_scene *s, const struct mf_light *l, float u1, float u2,
                           struct mf_light_point *out)
{
    if (l->type == MF_LIGHT_POINT) {
        out->p = l->position;
        out->n = mf_v3(0, 0, 0);
        out->err = 0.0f;
        out->pdf_area = 1.0f;
        return;
    }
    if (l->type == MF_LIGHT_SPHERE) {
        const struct mf_sphere *sp = &s->spheres[l->prim];
        struct mf_v3 n = mf_warp_uniform_sphere(u1, u2);
        out->p = mf_v3_add(sp->center, mf_v3_scale(n, sp->radius));
        out->n = n;
        out->err = 32.0f * FLT_EPSILON * (mf_v3_max_component(mf_v3_abs(sp->center)) + sp->radius);
        out->pdf_area = 1.0f / l->area;
        return;
    }
    struct mf_v3 a, b, c;
    mf_scene_triangle(s, l->prim, &a, &b, &c);
    float b1, b2;
    mf_warp_triangle(u1, u2, &b1, &b2);
    float b0 = 1.0f - b1 - b2;
    struct mf_v3 pa = mf_v3_scale(a, b0), pb = mf_v3_scale(b, b1), pc = mf_v3_scale(c, b2);
    out->p = mf_v3_add(mf_v3_add(pa, pb), pc);
    out->n = l->normal;
    struct mf_v3 mag = mf_v3_add(mf_v3_add(mf_v3_abs(pa), mf_v3_abs(pb)), mf_v3_abs(pc));
    out->err = 32.0f * FLT_EPSILON * mf_v3_max_component(mag);
    out->pdf_area = 1.0f / l->area;
}

float mf_light_pdf_point(const struct mf_light *l)
{
    return l->type == MF_LIGHT_POINT ? 1.0f : 1.0f / l->area;
}

struct mf_rgb mf_light_emitted(const struct mf_light *l, struct mf_v3 n, struct mf_v3 w)
{
    if (l->type == MF_LIGHT_POINT || l->two_sided || mf_v3_dot(n, w) > 0.0f)
        return l->radiance;
    return mf_rgb(0, 0, 0);
}

struct mf_v3 mf_light_sample_dir(const struct mf_light *l, struct mf_v3 n, float u1, float u2,
                                 float *pdf)
{
    if (l->type == MF_LIGHT_POINT) {
        *pdf = 0.25f * MF_INV_PI;
        return mf_warp_uniform_sphere(u1, u2);
    }
    struct mf_frame f = mf_frame_from_normal(n);
    float side = 1.0f;
    if (l->two_sided) {
        /* Reuse u1 for the side so that the warp stays a bijection. */
        if (u1 < 0.5f) {
            u1 = 2.0f * u1;
        } else {
            u1 = 2.0f * u1 - 1.0f;
            side = -1.0f;
        }
    }
    struct mf_v3 local = mf_warp_cosine_hemisphere(u1, u2);
    local.z *= side;
    *pdf = fabsf(local.z) * MF_INV_PI * (l->two_sided ? 0.5f : 1.0f);
    return mf_frame_to_world(&f, local);
}

float mf_light_pdf_dir(const struct mf_light *l, struct mf_v3 n, struct mf_v3 w)
{
    if (l->type == MF_LIGHT_POINT)
        return 0.25f * MF_INV_PI;
    float c = mf_v3_dot(n, w);
    if (l->two_sided)
        return 0.5f * fabsf(c) * MF_INV_PI;
    return c > 0.0f ? c * MF_INV_PI : 0.0f;
}

struct mf_rgb mf_light_infinite_radiance(const struct mf_light *l, struct mf_v3 w)
{
    if (l->type != MF_LIGHT_INFINITE || l->map == NULL)
        return l->radiance;
    return mf_rgb_mul(l->radiance, mf_envmap_eval(l->map, mf_frame_to_local(&l->frame, w)));
}

struct mf_v3 mf_light_sample_infinite(const struct mf_light *l, float u1, float u2, float *pdf)
{
    if (l->type == MF_LIGHT_DISTANT) {
        *pdf = 1.0f;
        return l->direction;
    }
    if (l->map == NULL) {
        *pdf = 0.25f * MF_INV_PI;
        return mf_warp_uniform_sphere(u1, u2);
    }
    return mf_frame_to_world(&l->frame, mf_envmap_sample(l->map, u1, u2, pdf));
}

float mf_light_pdf_infinite(const struct mf_light *l, struct mf_v3 w)
{
    if (l->type == MF_LIGHT_DISTANT)
        return 0.0f;
    if (l->map == NULL)
        return 0.25f * MF_INV_PI;
    return mf_envmap_pdf(l->map, mf_frame_to_local(&l->frame, w));
}

struct mf_rgb mf_light_escaped(const struct mf_scene *s, struct mf_v3 w)
{
    struct mf_rgb sum = mf_rgb(0, 0, 0);
    for (int i = 0; i < s->env_count; i++)
        sum = mf_rgb_add(sum, mf_light_infinite_radiance(&s->lights[s->env_light[i]], w));
    return sum;
}

float mf_light_pdf_escaped(const struct mf_scene *s, struct mf_v3 w)
{
    float pdf = 0.0f;
    for (int i = 0; i < s->env_count; i++) {
        int li = s->env_light[i];
        pdf += mf_light_pmf(s, li) * mf_light_pdf_infinite(&s->lights[li], w);
    }
    return pdf;
}

struct mf_v3 mf_light_disk_point(const struct mf_scene *s, struct mf_v3 w, float u1, float u2)
{
    float x, y;
    mf_warp_disk(u1, u2, &x, &y);
    struct mf_frame f = mf_frame_from_normal(w);
    float r = s->sphere_radius;
    /* Twice the radius out: every point of the sphere lies ahead of the
     * disk, even with rounding (the rays are parallel, so how far out the
     * disk sits changes nothing else). */
    struct mf_v3 local = mf_v3(x * r, y * r, 2.0f * r);
    return mf_v3_add(s->sphere_center, mf_frame_to_world(&f, local));
}

float mf_light_pdf_disk(const struct mf_scene *s)
{
    return MF_INV_PI / (s->sphere_radius * s->sphere_radius);
}
