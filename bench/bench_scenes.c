/* How metrofarm does on the published pbrt-v4 scenes (../shared/scenes).
 *
 *   build/bench/bench_scenes scene DIR OUT [--seconds S] [--size N]
 *                            [--batches B] [--runs R] [--max-depth D]
 *                            [--rr-depth D] [--seed K]
 *       Loads DIR/scene-v4.pbrt (timing the load and the BVH build, and the
 *       process's peak resident memory after each), then renders it at N
 *       pixels on the longer side (default 192, the reference's aspect) at
 *       the scene's own max depth (or --max-depth; --rr-depth moves the
 *       start of Russian roulette) with PT, BDPT and MMLT for S seconds each
 *       (default 20): PT and BDPT in B batches (default 8) of independent
 *       seeds, MMLT in R independent in-process jobs (default 8) of S / R
 *       seconds; --seed K moves every batch's and job's seed (default 0).
 *       Writes OUT/NAME/{pt,bdpt,mmlt,ref}.exr (ref: the reference
 *       box-filtered to the render's size), every batch's tile means to
 *       OUT/NAME/tiles-{pt,bdpt,mmlt}.txt, a Markdown table row to
 *       OUT/NAME.row and the details to stdout. One scene per process, so
 *       the peak memory is that scene's alone.
 *   build/bench/bench_scenes sheet OUT.png OUT NAME...
 *       The contact sheet: one row per scene, PT | BDPT | MMLT | reference,
 *       tone-mapped as the previews are (exposure 0). A missing image is a
 *       dark red cell.
 *   build/bench/bench_scenes judge OUT/NAME
 *       Judges a scene's renders again from the per-batch tile means that
 *       `scene` wrote to OUT/NAME/tiles-{pt,bdpt,mmlt}.txt.
 *   build/bench/bench_scenes ply FILE...
 *       Per PLY file: the time to read its bytes once and the time
 *       mf_ply_read takes, per MB (a Markdown table).
 *
 * Agreement is judged per 16x16 tile by mf_tiles_compare at family-wise
 * rate 1e-3, as the render tests judge it; against MMLT, whose jobs each
 * carry their own normalisation error, the image means and the tiles of
 * each image over its mean are judged apart (scenes_verdict.c). The mean
 * against the reference leaves out pixels near emitters
 * (mf_conv_mask_bright, as `metrofarm compare --mask-above` does). */
#include <errno.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/resource.h>
#include <sys/stat.h>
#include <unistd.h>

#include "base/clock.h"
#include "base/error.h"
#include "engine/engine.h"
#include "image/exr.h"
#include "render/runner.h"
#include "render/scene_file.h"
#include "scenes.h"
#include "stats/convergence.h"
#include "stats/tiles.h"

/* Mask ring at the reduced size: the reference's filtered emitter edges
 * shrink to about a pixel when box-filtered 5-7 times. */
#define MASK_RING 1

/* The scenes the shared README calls complete: only these are compared
 * with their reference in mean. */
static const char *const complete_scenes[] = {"cornell-box", "veach-mis", "coffee",
                                              "volumetric-caustic"};

struct options {
    double seconds;
    int size, batches, runs;
    int max_depth, rr_depth; /* < 0: the scene's */
    uint64_t seed;           /* offsets every batch's and job's seed */
};

/* Peak resident memory of this process so far, in MiB. */
static double peak_mib(void)
{
    struct rusage ru;
    getrusage(RUSAGE_SELF, &ru);
    return (double)ru.ru_maxrss / 1024.0; /* kB on Linux */
}

/* Area-weighted box filter of a sw x sh RGB image onto dw x dh, for any
 * (also non-integer) ratio: each output pixel averages the source area it
 * covers. */
