/* Error against run time on the floor-under-water scene (tests/support/
 * water.c: all of its image is specular-diffuse-specular light, and its
 * answer is computed per pixel without the renderer), for BDPT and MMLT
 * without the caustic pass and with it.
 *
 *   build/bench/bench_caustic [OUT.csv] [budgets, default 4,8,16] [algorithms]
 *
 * 128 x 128 pixels, a quad light of half-side 0.15 (small enough that a
 * diffuse bounce rarely finds it through the water), 2 threads. Writes
 * one CSV row per run, in docs/error-vs-time's columns where they apply:
 * true relMSE (epsilon 0.01) and SMAPE against the answer, the ratio of
 * the image mean to the answer's, the estimated relMSE (MMLT: the
 * report's rel_error squared, the pass's noise and bias bound included;
 * BDPT + pass: the pass's own) and the pass's noise and bias bound. */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "base/clock.h"
#include "engine/engine.h"
#include "render/caustic.h"
#include "render/film.h"
#include "render/runner.h"
#include "render/scene_json.h"
#include "stats/convergence.h"
#include "water.h"

#define RES 128
#define HALF 0.15
#define LE 200.0

struct row {
    const char *algo;
    double budget, seconds, relmse, smape, ratio, est_relmse, noise, bias;
};

static double image_mean(const float *rgb, size_t pixels)
{
    double s = 0.0;
    for (size_t p = 0; p < pixels; p++)
        s += 0.2126 * (double)rgb[3 * p] + 0.7152 * (double)rgb[3 * p + 1] +
             0.0722 * (double)rgb[3 * p + 2];
    return s / (double)pixels;
}

/* BDPT at spp sized to `seconds` from a 1-spp calibration; caustic_pass
 * leaves the pass's paths out. Adds the image to rgb. */
static int run_bdpt(const struct mf_scene *s, const struct mf_bvh *bvh, double seconds,
                    int caustic_pass, float *rgb)
{
    struct mf_runner_options o;
    mf_runner_options_init(&o);
    o.algo = MF_ALGO_BDPT;
    o.threads = 2;
    o.caustic_pass = caustic_pass;
    struct mf_film film;
    struct mf_runner_result r;
    if (mf_film_init(&film, RES, RES) < 0)
        return -1;
    o.spp = 1;
    double t0 = mf_clock_now();
    int rc = mf_runner_render(s, bvh, &o, &film, &r);
    double per = fmax(mf_clock_now() - t0, 1e-3);
    o.spp = (int)fmax(1.0, floor(seconds / per));
    o.seed = 1;
    memset(film.rgb, 0, sizeof(double) * 3 * RES * RES);
    if (rc == 0)
        rc = mf_runner_render(s, bvh, &o, &film, &r);
    for (size_t i = 0; rc == 0 && i < 3 * RES * RES; i++)
        rgb[i] += (float)(film.rgb[i] / o.spp);
    mf_film_close(&film);
    return rc;
}

static int run_pass(const struct mf_scene *s, const struct mf_bvh *bvh, double seconds, float *rgb,
                    struct row *row)
{
    struct mf_caustic_options co;
    mf_caustic_options_init(&co);
    co.max_depth = s->integrator.max_depth;
    co.rr_depth = s->integrator.rr_depth;
    co.seconds = seconds;
    co.iterations = 4096;
    co.photons = RES * RES;
    co.threads = 2;
    float *img = malloc(sizeof(float) * 3 * RES * RES);
    if (img == NULL)
        return -1;
    struct mf_caustic_result r;
    int rc = mf_caustic_render(s, bvh, &co, rgb, img, NULL, NULL, &r);
    for (size_t i = 0; rc == 0 && i < 3 * RES * RES; i++)
        rgb[i] += img[i];
    row->noise = r.noise_relmse;
    row->bias = r.bias_relmse;
    row->est_relmse = r.noise_relmse + r.bias_relmse;
    free(img);
    return rc;
}

static int run_mmlt(const struct mf_scene *s, const struct mf_bvh *bvh, double seconds,
                    enum mf_caustics caustics, float *rgb, struct row *row)
{
    struct mf_engine_options o;
    mf_engine_options_init(&o);
    o.kind = MF_MLT_MMLT;
    o.threads = 2;
    o.time_budget = seconds;
    o.caustics = caustics;
    struct mf_engine_result r;
    int rc = mf_engine_render(s, bvh, &o, &r);
    if (rc < 0)
        return rc;
    memcpy(rgb, r.image, sizeof(float) * 3 * RES * RES);
    row->est_relmse = r.rel_error * r.rel_error;
    row->noise = r.caustic_on ? r.caustic.noise_relmse : (double)NAN;
    row->bias = r.caustic_on ? r.caustic.bias_relmse : (double)NAN;
    mf_engine_result_close(&r);
    return 0;
}

