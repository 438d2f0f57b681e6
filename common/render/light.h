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

/* Delta in position (point) or in direction (distant): no path can hit it. */
static inline int mf_light_is_delta(const struct mf_light *l)
{
    return l->type == MF_LIGHT_POINT || l->type == MF_LIGHT_DISTANT;
}

/* Infinite and distant lights: no position, only directions. */
static inline int mf_light_at_infinity(const struct mf_light *l)
{
    return l->type == MF_LIGHT_INFINITE || l->type == MF_LIGHT_DISTANT;
}

/* Lights at infinity. Directions w are unit, world space, pointing from the
 * scene towards the light (where a surface looks to see it). */

/* Radiance of an environment arriving from w; a distant light's irradiance
 * whatever w. */
struct mf_rgb mf_light_infinite_radiance(const struct mf_light *l, struct mf_v3 w);

/* A direction towards the light with its density per steradian (an
 * environment's image sampled by luminance, a constant one uniformly); a
 * distant light returns its direction with *pdf = 1 (a delta). */
struct mf_v3 mf_light_sample_infinite(const struct mf_light *l, float u1, float u2, float *pdf);
float mf_light_pdf_infinite(const struct mf_light *l, struct mf_v3 w);

/* What a ray leaving the scene along w sees: the sum of the environments. */
struct mf_rgb mf_light_escaped(const struct mf_scene *scene, struct mf_v3 w);

/* The density per steradian of choosing an environment and sampling w from
 * it (sum over the environments of pmf times pdf): the density that MIS
 * weighs an escaped path's s = 1 strategy with. */
float mf_light_pdf_escaped(const struct mf_scene *scene, struct mf_v3 w);

/* Where a path from a light at infinity arriving along -w starts: a point
 * on the disk of the scene's bounding sphere facing w, beyond the sphere,
 * with uniform density mf_light_pdf_disk() per unit area. */
struct mf_v3 mf_light_disk_point(const struct mf_scene *scene, struct mf_v3 w, float u1, float u2);
float mf_light_pdf_disk(const struct mf_scene *scene);

#endif