static void box_downsample(const float *src, int sw, int sh, float *dst, int dw, int dh)
{
    double fx = (double)sw / dw, fy = (double)sh / dh;
    for (int y = 0; y < dh; y++)
        for (int x = 0; x < dw; x++) {
            double y0 = y * fy, y1 = (y + 1) * fy, x0 = x * fx, x1 = (x + 1) * fx;
            double sum[3] = {0, 0, 0}, wsum = 0.0;
            for (int sy = (int)y0; sy < sh && sy < y1; sy++) {
                double wy = fmin(y1, sy + 1.0) - fmax(y0, (double)sy);
                for (int sx = (int)x0; sx < sw && sx < x1; sx++) {
                    double wx = fmin(x1, sx + 1.0) - fmax(x0, (double)sx);
                    const float *p = src + 3 * ((size_t)sy * sw + sx);
                    for (int c = 0; c < 3; c++)
                        sum[c] += wx * wy * (double)p[c];
                    wsum += wx * wy;
                }
            }
            for (int c = 0; c < 3; c++)
                dst[3 * ((size_t)y * dw + x) + c] = (float)(sum[c] / wsum);
        }
}

/* PT or BDPT: a one-spp batch to measure the speed, then `batches`
 * batches of as many spp as fill the time. */
static int run_runner(const struct mf_scene *scene, const struct mf_bvh *bvh, enum mf_algo algo,
                      const struct options *o, const unsigned char *keep, struct scenes_result *r)
{
    int w = scene->camera.width, h = scene->camera.height;
    struct mf_runner_options ro;
    mf_runner_options_init(&ro);
    ro.algo = algo;
    ro.spp = 1;
    ro.seed = 7;
    struct mf_film film;
    float *rgb = malloc(3 * (size_t)w * h * sizeof(float));
    int rc = rgb ? mf_film_init(&film, w, h) : MF_ENOMEM;
    if (rc < 0) {
        free(rgb);
        return rc;
    }
    struct mf_runner_result res;
    if ((rc = mf_runner_render(scene, bvh, &ro, &film, &res)) < 0)
        goto done;
    double per_batch = o->seconds / o->batches;
    ro.spp = (int)fmax(1.0, fmin(floor(per_batch / fmax(res.seconds, 1e-6)), 1 << 20));
    for (int b = 0; b < o->batches && rc == 0; b++) {
        mf_film_clear(&film);
        ro.seed = 1000u + 1000u * (uint64_t)b + 1000003u * o->seed;
        if ((rc = mf_runner_render(scene, bvh, &ro, &film, &res)) < 0)
            break;
        r->seconds += res.seconds;
        r->work += (double)res.samples;
        r->nonfinite += res.nonfinite + film.nonfinite;
        mf_film_to_float(&film, 1.0 / ro.spp, rgb);
        rc = scenes_result_add(r, rgb, keep, w, h, o->batches);
    }
    r->per_pixel = (double)ro.spp * o->batches;
    r->ran = rc == 0;
done:
    mf_film_close(&film);
    free(rgb);
    return rc;
}

static const char *stop_name(enum mf_engine_stop s)
{
    switch (s) {
    case MF_STOP_MUTATIONS:
        return "mutations";
    case MF_STOP_TIME:
        return "time";
    case MF_STOP_CONVERGED:
        return "converged";
    case MF_STOP_NO_LIGHT:
        return "no light";
    }
    return "?";
}