static int measure(const struct mf_scene *s, const struct mf_bvh *bvh, const float *ref,
                   double ref_mean, const char *algo, double budget, struct row *row)
{
    float *rgb = calloc(3 * RES * RES, sizeof(float));
    if (rgb == NULL)
        return -1;
    *row = (struct row){.algo = algo,
                        .budget = budget,
                        .est_relmse = (double)NAN,
                        .noise = (double)NAN,
                        .bias = (double)NAN};
    double t0 = mf_clock_now();
    int rc;
    if (strcmp(algo, "bdpt") == 0) {
        rc = run_bdpt(s, bvh, budget, 0, rgb);
    } else if (strcmp(algo, "bdpt+caustics") == 0) {
        rc = run_bdpt(s, bvh, 0.5 * budget, 1, rgb);
        if (rc == 0)
            rc = run_pass(s, bvh, 0.5 * budget, rgb, row);
    } else {
        rc = run_mmlt(s, bvh, budget, strcmp(algo, "mmlt") == 0 ? MF_CAUSTICS_OFF : MF_CAUSTICS_ON,
                      rgb, row);
    }
    row->seconds = mf_clock_now() - t0;
    struct mf_conv_metrics m;
    mf_conv_compare(rgb, ref, RES * RES, &m);
    row->relmse = m.relmse;
    row->smape = m.smape;
    row->ratio = image_mean(rgb, RES * RES) / ref_mean;
    free(rgb);
    return rc;
}

/* Whether name is one of the comma-separated list's entries (NULL: all). */
static int listed(const char *list, const char *name)
{
    if (list == NULL)
        return 1;
    size_t n = strlen(name);
    for (const char *p = list; p; p = strchr(p, ',') ? strchr(p, ',') + 1 : NULL)
        if (strncmp(p, name, n) == 0 && (p[n] == ',' || p[n] == '\0'))
            return 1;
    return 0;
}

int main(int argc, char **argv)
{
    const char *out = argc > 1 ? argv[1] : "water-caustic.csv";
    char budgets[256];
    snprintf(budgets, sizeof(budgets), "%s", argc > 2 ? argv[2] : "4,8,16");
    char json[4096], err[512];
    water_scene_json(HALF, LE, RES, json, sizeof(json));
    struct mf_scene *s;
    struct mf_bvh *bvh;
    if (mf_scene_json_parse(&s, json, "water", ".", err, sizeof(err)) < 0) {
        fprintf(stderr, "bench_caustic: %s\n", err);
        return 1;
    }
    if (mf_bvh_create(&bvh, s, MF_BVH_MEDIUM) < 0)
        return 1;
    float *ref = malloc(sizeof(float) * 3 * RES * RES);
    if (ref == NULL)
        return 1;
    for (int y = 0; y < RES; y++)
        for (int x = 0; x < RES; x++) {
            float v = (float)water_reference_pixel(&s->camera, x, y, HALF, LE);
            for (int k = 0; k < 3; k++)
                ref[3 * ((size_t)y * RES + (size_t)x) + (size_t)k] = v;
        }
    double ref_mean = image_mean(ref, RES * RES);
    FILE *f = fopen(out, "w");
    if (f == NULL) {
        fprintf(stderr, "bench_caustic: cannot write %s\n", out);
        return 1;
    }
    fprintf(f, "scene,algorithm,budget_s,seconds,relmse,smape,mean_ratio,est_relmse,"
               "caustic_noise_relmse,caustic_bias_relmse\n");
    const char *algos[] = {"bdpt", "bdpt+caustics", "mmlt", "mmlt+caustics"};
    const char *only = argc > 3 ? argv[3] : NULL; /* a comma list, else all */
    for (size_t a = 0; a < sizeof(algos) / sizeof(algos[0]); a++)
        for (char *tok = listed(only, algos[a]) ? budgets : NULL, *next; tok && *tok; tok = next) {
            next = strchr(tok, ',');
            double budget = atof(tok);
            struct row r;
            if (measure(s, bvh, ref, ref_mean, algos[a], budget, &r) < 0) {
                fprintf(stderr, "bench_caustic: %s failed\n", algos[a]);
                return 1;
            }
            fprintf(f, "water-caustic,%s,%g,%.3f,%.6g,%.6g,%.4f,%.6g,%.6g,%.6g\n", r.algo, r.budget,
                    r.seconds, r.relmse, r.smape, r.ratio, r.est_relmse, r.noise, r.bias);
            printf("%-14s %5.1f s budget: %6.2f s, relMSE %.4g, mean ratio %.4f, est %.4g\n",
                   r.algo, r.budget, r.seconds, r.relmse, r.ratio, r.est_relmse);
            fflush(stdout);
            if (next)
                next++;
        }
    fclose(f);
    free(ref);
    mf_bvh_destroy(bvh);
    mf_scene_destroy(s);
    return 0;
}
