/* The caustic pass's photon map (render/caustic.h): photons traced from
 * the lights and stored where they land on a non-delta surface right
 * after a delta one, sorted into a hash grid for one radius, and gathered
 * around the points the camera sees. Included by caustic.c and
 * caustic_map.c alone. A map belongs to one thread; the scene, the BVH and
 * the options are borrowed. */
#ifndef MF_RENDER_CAUSTIC_MAP_H
#define MF_RENDER_CAUSTIC_MAP_H

#include "base/rng.h"
#include "render/caustic.h"
#include "render/surface.h"

struct caustic_photon {
    struct mf_v3 p;
    struct mf_v3 wi; /* unit, towards the vertex the photon came from */
    struct mf_rgb beta;
    int depth; /* scattering vertices from the light up to and including this one */
};

/* A camera ray's first non-delta hit behind at least one delta vertex. */
struct caustic_visible {
    struct mf_v3 p, n;
    struct mf_frame frame;
    struct mf_v3 wo_local;
    struct mf_rgb beta;
    struct mf_material mat;
    int depth;  /* k: its index on the path (the camera is 0) */
    float dist; /* the camera path's length up to here */
    uint32_t pixel;
};

struct caustic_map {
    struct caustic_photon *photons, *sorted;
    size_t count, cap; /* photons stored */
    uint32_t *start;   /* hash table: bucket b holds sorted[start[b] .. start[b + 1]) */
    size_t buckets;
};

/* One photon path from the lights, stored at every non-delta hit right
 * after a delta surface (appended to m->photons). Returns 0 or MF_ENOMEM. */
int caustic_map_trace(struct caustic_map *m, const struct mf_scene *s, const struct mf_bvh *bvh,
                      const struct mf_caustic_options *opt, struct mf_rng *rng,
                      struct mf_trace_stats *stats);

/* Sorts the first m->count photons into the grid for gathers of this
 * radius. Returns 0 or MF_ENOMEM. */
int caustic_map_build(struct caustic_map *m, double radius);

/* The photons within r of v, unnormalized; *inner gets those within
 * r_inner. The grid must have been built for r. */
struct mf_rgb caustic_map_gather(const struct caustic_map *m, const struct caustic_visible *v,
                                 double r, double r_inner, const struct mf_caustic_options *opt,
                                 struct mf_rgb *inner);

/* Frees the map's arrays (not the map). */
void caustic_map_close(struct caustic_map *m);

#endif
