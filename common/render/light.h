/* Emitters: choosing one, sampling points and emission directions on it,
 * and the densities of doing so. Pure functions over a finalized scene. */
#ifndef MF_RENDER_LIGHT_H
#define MF_RENDER_LIGHT_H

#include "render/scene.h"

struct mf_light_point {
    struct mf_v3 p, n; /* n is zero for point lights */
    float err;
    float pdf_area; /* density of p on the chosen light; 1 for a point light */
};

/* Picks a light in proportion to its power. Returns -1 (and *pmf = 0) when
 * the scene has no light. */
int mf_light_choose(const struct mf_scene *scene, float u, float *pmf);
float mf_light_pmf(const struct mf_scene *scene, int light);

void mf_light_sample_point(const struct mf_scene *scene, const struct mf_light *l, float u1,
                           float u2, struct mf_light_point *out);
float mf_light_pdf_point(const struct mf_light *l);

/* Radiance leaving the light at a point with normal n towards unit w; for a
 * point light, its intensity. */
struct mf_rgb mf_light_emitted(const struct mf_light *l, struct mf_v3 n, struct mf_v3 w);

/* A direction of emission; pdf in solid angle. */
struct mf_v3 mf_light_sample_dir(const struct mf_light *l, struct mf_v3 n, float u1, float u2,
                                 float *pdf);
float mf_light_pdf_dir(const struct mf_light *l, struct mf_v3 n, struct mf_v3 w);

static inline int mf_light_is_delta(const struct mf_light *l)
{
    return l->type == MF_LIGHT_POINT;
}

#endif
