/* Finds light that bidirectional path tracing cannot carry: a
 * non-specular surface seen from the camera only through perfectly smooth
 * (delta) surfaces, and lit only through delta surfaces by lights too small
 * to hit by chance (specular-diffuse-specular paths: a pool floor under
 * water, the inside of a glass, a room seen through a window). No BDPT
 * strategy connects such a surface to the light or to the camera, so PT,
 * BDPT and MCMC over them all converge to an image that lacks this light,
 * and their error estimates cannot see it.
 *
 * The analysis is a deterministic probe: camera rays on a jittered grid
 * follow their specular chains (refraction where it exists) to the first
 * non-delta surface, which then tries shadow rays to sampled light points.
 * It reads a finalized scene and its BVH; a few thousand rays. */
#ifndef MF_RENDER_SDS_H
#define MF_RENDER_SDS_H

#include "render/bvh.h"

/* A light's solid angle, seen from the surface, below which a diffuse
 * bounce is deemed too unlikely to hit it (1 % of the hemisphere). */
#define MF_SDS_SMALL_SOLID_ANGLE 0.0628

struct mf_sds_report {
    int probes; /* camera rays traced */
    int hits;   /* of them, ending on a surface lit only as described */
    double fraction;
    uint32_t material; /* the surface's material (most frequent) */
    uint32_t through;  /* the delta material it is seen through (most frequent) */
};

void mf_sds_analyze(const struct mf_scene *scene, const struct mf_bvh *bvh,
                    struct mf_sds_report *out);

/* One sentence for the report and the user: what is missing, where, and
 * which materials; empty when nothing was found. */
void mf_sds_describe(const struct mf_scene *scene, const struct mf_sds_report *r, const char *algo,
                     char *out, size_t n);

#endif