/* MMLT: `runs` independent jobs of seconds / runs each. */
static int run_mmlt(const struct mf_scene *scene, const struct mf_bvh *bvh, const struct options *o,
                    const unsigned char *keep, struct scenes_result *r)
{
    int w = scene->camera.width, h = scene->camera.height;
    uint64_t mismatches = 0, no_light = 0;
    for (int k = 0; k < o->runs; k++) {
        struct mf_engine_options eo;
        mf_engine_options_init(&eo);
        eo.kind = MF_MLT_MMLT;
        eo.seed = 1 + (uint64_t)k + 1000003u * o->seed;
        eo.time_budget = o->seconds / o->runs;
        struct mf_engine_result res;
        int rc = mf_engine_render(scene, bvh, &eo, &res);
        if (rc < 0)
            return rc;
        printf("  mmlt run %d: %.2f s (pool %.2f, separate pass %.2f, chains %.2f), %.4g "
               "mutations, stop: %s, b* %.5g +- %.2g, image mean %.5g +- %.2g\n",
               k, res.seconds, res.pool_seconds, res.direct_seconds, res.chain_seconds,
               (double)res.mutations, stop_name(res.stop), res.pool_stats.b, res.pool_stats.se,
               res.image_mean, res.image_mean_se);
        r->seconds += res.chain_seconds;
        r->work += (double)res.mutations;
        r->nonfinite += res.nonfinite + res.film_nonfinite;
        mismatches += res.replay_mismatches;
        no_light += res.stop == MF_STOP_NO_LIGHT;
        rc = scenes_result_add(r, res.image, keep, w, h, o->runs);
        mf_engine_result_close(&res);
        if (rc < 0)
            return rc;
    }
    r->per_pixel = r->work / ((double)w * h);
    if (mismatches || no_light)
        snprintf(r->note, sizeof(r->note), "%llu replay mismatches, %llu runs found no light",
                 (unsigned long long)mismatches, (unsigned long long)no_light);
    r->ran = 1;
    return 0;
}

static void mean_se(const double *v, int n, double *mean, double *se)
{
    double s = 0.0, s2 = 0.0;
    for (int i = 0; i < n; i++) {
        s += v[i];
        s2 += v[i] * v[i];
    }
    *mean = s / n;
    double var = n > 1 ? (s2 / n - *mean * *mean) * n / (n - 1) : 0.0;
    *se = sqrt(fmax(var, 0.0) / n);
}

/* A Markdown cell can hold no '|' and no newline. */
static void cell_text(char *dst, size_t size, const char *src)
{
    size_t i = 0;
    for (; *src && *src != '\n' && i + 2 < size; src++) {
        if (*src == '|')
            dst[i++] = '\\';
        dst[i++] = *src;
    }
    dst[i] = '\0';
}

static int is_complete(const char *name)
{
    for (size_t i = 0; i < sizeof(complete_scenes) / sizeof(complete_scenes[0]); i++)
        if (strcmp(name, complete_scenes[i]) == 0)
            return 1;
    return 0;
}

static int write_exr(const char *dir, const char *name, int w, int h, const float *rgb)
{
    char path[4096];
    snprintf(path, sizeof(path), "%s/%s.exr", dir, name);
    struct mf_exr_layer layer = {"", rgb};
    int rc = mf_exr_write(path, w, h, &layer, 1);
    if (rc < 0)
        fprintf(stderr, "bench_scenes: cannot write %s: %s\n", path, mf_strerror(rc));
    return rc;
}

/* Half the dimmest area light's luminance: a reference pixel brighter
 * than that sees an emitter (or its mirror image). -1 (no mask) without
 * area lights. */
static double emitter_threshold(const struct mf_scene *scene)
{
    double lo = INFINITY;
    for (size_t i = 0; i < scene->light_count; i++) {
        const struct mf_light *l = &scene->lights[i];
        if (l->type != MF_LIGHT_TRIANGLE && l->type != MF_LIGHT_SPHERE)
            continue;
        double y = 0.2126 * (double)l->radiance.r + 0.7152 * (double)l->radiance.g +
                   0.0722 * (double)l->radiance.b;
        if (y > 0.0 && y < lo)
            lo = y;
    }
    return isfinite(lo) ? 0.5 * lo : -1.0;
}

/* Each tile's mean over the reference's, as a grid in the log: where an
 * image differs from its reference. */
