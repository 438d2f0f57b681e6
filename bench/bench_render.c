/* PT and BDPT throughput on the demo Cornell box at 256x256, max depth 64:
 * samples per second per core, rays per second and the share of render
 * thread time spent inside Embree (time-stamp counter around each query).
 *
 *   build/bench/bench_render [repeats] [scene.json]
 *
 * Prints a Markdown table with the median and range over the repeats. */
#include <stdio.h>
#include <stdlib.h>

#include "render/runner.h"
#include "render/scene_json.h"

struct run {
    double sps, rps, share;
};

static int cmp(const void *a, const void *b)
{
    double x = *(const double *)a, y = *(const double *)b;
    return (x > y) - (x < y);
}

static void summarize(const char *name, int threads, const struct run *r, int n)
{
    double v[3][64];
    for (int i = 0; i < n; i++) {
        v[0][i] = r[i].sps / threads;
        v[1][i] = r[i].rps / threads;
        v[2][i] = 100.0 * r[i].share;
    }
    for (int k = 0; k < 3; k++)
        qsort(v[k], (size_t)n, sizeof(double), cmp);
    printf("| %s | %d | %.0f (%.0f–%.0f) | %.2f (%.2f–%.2f) | %.0f (%.0f–%.0f) |\n", name, threads,
           v[0][n / 2], v[0][0], v[0][n - 1], v[1][n / 2] / 1e6, v[1][0] / 1e6, v[1][n - 1] / 1e6,
           v[2][n / 2], v[2][0], v[2][n - 1]);
}

int main(int argc, char **argv)
{
    int repeats = argc > 1 ? atoi(argv[1]) : 5;
    const char *path = argc > 2 ? argv[2] : MF_SOURCE_DIR "/scenes/cornell-box.json";
    if (repeats < 1 || repeats > 64)
        repeats = 5;
    char err[1024];
    struct mf_scene *scene;
    if (mf_scene_json_load(&scene, path, err, sizeof(err)) < 0) {
        fprintf(stderr, "%s\n", err);
        return 1;
    }
    mf_camera_set_resolution(&scene->camera, 256, 256);
    struct mf_bvh *bvh;
    if (mf_bvh_create(&bvh, scene, MF_BVH_MEDIUM) < 0)
        return 1;
    printf("| estimator | threads | samples/s per thread | Mrays/s per thread | "
           "time in Embree %% |\n|---|---|---|---|---|\n");
    for (int algo = 0; algo < 2; algo++)
        for (int threads = 1; threads <= 2; threads++) {
            struct run r[64];
            for (int i = 0; i < repeats; i++) {
                struct mf_runner_options opt;
                mf_runner_options_init(&opt);
                opt.algo = algo ? MF_ALGO_BDPT : MF_ALGO_PT;
                opt.spp = algo ? 4 : 16;
                opt.threads = threads;
                opt.max_depth = 64;
                opt.seed = (uint64_t)i;
                opt.profile = 1;
                struct mf_film film;
                mf_film_init(&film, 256, 256);
                struct mf_runner_result res;
                if (mf_runner_render(scene, bvh, &opt, &film, &res) < 0)
                    return 1;
                mf_film_close(&film);
                r[i].sps = (double)res.samples / res.seconds;
                r[i].rps = (double)res.rays / res.seconds;
                r[i].share = (double)res.embree_ticks / (double)res.thread_ticks;
            }
            summarize(algo ? "BDPT" : "PT", threads, r, repeats);
        }
    mf_bvh_destroy(bvh);
    mf_scene_destroy(scene);
    return 0;
}
