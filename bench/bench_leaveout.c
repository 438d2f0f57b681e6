/* What leaving out what a scene does not need saves (engine/plan.h), each
 * measured against --keep-all side by side in one run: the two settings
 * alternate, `repeats` times (default 5), and the table gives the median
 * and range of kept / left out (above 1: leaving out helped).
 *
 *   build/bench/bench_leaveout [repeats]
 *
 *   pool sizing     the demo box at 256x256, MMLT (64 depth classes) and
 *                   PSSMLT: samples drawn for the pool and its seconds
 *   separate pass   a room lit from above the frame, 256x256, MMLT: seconds
 *                   of the separate pass
 *   s = 0           a room lit by a point light, 128x128: BDPT samples per
 *                   second (2 threads, 16 spp), and MMLT's estimated relMSE
 *                   after the same number of mutations
 *
 * Prints a Markdown table. */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "engine/engine.h"
#include "render/runner.h"
#include "render/scene_json.h"

#define ROOM(LIGHT)                                                                                \
    "{\"camera\": {\"position\": [0, 0, -0.9], \"look_at\": [0, 0, 1], \"fov\": 70,"               \
    " \"resolution\": [256, 256]}, \"integrator\": {\"max_depth\": 16},"                           \
    " \"materials\": {\"w\": {\"type\": \"diffuse\", \"albedo\": 0.7}},"                           \
    " \"shapes\": [{\"type\": \"box\", \"min\": [-1, -1, -1], \"max\": [1, 1, 1], \"inward\": "    \
    "true, \"material\": \"w\"}" LIGHT

static const char *const out_of_frame =
    ROOM(", {\"type\": \"quad\", \"emission\": 40, \"vertices\": [[-0.2, 0.99, -0.2], [0.2, 0.99, "
         "-0.2], [0.2, 0.99, 0.2], [-0.2, 0.99, 0.2]]}]}");
static const char *const point_lit = ROOM(
    "], \"lights\": [{\"type\": \"point\", \"position\": [0.3, 0.8, 0.2], \"intensity\": 5}]}");

static int cmp(const void *a, const void *b)
{
    double x = *(const double *)a, y = *(const double *)b;
    return (x > y) - (x < y);
}

struct measure {
    double kept[32], left[32];
};

/* The ratio is kept / left out, or its inverse for measures where more is
 * better (rates), so that a ratio above 1 always means leaving out helped. */
static void row(const char *item, const char *scene, const char *what, struct measure *m, int n,
                int more_is_better)
{
    double ratio[32];
    for (int i = 0; i < n; i++)
        ratio[i] = more_is_better ? m->left[i] / m->kept[i] : m->kept[i] / m->left[i];
    qsort(m->kept, (size_t)n, sizeof(double), cmp);
    qsort(m->left, (size_t)n, sizeof(double), cmp);
    qsort(ratio, (size_t)n, sizeof(double), cmp);
    printf("| %s | %s | %s | %.4g | %.4g | %.2f (%.2f–%.2f) |\n", item, scene, what, m->kept[n / 2],
           m->left[n / 2], ratio[n / 2], ratio[0], ratio[n - 1]);
    fflush(stdout);
}

static void load(const char *text, const char *path, struct mf_scene **s, struct mf_bvh **b,
                 int res)
{
    char err[1024];
    int rc = text ? mf_scene_json_parse(s, text, "bench", NULL, err, sizeof(err))
                  : mf_scene_json_load(s, path, err, sizeof(err));
    if (rc < 0) {
        fprintf(stderr, "%s\n", err);
        exit(1);
    }
    mf_camera_set_resolution(&(*s)->camera, res, res);
    if (mf_bvh_create(b, *s, MF_BVH_MEDIUM) < 0)
        exit(1);
}