static void print_ratio_grid(const struct scenes_result *r, const float *ref, int w, int h)
{
    struct mf_tiles t;
    double *lum = malloc((size_t)w * h * sizeof(double));
    if (lum == NULL || mf_tiles_init(&t, w, h, TILE) < 0) {
        free(lum);
        return;
    }
    for (size_t p = 0; p < (size_t)w * h; p++)
        lum[p] = scenes_lum(ref + 3 * p);
    mf_tiles_add(&t, lum);
    mf_tiles_finish(&t);
    printf("  %s / reference per %dx%d tile:\n", r->name, TILE, TILE);
    for (int y = 0; y < t.tiles_y; y++) {
        printf("   ");
        for (int x = 0; x < t.tiles_x; x++) {
            int i = y * t.tiles_x + x;
            printf(" %5.2f", t.mean[i] > 0 ? r->tiles.mean[i] / t.mean[i] : 0.0);
        }
        printf("\n");
    }
    mf_tiles_close(&t);
    free(lum);
}

static void ratio_cell(char *dst, size_t size, const struct scenes_result *r, double ref_mean,
                       int compared)
{
    if (!r->ran) {
        snprintf(dst, size, "–");
        return;
    }
    double m, se;
    mean_se(r->masked, r->batches, &m, &se);
    printf("  %s: masked mean %.6g +- %.2g, reference %.6g: ratio %.4f +- %.4f\n", r->name, m, se,
           ref_mean, m / ref_mean, se / ref_mean);
    if (compared)
        snprintf(dst, size, "%.3f ± %.3f", m / ref_mean, se / ref_mean);
    else
        snprintf(dst, size, "not compared");
}

static void rate_cell(char *dst, size_t size, const struct scenes_result *r, const char *unit,
                      const char *per)
{
    if (!r->ran) {
        snprintf(dst, size, "–");
        return;
    }
    snprintf(dst, size, "%.3g %s/s, %.0f %s", r->work / fmax(r->seconds, 1e-9), unit, r->per_pixel,
             per);
}

struct scene_row {
    char name[256], loads[512];
    double load_s, bvh_s, mib_load, mib_bvh, mib_end;
    size_t triangles, spheres;
    int loaded;
};

static void write_row(const char *out, const struct scene_row *s, struct scenes_result *alg,
                      double ref_mean, int compared)
{
    char rate[3][128], ratio[3][128], tiles[2][256], notes[1024] = "";
    const char *units[3] = {"samples", "samples", "mutations"};
    const char *per[3] = {"spp", "spp", "per pixel"};
    for (int a = 0; a < 3; a++) {
        rate_cell(rate[a], sizeof(rate[a]), &alg[a], units[a], per[a]);
        ratio_cell(ratio[a], sizeof(ratio[a]), &alg[a], ref_mean, compared);
        size_t len = strlen(notes);
        if (alg[a].nonfinite)
            snprintf(notes + len, sizeof(notes) - len, "%s: %llu non-finite dropped. ", alg[a].name,
                     (unsigned long long)alg[a].nonfinite);
        len = strlen(notes);
        if (alg[a].note[0])
            snprintf(notes + len, sizeof(notes) - len, "%s: %s. ", alg[a].name, alg[a].note);
    }
    scenes_verdict_scaled(tiles[0], sizeof(tiles[0]), &alg[0], &alg[2]);
    scenes_verdict(tiles[1], sizeof(tiles[1]), &alg[0], &alg[1]);
    char mem[128], tri[64], bvh[32];
    if (s->loaded) {
        snprintf(mem, sizeof(mem), "%.0f / %.0f / %.0f", s->mib_load, s->mib_bvh, s->mib_end);
        if (s->spheres)
            snprintf(tri, sizeof(tri), "%zu + %zu spheres", s->triangles, s->spheres);
        else
            snprintf(tri, sizeof(tri), "%zu", s->triangles);
        snprintf(bvh, sizeof(bvh), "%.2f", s->bvh_s);
    } else {
        snprintf(mem, sizeof(mem), "%.0f", s->mib_load);
        snprintf(tri, sizeof(tri), "–");
        snprintf(bvh, sizeof(bvh), "–");
    }
    char line[8192];
    snprintf(line, sizeof(line),
             "| %s | %s | %.2f | %s | %s | %s | %s | %s | %s | %s | %s | %s | %s | %s | %s |\n",
             s->name, s->loads, s->load_s, bvh, mem, tri, rate[0], rate[1], rate[2], ratio[0],
             ratio[1], ratio[2], tiles[0], tiles[1], notes);
    fputs(line, stdout);
    char path[4096];
    snprintf(path, sizeof(path), "%s/%s.row", out, s->name);
    FILE *f = fopen(path, "w");
    if (f == NULL || fputs(line, f) < 0)
        fprintf(stderr, "bench_scenes: cannot write %s\n", path);
    if (f)
        fclose(f);
}

