/* Ray queries against a finalized scene. The only module that talks to
 * Embree; everything else sees mf_hit.
 *
 * A bvh borrows the scene: the scene must outlive it. Queries are
 * thread-safe; each thread passes its own mf_trace_stats. */
#ifndef MF_RENDER_BVH_H
#define MF_RENDER_BVH_H

#include <stdint.h>

#include "render/scene.h"

struct mf_bvh;

enum mf_bvh_quality { MF_BVH_LOW, MF_BVH_MEDIUM, MF_BVH_HIGH };

struct mf_hit {
    float t;
    struct mf_v3 p;
    struct mf_v3 n;  /* unit geometric normal: triangle winding, sphere outward */
    struct mf_v3 ns; /* unit shading normal (interpolated vertex normals, else n), n's side */
    float u, v;      /* texture coordinates; 0 when the material has no textures */
    float err;       /* bound on the rounding error in p; see render/ray.h */
    uint32_t material;
    int32_t light; /* index into scene->lights, or -1 */
    uint32_t prim; /* triangle or sphere index */
    int sphere;    /* 1 when prim is a sphere */
};

/* Per-thread counters. profile != 0 also times the Embree calls (with the
 * time-stamp counter, for benchmarks). */
struct mf_trace_stats {
    uint64_t rays;
    uint64_t embree_ticks;
    int profile;
};

int mf_bvh_create(struct mf_bvh **out, const struct mf_scene *scene, enum mf_bvh_quality quality);
void mf_bvh_destroy(struct mf_bvh *bvh);

/* mf_bvh_intersect and mf_bvh_occluded with o and d by address. The
 * by-value forms below are inline wrappers: a 12-byte vector passed by
 * value arrives in two SSE registers, and the callee's own copy of it was
 * read back across two stores (a stalled store-to-load forward on every
 * ray); the caller's copy for the address is read a float at a time. */
int mf_bvh_intersect_at(const struct mf_bvh *bvh, const struct mf_v3 *o, const struct mf_v3 *d,
                        float tmax, struct mf_hit *hit, struct mf_trace_stats *stats);
int mf_bvh_occluded_at(const struct mf_bvh *bvh, const struct mf_v3 *o, const struct mf_v3 *d,
                       float tmax, struct mf_trace_stats *stats);

/* Closest hit along o + t d for t in (0, tmax). Returns 1 on a hit. d need not
 * be unit length; hit->t is in units of d. */
static inline int mf_bvh_intersect(const struct mf_bvh *bvh, struct mf_v3 o, struct mf_v3 d,
                                   float tmax, struct mf_hit *hit, struct mf_trace_stats *stats)
{
    return mf_bvh_intersect_at(bvh, &o, &d, tmax, hit, stats);
}

/* Returns 1 if anything lies on o + t d for t in (0, tmax). */
static inline int mf_bvh_occluded(const struct mf_bvh *bvh, struct mf_v3 o, struct mf_v3 d,
                                  float tmax, struct mf_trace_stats *stats)
{
    return mf_bvh_occluded_at(bvh, &o, &d, tmax, stats);
}

/* Reads the time-stamp counter the profile mode uses. */
uint64_t mf_bvh_ticks(void);

#endif
