#include "admission.h"

#include <math.h>
#include <stdio.h>

#include "base/error.h"

#include "net/frame.h"
#include "net/wire.h"

uint64_t mf_admission_max_mutations(size_t chains, double seconds)
{
    double n =
        (double)(chains > 0 ? chains : 1) * MF_ADMISSION_CHAIN_RATE * (fmax(seconds, 0.0) + 1.0);
    return n >= 1e18 ? (uint64_t)1e18 : (uint64_t)n;
}

/* Limits of one submitted job (docs/security.md): each bounds what a
 * Submit can make the coordinator allocate or compute. */
#define MF_ADMISSION_MAX_SECONDS 1e7 /* time budget, s (~116 days) */
#define MF_ADMISSION_MAX_MPP 1e9     /* mutations per pixel */
#define MF_ADMISSION_MAX_DEPTH 1024
#define MF_ADMISSION_MAX_POOL (1 << 24) /* pool samples over all classes (64 MiB of weights) */
#define MF_ADMISSION_MAX_FILM_BYTES (4.0 * (1u << 30)) /* the groups' films */

int mf_admission_job_options(struct mf_engine_options *e, const Metrofarm__V1__JobOptions *o,
                             char *why, size_t n)
{
    mf_engine_options_init(e);
    if (o == NULL) {
        snprintf(why, n, "submit without options");
        return MF_EINVAL;
    }
    int rc = mf_wire_options_from_msg(e, o, why, n);
    if (rc < 0)
        return rc;
    if (!(o->time_budget >= 0 && o->target_rel_error >= 0 && o->mutations_per_pixel >= 0) ||
        !(o->time_budget > 0 || o->target_rel_error > 0 || o->mutations_per_pixel > 0)) {
        snprintf(why, n, "set a time budget, a target relative error or mutations per pixel");
        return MF_EINVAL;
    }
    if (o->time_budget > MF_ADMISSION_MAX_SECONDS) {
        snprintf(why, n, "time budget %g s is over %g s", o->time_budget, MF_ADMISSION_MAX_SECONDS);
        return MF_EINVAL;
    }
    if (o->target_rel_error > 1.0) {
        snprintf(why, n, "target relative error %g is over 1", o->target_rel_error);
        return MF_EINVAL;
    }
    if (o->mutations_per_pixel > MF_ADMISSION_MAX_MPP) {
        snprintf(why, n, "%g mutations per pixel is over %g", o->mutations_per_pixel,
                 MF_ADMISSION_MAX_MPP);
        return MF_EINVAL;
    }
    if (e->groups < 2 || e->groups > 256 || o->chains > 1u << 20 ||
        (o->chains > 0 && o->chains < (unsigned)e->groups)) {
        snprintf(why, n, "groups must be 2..256 and chains at least the number of groups");
        return MF_EINVAL;
    }
    if (o->max_depth > MF_ADMISSION_MAX_DEPTH) {
        snprintf(why, n, "max depth %d is over %d", o->max_depth, MF_ADMISSION_MAX_DEPTH);
        return MF_EINVAL;
    }
    /* The pool holds pool_size weights per depth class; the product is
     * checked once the scene's depth is known (job_limits). */
    if (o->pool_size > MF_ADMISSION_MAX_POOL) {
        snprintf(why, n, "pool size %llu is over %d samples", (unsigned long long)o->pool_size,
                 MF_ADMISSION_MAX_POOL);
        return MF_EINVAL;
    }
    if (!(o->rhat_max <= 1000.0)) {
        snprintf(why, n, "R-hat limit %g is not a number up to 1000", o->rhat_max);
        return MF_EINVAL;
    }
    return 0;
}

/* What a job costs once its scene is loaded: the pool's weights (one
 * class per depth for MMLT) and the groups' films (double RGB). */
int mf_admission_job_limits(const struct mf_engine_options *opt, const struct mf_scene *scene,
                            char *why, size_t n)
{
    int depth = opt->max_depth >= 0 ? opt->max_depth : scene->integrator.max_depth;
    if (opt->kind == MF_MLT_MMLT && depth > MF_ADMISSION_MAX_DEPTH) {
        snprintf(why, n, "the scene's max depth %d is over %d for mmlt", depth,
                 MF_ADMISSION_MAX_DEPTH);
        return MF_EINVAL;
    }
    double classes = opt->kind == MF_MLT_MMLT ? depth + 1.0 : 1.0;
    if ((double)opt->pool.size * classes > MF_ADMISSION_MAX_POOL) {
        snprintf(why, n, "pool size %zu x %.0f depth classes is over %d samples", opt->pool.size,
                 classes, MF_ADMISSION_MAX_POOL);
        return MF_EINVAL;
    }
    double pixels = (double)scene->camera.width * (double)scene->camera.height;
    double film = pixels * opt->groups * 3.0 * sizeof(double);
    if (film > MF_ADMISSION_MAX_FILM_BYTES) {
        snprintf(why, n, "%d groups of %dx%d films need %.1f GiB, over %.0f GiB", opt->groups,
                 scene->camera.width, scene->camera.height, film / (1u << 30),
                 MF_ADMISSION_MAX_FILM_BYTES / (1u << 30));
        return MF_EINVAL;
    }
    return 0;
}