/* The reference box-filtered to N pixels on its longer side. */
static int load_reference(const char *dir, int size, int *w, int *h, float **small)
{
    char path[4096], err[1024];
    snprintf(path, sizeof(path), "%s/TungstenRender.exr", dir);
    int rw, rh;
    float *ref;
    if (mf_exr_read(path, "", &rw, &rh, &ref, err, sizeof(err)) < 0) {
        fprintf(stderr, "bench_scenes: %s\n", err);
        return MF_EIO;
    }
    *w = rw >= rh ? size : (int)lround((double)size * rw / rh);
    *h = rw >= rh ? (int)lround((double)size * rh / rw) : size;
    *small = malloc(3 * (size_t)*w * *h * sizeof(float));
    if (*small)
        box_downsample(ref, rw, rh, *small, *w, *h);
    free(ref);
    return *small ? 0 : MF_ENOMEM;
}

static int render_all(const struct mf_scene *scene, const struct mf_bvh *bvh,
                      const struct options *o, const unsigned char *keep, struct scenes_result *alg)
{
    int rc = run_runner(scene, bvh, MF_ALGO_PT, o, keep, &alg[0]);
    if (rc == 0)
        rc = run_runner(scene, bvh, MF_ALGO_BDPT, o, keep, &alg[1]);
    if (rc == 0)
        rc = run_mmlt(scene, bvh, o, keep, &alg[2]);
    return rc;
}

/* The scene folder without trailing slashes (into clean) and its name. */
static const char *scene_name(const char *dir, char *clean, size_t size, char *name,
                              size_t name_size)
{
    snprintf(clean, size, "%s", dir);
    for (size_t len = strlen(clean); len > 1 && clean[len - 1] == '/'; len--)
        clean[len - 1] = '\0';
    const char *slash = strrchr(clean, '/');
    snprintf(name, name_size, "%s", slash ? slash + 1 : clean);
    return clean;
}

/* The loader's first line, without the file name the row already gives. */
static void record_refusal(struct scene_row *s, const char *dir, const char *err)
{
    size_t dl = strlen(dir);
    const char *why = strncmp(err, dir, dl) == 0 && err[dl] == '/' ? err + dl + 1 : err;
    char cell[sizeof(s->loads) - 8];
    cell_text(cell, sizeof(cell), why);
    snprintf(s->loads, sizeof(s->loads), "no: %s", cell);
    printf("%s: does not load (%.2f s): %s\n", s->name, s->load_s, err);
}

