/* Finds light that bidirectional path tracing cannot carry: a
 * non-specular surface seen from the camera only through perfectly smooth
 * (delta) surfaces, and lit only through delta surfaces by lights too small
 * to hit by chance (specular-diffuse-specular paths: a pool floor under
 * water, the inside of a glass, a room seen through a window). No BDPT
 * strategy connects such a surface to the light or to the camera, so PT,
 * BDPT and MCMC over them all converge to an image that lacks this light,
 * and their error estimates cannot see it.
 *
 * It also finds such a surface lit directly as well (a wall seen through
 * a glass sphere that the light also reaches past it): BDPT carries the
 * direct part, and the part that comes by way of the delta surfaces
 * (caustic light reflected off or refracted through them) only when a
 * diffuse bounce happens to hit the small light through them, so in a
 * job of any length those regions come out somewhat too dark.
 *
 * The analysis is a deterministic probe: camera rays on a jittered grid
 * follow their specular chains (refraction where it exists) to the first
 * non-delta surface, which then tries shadow rays to sampled light points
 * and, when some reach the light directly, cosine-distributed rays for
 * delta surfaces a light reaches. It reads a finalized scene and its BVH;
 * 2304 camera rays and at most 80 more from each surface seen through a
 * delta surface. */
#ifndef MF_RENDER_SDS_H
#define MF_RENDER_SDS_H

#include "render/bvh.h"

/* A light's solid angle, seen from the surface, below which a diffuse
 * bounce is deemed too unlikely to hit it (1 % of the hemisphere). */
#define MF_SDS_SMALL_SOLID_ANGLE 0.0628

/* The share of the probes below which a finding is not reported (one in
 * a hundred: below that it is a few pixels of the frame). */
#define MF_SDS_MIN_FRACTION 0.01

struct mf_sds_report {
    int probes; /* camera rays traced */
    int hits;   /* of them, ending on a surface lit only as described */
    double fraction;
    uint32_t material; /* the surface's material (most frequent) */
    uint32_t through;  /* the delta material it is seen through (most frequent) */
    /* Of the probes, those ending on a surface seen through a delta
     * surface and lit directly (some shadow ray reaches a light point) and
     * in part by way of delta surfaces (some shadow ray is blocked first by
     * one, or some cosine-distributed ray meets one first that a light
     * reaches directly or through delta surfaces), where every light seen
     * so is small (over the unfolded path: its solid angle in a flat
     * mirror or interface). */
    int partial;
    double partial_fraction;
    /* Their means of: the share of the shadow rays blocked first by a
     * delta surface, of those blocked by nothing else; the share of the
     * cosine-distributed rays (of the hemisphere, cosine-weighted) that
     * met a delta surface a light reaches. Geometry, not light: how bright
     * the caustic is depends on focusing, which the probe does not follow. */
    double partial_blocked;
    double partial_view;
    uint32_t partial_material;      /* the surface's material (most frequent) */
    uint32_t partial_through;       /* the delta material it is seen through */
    uint32_t partial_light_through; /* the delta material the light comes through */
};

void mf_sds_analyze(const struct mf_scene *scene, const struct mf_bvh *bvh,
                    struct mf_sds_report *out);

/* What the probe found, as the warning says it: light seen and lit only
 * through smooth surfaces on at least MF_SDS_MIN_FRACTION of the probes;
 * else light lit in part through them on that share; else nothing. The
 * warning and the plan's caustic-pass item both go by it. */
enum mf_sds_finding { MF_SDS_FOUND_NONE, MF_SDS_FOUND_ONLY, MF_SDS_FOUND_PARTIAL };
enum mf_sds_finding mf_sds_finding(const struct mf_sds_report *r);

/* One sentence for the report and the user: what is missing, where, and
 * which materials; empty when nothing was found. A finding counts
 * from MF_SDS_MIN_FRACTION of the probes up; surfaces lit only through
 * delta surfaces come first, the partial finding is described only when
 * those do not count. */
void mf_sds_describe(const struct mf_scene *scene, const struct mf_sds_report *r, const char *algo,
                     char *out, size_t n);

#endif