static void engine(const struct mf_scene *s, const struct mf_bvh *b, enum mf_mlt_kind kind,
                   int keep_all, uint64_t seed, double mpp, struct mf_engine_result *res)
{
    struct mf_engine_options o;
    mf_engine_options_init(&o);
    o.kind = kind;
    o.keep_all = keep_all;
    o.seed = seed;
    o.threads = 2;
    o.mutations_per_pixel = mpp;
    if (mf_engine_render(s, b, &o, res) < 0)
        exit(1);
}

int main(int argc, char **argv)
{
    int n = argc > 1 ? atoi(argv[1]) : 5;
    if (n < 1 || n > 32)
        n = 5;
    printf("| left out | scene | measure | kept | left out | kept / left out, median "
           "(range) |\n|---|---|---|---|---|---|\n");
    struct mf_scene *s;
    struct mf_bvh *b;
    struct mf_engine_result r;

    load(NULL, MF_SOURCE_DIR "/scenes/cornell-box.json", &s, &b, 256);
    for (int kind = 1; kind >= 0; kind--) {
        struct measure drawn, secs;
        for (int i = 0; i < n; i++)
            for (int keep = 0; keep < 2; keep++) {
                engine(s, b, kind, keep, (uint64_t)i, 0.01, &r);
                size_t d = r.pool_stats.total + r.pool_stats.pilot_total;
                (keep ? drawn.kept : drawn.left)[i] = (double)d;
                (keep ? secs.kept : secs.left)[i] = r.pool_seconds;
                mf_engine_result_close(&r);
            }
        const char *scene = kind ? "demo box 256², MMLT" : "demo box 256², PSSMLT";
        row("pool past its se(b*) target", scene, "samples drawn", &drawn, n, 0);
        row("pool past its se(b*) target", scene, "pool seconds", &secs, n, 0);
    }
    mf_bvh_destroy(b);
    mf_scene_destroy(s);

    load(out_of_frame, NULL, &s, &b, 256);
    {
        struct measure secs;
        for (int i = 0; i < n; i++)
            for (int keep = 0; keep < 2; keep++) {
                engine(s, b, MF_MLT_MMLT, keep, (uint64_t)i, 0.01, &r);
                /* The separate pass is the first stage: its time is all
                 * of direct_seconds (0 when left out, but the floor of a
                 * ratio needs a positive number: 1 microsecond). */
                (keep ? secs.kept : secs.left)[i] = fmax(r.direct_seconds, 1e-6);
                mf_engine_result_close(&r);
            }
        row("separate pass", "room lit from above the frame, 256²", "pass seconds", &secs, n, 0);
    }
    mf_bvh_destroy(b);
    mf_scene_destroy(s);

    load(point_lit, NULL, &s, &b, 128);
    {
        struct measure rate, err;
        for (int i = 0; i < n; i++)
            for (int keep = 0; keep < 2; keep++) {
                struct mf_film film;
                if (mf_film_init(&film, 128, 128) < 0)
                    return 1;
                struct mf_runner_options ro;
                mf_runner_options_init(&ro);
                ro.algo = MF_ALGO_BDPT;
                ro.spp = 16;
                ro.threads = 2;
                ro.seed = (uint64_t)i;
                ro.keep_all = keep;
                struct mf_runner_result rr;
                if (mf_runner_render(s, b, &ro, &film, &rr) < 0)
                    return 1;
                mf_film_close(&film);
                (keep ? rate.kept : rate.left)[i] = (double)rr.samples / rr.seconds;
                engine(s, b, MF_MLT_MMLT, keep, (uint64_t)i, 256, &r);
                (keep ? err.kept : err.left)[i] = r.est_relmse;
                mf_engine_result_close(&r);
            }
        row("BDPT s = 0", "point-lit room, 128²", "BDPT samples/s", &rate, n, 1);
        row("BDPT s = 0", "point-lit room, 128²", "MMLT est. relMSE, 256 mutations/px", &err, n, 0);
    }
    mf_bvh_destroy(b);
    mf_scene_destroy(s);
    return 0;
}
