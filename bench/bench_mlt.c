/* MCMC throughput and equal-time error on the demo Cornell box at 256x256,
 * max depth 64.
 *
 *   build/bench/bench_mlt rates [repeats]
 *       mutations/s per thread for PSSMLT and MMLT on 1 and 2 threads, and
 *       the share of chain-thread time inside Embree.
 *   build/bench/bench_mlt equal-time REFERENCE.exr [seconds]
 *       PT, BDPT, PSSMLT and MMLT for the same wall time on 2 threads (PT and
 *       BDPT in passes of a few spp until the time is used),
 *       relMSE against the reference with the directly seen light masked,
 *       plus each MCMC run's estimated-vs-true error trace.
 *
 * Prints Markdown tables. */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "engine/engine.h"
#include "image/exr.h"
#include "render/runner.h"
#include "render/scene_json.h"

static struct mf_scene *scene;
static struct mf_bvh *bvh;

static int cmp(const void *a, const void *b)
{
    double x = *(const double *)a, y = *(const double *)b;
    return (x > y) - (x < y);
}

static void rates(int repeats)
{
    printf("| algorithm | threads | mutations/s per thread | Mrays/s per thread | time in Embree "
           "%% |\n"
           "|---|---|---|---|---|\n");
    for (int kind = 0; kind < 2; kind++)
        for (int threads = 1; threads <= 2; threads++) {
            double mps[16], rps[16], share[16];
            for (int r = 0; r < repeats; r++) {
                struct mf_engine_options o;
                mf_engine_options_init(&o);
                o.kind = kind ? MF_MLT_MMLT : MF_MLT_PSSMLT;
                o.threads = threads;
                o.max_depth = 64;
                o.seed = (uint64_t)r;
                o.mutations_per_pixel = kind ? 64 : 16;
                o.profile = 1;
                struct mf_engine_result res;
                if (mf_engine_render(scene, bvh, &o, &res) < 0)
                    exit(1);
                mps[r] = (double)res.mutations / res.chain_seconds / threads;
                rps[r] = (double)res.rays / res.chain_seconds / threads;
                share[r] = 100.0 * (double)res.embree_ticks / (double)res.thread_ticks;
                mf_engine_result_close(&res);
            }
            qsort(mps, (size_t)repeats, sizeof(double), cmp);
            qsort(rps, (size_t)repeats, sizeof(double), cmp);
            qsort(share, (size_t)repeats, sizeof(double), cmp);
            int m = repeats / 2, e = repeats - 1;
            printf("| %s | %d | %.0f (%.0f–%.0f) | %.2f (%.2f–%.2f) | %.0f (%.0f–%.0f) |\n",
                   kind ? "MMLT" : "PSSMLT", threads, mps[m], mps[0], mps[e], rps[m] / 1e6,
                   rps[0] / 1e6, rps[e] / 1e6, share[m], share[0], share[e]);
        }
}

/* relMSE per channel, (I - R)^2 / (R^2 + 0.01), over pixels not masked. */
static double relmse(const float *img, const float *ref, const unsigned char *mask, size_t n)
{
    double sum = 0.0;
    size_t used = 0;
    for (size_t p = 0; p < n; p++) {
        if (mask[p])
            continue;
        for (int c = 0; c < 3; c++) {
            double d = (double)img[3 * p + c] - (double)ref[3 * p + c];
            sum += d * d / ((double)ref[3 * p + c] * (double)ref[3 * p + c] + 0.01);
        }
        used += 3;
    }
    return sum / (double)used;
}

/* Renders passes of a few spp (new seed each) until the time is used up;
 * returns the seconds taken and the spp reached. */
static double render_for(enum mf_algo algo, double seconds, float *out, int *spp_done)
{
    struct mf_film sum;
    mf_film_init(&sum, 256, 256);
    struct mf_runner_options o;
    mf_runner_options_init(&o);
    o.algo = algo;
    o.spp = algo == MF_ALGO_PT ? 16 : 4;
    o.threads = 2;
    o.max_depth = 64;
    double took = 0.0;
    int spp = 0;
    for (uint64_t pass = 0; took < seconds; pass++) {
        o.seed = 4242 + 1000 * pass;
        struct mf_runner_result r;
        if (mf_runner_render(scene, bvh, &o, &sum, &r) < 0)
            exit(1);
        took += r.seconds;
        spp += o.spp;
    }
    mf_film_to_float(&sum, 1.0 / spp, out);
    mf_film_close(&sum);
    *spp_done = spp;
    return took;
}