/* Sets the reduced resolution and the overrides, and builds the BVH. */
static int prepare_scene(struct mf_scene *scene, const struct options *o, int w, int h,
                         struct scene_row *s, struct mf_bvh **bvh)
{
    s->triangles = scene->triangle_count;
    s->spheres = scene->sphere_count;
    int sw = scene->camera.width, sh = scene->camera.height;
    if (abs(sw * h - sh * w) > sw) /* more than a pixel of aspect at the reduced size */
        fprintf(stderr, "bench_scenes: %s is %dx%d, its reference has another aspect\n", s->name,
                sw, sh);
    int rc = mf_camera_set_resolution(&scene->camera, w, h);
    if (rc < 0)
        return rc;
    if (o->max_depth >= 0)
        scene->integrator.max_depth = o->max_depth;
    if (o->rr_depth >= 0)
        scene->integrator.rr_depth = o->rr_depth;
    snprintf(s->loads, sizeof(s->loads), "yes (%dx%d, max depth %d)", sw, sh,
             scene->integrator.max_depth);
    double t0 = mf_clock_now();
    rc = mf_bvh_create(bvh, scene, MF_BVH_MEDIUM);
    s->bvh_s = mf_clock_now() - t0;
    s->mib_bvh = peak_mib();
    if (rc < 0) {
        fprintf(stderr, "bench_scenes: %s: BVH: %s\n", s->name, mf_strerror(rc));
        return rc;
    }
    printf("%s: loaded in %.2f s (%zu triangles, %zu spheres, %zu lights), BVH %.2f s; "
           "rendering %dx%d at max depth %d, %.0f s per algorithm\n",
           s->name, s->load_s, s->triangles, s->spheres, scene->light_count, s->bvh_s, w, h,
           scene->integrator.max_depth, o->seconds);
    return 0;
}

/* The mask of the comparison with the reference, and the reference's mean
 * over it. */
static double mask_reference(const float *ref, int w, int h, double above, unsigned char *keep)
{
    size_t bright = mf_conv_mask_bright(ref, NULL, w, h, above, MASK_RING, keep), kept = 0;
    for (size_t p = 0; p < (size_t)w * h; p++)
        kept += keep[p];
    printf("  mask: reference luminance above %.4g: %zu pixels, %zu of %d kept\n", above, bright,
           kept, w * h);
    return scenes_masked_mean(ref, keep, (size_t)w * h);
}

/* Writes each algorithm's image and finishes its tile statistics. */
static void finish_renders(struct scenes_result *alg, const char *sub, const float *ref, int w,
                           int h)
{
    const char *files[3] = {"pt", "bdpt", "mmlt"};
    for (int a = 0; a < 3; a++)
        if (alg[a].ran) {
            write_exr(sub, files[a], w, h, alg[a].image);
            scenes_write_tiles(sub, files[a], &alg[a]);
            mf_tiles_finish(&alg[a].tiles);
            mf_tiles_finish(&alg[a].shape);
            print_ratio_grid(&alg[a], ref, w, h);
        }
}

static int scene_main(const char *dir, const char *out, const struct options *o)
{
    struct scene_row s;
    memset(&s, 0, sizeof(s));
    char clean[4096], sub[4096], path[4096], err[2048];
    dir = scene_name(dir, clean, sizeof(clean), s.name, sizeof(s.name));
    snprintf(sub, sizeof(sub), "%s/%s", out, s.name);
    int w, h;
    float *ref;
    if (load_reference(dir, o->size, &w, &h, &ref) < 0)
        return 1;
    if (mkdir(sub, 0755) < 0 && errno != EEXIST) {
        fprintf(stderr, "bench_scenes: cannot create %s: %s\n", sub, strerror(errno));
        return 1;
    }
    write_exr(sub, "ref", w, h, ref);
    struct scenes_result alg[3];
    const char *names[3] = {"PT", "BDPT", "MMLT"};
    for (int a = 0; a < 3; a++)
        if (scenes_result_init(&alg[a], names[a], w, h, a == 2 ? o->runs : o->batches) < 0)
            return 1;
    unsigned char *keep = malloc((size_t)w * h);
    if (keep == NULL)
        return 1;
    snprintf(path, sizeof(path), "%s/scene-v4.pbrt", dir);
    struct mf_scene *scene = NULL;
    struct mf_bvh *bvh = NULL;
    double t0 = mf_clock_now();
    int rc = mf_scene_file_load(&scene, path, err, sizeof(err));
    s.load_s = mf_clock_now() - t0;
    s.mib_load = peak_mib();
    s.loaded = rc == 0;
    if (rc < 0) {
        record_refusal(&s, dir, err);
        rc = 0; /* a finding, not a failure of the benchmark */
        mask_reference(ref, w, h, -1.0, keep);
    } else if ((rc = prepare_scene(scene, o, w, h, &s, &bvh)) == 0) {
        double ref_mean = mask_reference(ref, w, h, emitter_threshold(scene), keep);
        if ((rc = render_all(scene, bvh, o, keep, alg)) < 0)
            fprintf(stderr, "bench_scenes: %s: render: %s\n", s.name, mf_strerror(rc));
        s.mib_end = peak_mib();
        finish_renders(alg, sub, ref, w, h);
        write_row(out, &s, alg, ref_mean, is_complete(s.name));
    }
    if (!s.loaded)
        write_row(out, &s, alg, 0.0, 0);
    for (int a = 0; a < 3; a++)
        scenes_result_close(&alg[a]);
    free(keep);
    free(ref);
    mf_bvh_destroy(bvh);
    mf_scene_destroy(scene);
    return rc < 0;
}