static void equal_time(const char *ref_path, double seconds)
{
    int w, h;
    float *ref;
    char err[1024];
    if (mf_exr_read(ref_path, "", &w, &h, &ref, err, sizeof(err)) < 0 || w != 256 || h != 256) {
        fprintf(stderr, "reference: %s\n", err);
        exit(1);
    }
    size_t n = 256 * 256;
    float *img = malloc(3 * n * sizeof(float));
    unsigned char *mask = calloc(n, 1);
    /* The mask: pixels where an emitter is seen directly. */
    struct mf_film film;
    mf_film_init(&film, 256, 256);
    struct mf_runner_options o;
    mf_runner_options_init(&o);
    o.max_depth = 0;
    o.spp = 16;
    struct mf_runner_result rr;
    mf_runner_render(scene, bvh, &o, &film, &rr);
    size_t masked = 0;
    for (size_t p = 0; p < n; p++)
        masked += mask[p] = film.rgb[3 * p] + film.rgb[3 * p + 1] + film.rgb[3 * p + 2] > 0.0;
    mf_film_close(&film);
    printf("%zu of %zu pixels masked (light seen directly)\n\n", masked, n);
    printf("| algorithm | wall s | samples or mutations per pixel | relMSE |\n|---|---|---|---|\n");
    for (int a = 0; a < 2; a++) {
        int spp;
        double took = render_for(a ? MF_ALGO_BDPT : MF_ALGO_PT, seconds, img, &spp);
        printf("| %s | %.1f | %d | %.3g |\n", a ? "BDPT" : "PT", took, spp,
               relmse(img, ref, mask, n));
    }
    struct mf_engine_result res[2];
    for (int k = 0; k < 2; k++) {
        struct mf_engine_options e;
        mf_engine_options_init(&e);
        e.kind = k ? MF_MLT_MMLT : MF_MLT_PSSMLT;
        e.threads = 2;
        e.max_depth = 64;
        e.seed = 4242;
        e.time_budget = seconds;
        e.reference = ref;
        if (mf_engine_render(scene, bvh, &e, &res[k]) < 0)
            exit(1);
        printf("| %s | %.1f | %.0f | %.3g |\n", k ? "MMLT" : "PSSMLT", res[k].seconds,
               (double)res[k].mutations / (double)n, relmse(res[k].image, ref, mask, n));
    }
    for (int k = 0; k < 2; k++) {
        printf(
            "\n%s trace (estimated error is reference-free; true relMSE here is in luminance, "
            "unmasked):\n\n| s | mutations | est. relMSE | true relMSE | max R-hat | se(b*)/b* |\n"
            "|---|---|---|---|---|---|\n",
            k ? "MMLT" : "PSSMLT");
        size_t step = res[k].trace_count > 12 ? res[k].trace_count / 12 : 1;
        for (size_t i = 0; i < res[k].trace_count; i += step) {
            const struct mf_engine_trace *t = &res[k].trace[i];
            printf("| %.1f | %.3g | %.3g | %.3g | %.3f | %.2g |\n", t->seconds,
                   (double)t->mutations, t->est_relmse, t->true_relmse, t->max_rhat, t->b_rel_se);
        }
        mf_engine_result_close(&res[k]);
    }
    free(img);
    free(mask);
    free(ref);
}

int main(int argc, char **argv)
{
    if (argc < 2) {
        fprintf(stderr, "usage: bench_mlt rates [repeats] | equal-time REF.exr [seconds]\n");
        return 2;
    }
    char err[1024];
    if (mf_scene_json_load(&scene, MF_SOURCE_DIR "/scenes/cornell-box.json", err, sizeof(err)) <
        0) {
        fprintf(stderr, "%s\n", err);
        return 1;
    }
    mf_camera_set_resolution(&scene->camera, 256, 256);
    if (mf_bvh_create(&bvh, scene, MF_BVH_MEDIUM) < 0)
        return 1;
    if (strcmp(argv[1], "rates") == 0)
        rates(argc > 2 ? atoi(argv[2]) : 3);
    else if (strcmp(argv[1], "equal-time") == 0 && argc > 2)
        equal_time(argv[2], argc > 3 ? atof(argv[3]) : 30.0);
    else
        return 2;
    mf_bvh_destroy(bvh);
    mf_scene_destroy(scene);
    return 0;
}