static int usage(void)
{
    fprintf(stderr, "usage: bench_scenes scene DIR OUT [--seconds S] [--size N] [--batches B] "
                    "[--runs R] [--max-depth D] [--rr-depth D] [--seed K]\n"
                    "       bench_scenes sheet OUT.png OUT NAME... [--size N]\n"
                    "       bench_scenes ply FILE...\n"
                    "       bench_scenes judge OUT/NAME\n");
    return 2;
}

/* Takes the --flags out of argv (compacting it); returns -1 on a bad one. */
static int parse_flags(int *argc, char **argv, struct options *o)
{
    int n = 0;
    for (int i = 0; i < *argc; i++) {
        if (strncmp(argv[i], "--", 2) != 0) {
            argv[n++] = argv[i];
            continue;
        }
        if (i + 1 >= *argc)
            return -1;
        double v = atof(argv[++i]);
        if (strcmp(argv[i - 1], "--seconds") == 0 && v > 0)
            o->seconds = v;
        else if (strcmp(argv[i - 1], "--size") == 0 && v >= 16 && v <= 4096)
            o->size = (int)v;
        else if (strcmp(argv[i - 1], "--batches") == 0 && v >= 2 && v <= 1000)
            o->batches = (int)v;
        else if (strcmp(argv[i - 1], "--runs") == 0 && v >= 2 && v <= 1000)
            o->runs = (int)v;
        else if (strcmp(argv[i - 1], "--max-depth") == 0 && v >= 0 && v <= 4096)
            o->max_depth = (int)v;
        else if (strcmp(argv[i - 1], "--rr-depth") == 0 && v >= 0 && v <= 4096)
            o->rr_depth = (int)v;
        else if (strcmp(argv[i - 1], "--seed") == 0 && v >= 0 && v <= 1e9)
            o->seed = (uint64_t)v;
        else
            return -1;
    }
    *argc = n;
    return 0;
}

int main(int argc, char **argv)
{
    struct options o = {
        .seconds = 20.0, .size = 192, .batches = 8, .runs = 8, .max_depth = -1, .rr_depth = -1};
    if (parse_flags(&argc, argv, &o) < 0 || argc < 3)
        return usage();
    setvbuf(stdout, NULL, _IOLBF, 0);
    if (strcmp(argv[1], "scene") == 0 && argc == 4)
        return scene_main(argv[2], argv[3], &o);
    if (strcmp(argv[1], "sheet") == 0 && argc >= 5)
        return scenes_sheet_main(argv[2], argv[3], argv + 4, argc - 4, o.size);
    if (strcmp(argv[1], "judge") == 0 && argc == 3)
        return scenes_judge_main(argv[2]);
    if (strcmp(argv[1], "ply") == 0)
        return scenes_ply_main(argv + 2, argc - 2);
    return usage();
}
