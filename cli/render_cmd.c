#include "render_cmd.h"

#include <errno.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include "base/error.h"
#include "base/log.h"
#include "image/exr.h"
#include "image/png.h"
#include "render/bvh.h"
#include "render/runner.h"
#include "render/scene_json.h"

struct render_args {
    const char *scene;
    const char *out;
    const char *png;
    int width, height; /* 0: the scene's */
    struct mf_runner_options opt;
};

static void print_help(void)
{
    printf("usage: metrofarm render SCENE [options]\n"
           "\n"
           "  --algo pt|bdpt      estimator (default pt)\n"
           "  --spp N             samples per pixel (default 16)\n"
           "  -o, --output FILE   EXR output (default render.exr)\n"
           "  --png FILE          PNG preview (default: the output name with .png)\n"
           "  --threads N         render threads (default: one per core)\n"
           "  --seed N            random seed (default 0)\n"
           "  --max-depth N       most scattering events per path (default: the scene's)\n"
           "  --resolution WxH    override the scene's image size (same vertical fov)\n"
           "  --mis power|balance MIS heuristic for BDPT (default power)\n"
           "  --quiet             no progress bar\n");
}

static int parse_int(const char *flag, const char *v, long lo, long hi, long *out)
{
    char *end;
    errno = 0;
    long n = strtol(v, &end, 10);
    if (errno != 0 || *end != '\0' || end == v || n < lo || n > hi) {
        fprintf(stderr, "metrofarm render: %s: expected an integer between %ld and %ld, got '%s'\n",
                flag, lo, hi, v);
        return -1;
    }
    *out = n;
    return 0;
}

static int parse_args(int argc, char **argv, struct render_args *a, int *quiet)
{
    mf_runner_options_init(&a->opt);
    a->scene = a->out = a->png = NULL;
    a->width = a->height = 0;
    for (int i = 1; i < argc; i++) {
        const char *f = argv[i];
        const char *v = i + 1 < argc ? argv[i + 1] : NULL;
        long n;
        if (strcmp(f, "--help") == 0 || strcmp(f, "-h") == 0) {
            print_help();
            return 1;
        }
        if (strcmp(f, "--quiet") == 0) {
            *quiet = 1;
            continue;
        }
        if (f[0] != '-') {
            if (a->scene) {
                fprintf(stderr, "metrofarm render: more than one scene given ('%s')\n", f);
                return -1;
            }
            a->scene = f;
            continue;
        }
        if (v == NULL) {
            fprintf(stderr, "metrofarm render: %s needs a value\n", f);
            return -1;
        }
        i++;
        if (strcmp(f, "--algo") == 0) {
            if (strcmp(v, "pt") == 0)
                a->opt.algo = MF_ALGO_PT;
            else if (strcmp(v, "bdpt") == 0)
                a->opt.algo = MF_ALGO_BDPT;
            else {
                fprintf(stderr, "metrofarm render: --algo: expected pt or bdpt, got '%s'\n", v);
                return -1;
            }
        } else if (strcmp(f, "--mis") == 0) {
            if (strcmp(v, "power") == 0)
                a->opt.mis = MF_MIS_POWER;
            else if (strcmp(v, "balance") == 0)
                a->opt.mis = MF_MIS_BALANCE;
            else {
                fprintf(stderr, "metrofarm render: --mis: expected power or balance, got '%s'\n",
                        v);
                return -1;
            }
        } else if (strcmp(f, "--spp") == 0) {
            if (parse_int(f, v, 1, 1 << 24, &n) < 0)
                return -1;
            a->opt.spp = (int)n;
        } else if (strcmp(f, "--threads") == 0) {
            if (parse_int(f, v, 1, 1024, &n) < 0)
                return -1;
            a->opt.threads = (int)n;
        } else if (strcmp(f, "--seed") == 0) {
            if (parse_int(f, v, 0, INT32_MAX, &n) < 0)
                return -1;
            a->opt.seed = (uint64_t)n;
        } else if (strcmp(f, "--max-depth") == 0) {
            if (parse_int(f, v, 0, 4096, &n) < 0)
                return -1;
            a->opt.max_depth = (int)n;
        } else if (strcmp(f, "--resolution") == 0) {
            char tail;
            if (sscanf(v, "%dx%d%c", &a->width, &a->height, &tail) != 2 || a->width <= 0 ||
                a->height <= 0 || a->width > 32768 || a->height > 32768) {
                fprintf(stderr, "metrofarm render: --resolution: expected WIDTHxHEIGHT, got '%s'\n",
                        v);
                return -1;
            }
        } else if (strcmp(f, "-o") == 0 || strcmp(f, "--output") == 0) {
            a->out = v;
        } else if (strcmp(f, "--png") == 0) {
            a->png = v;
        } else {
            fprintf(stderr, "metrofarm render: unknown option '%s' (see --help)\n", f);
            return -1;
        }
    }
    if (a->scene == NULL) {
        fprintf(stderr, "metrofarm render: no scene file given (see --help)\n");
        return -1;
    }
    return 0;
}

static void on_progress(void *user, double fraction)
{
    (void)user;
    const int width = 40;
    int filled = (int)(fraction * width + 0.5);
    char bar[64];
    for (int i = 0; i < width; i++)
        bar[i] = i < filled ? '#' : '.';
    bar[width] = '\0';
    fprintf(stderr, "\r[%s] %5.1f%%", bar, 100.0 * fraction);
    if (fraction >= 1.0)
        fputc('\n', stderr);
    fflush(stderr);
}

static void default_png_name(const char *exr, char *out, size_t n)
{
    snprintf(out, n, "%s", exr);
    char *dot = strrchr(out, '.');
    char *slash = strrchr(out, '/');
    if (dot && (!slash || dot > slash))
        *dot = '\0';
    size_t len = strlen(out);
    snprintf(out + len, n - len, ".png");
}

static int write_outputs(const struct render_args *a, const struct mf_film *film)
{
    size_t n = (size_t)film->width * (size_t)film->height * 3;
    float *rgb = malloc(n * sizeof(float));
    if (rgb == NULL)
        return MF_ENOMEM;
    mf_film_to_float(film, 1.0 / a->opt.spp, rgb);
    const char *out = a->out ? a->out : "render.exr";
    struct mf_exr_layer layer = {"", rgb};
    int rc = mf_exr_write(out, film->width, film->height, &layer, 1);
    if (rc < 0) {
        mf_log_error("cannot write %s: %s", out, mf_strerror(rc));
    } else {
        char png[4096];
        if (a->png)
            snprintf(png, sizeof(png), "%s", a->png);
        else
            default_png_name(out, png, sizeof(png));
        rc = mf_png_write_preview(png, film->width, film->height, rgb, 0.0f);
        if (rc < 0)
            mf_log_error("cannot write %s: %s", png, mf_strerror(rc));
        else
            printf("wrote %s and %s\n", out, png);
    }
    free(rgb);
    return rc;
}

static void report(const struct render_args *a, const struct mf_runner_result *r, int threads)
{
    double s = r->seconds > 0 ? r->seconds : 1e-9;
    printf("%s: %llu samples in %.2f s on %d threads: %.3g samples/s (%.3g per thread), "
           "%.3g rays/s\n",
           a->opt.algo == MF_ALGO_PT ? "pt" : "bdpt", (unsigned long long)r->samples, r->seconds,
           threads, (double)r->samples / s, (double)r->samples / s / threads, (double)r->rays / s);
    printf("non-finite samples dropped: %llu\n", (unsigned long long)r->nonfinite);
}

int mf_render_cmd_main(int argc, char **argv)
{
    struct render_args a;
    int quiet = 0;
    int prc = parse_args(argc, argv, &a, &quiet);
    if (prc != 0)
        return prc > 0 ? MF_EXIT_OK : MF_EXIT_USAGE;
    char err[1024];
    struct mf_scene *scene;
    if (mf_scene_json_load(&scene, a.scene, err, sizeof(err)) < 0) {
        fprintf(stderr, "metrofarm render: %s\n", err);
        return MF_EXIT_SCENE;
    }
    if (a.width > 0)
        mf_camera_set_resolution(&scene->camera, a.width, a.height);
    struct mf_bvh *bvh;
    int rc = mf_bvh_create(&bvh, scene, MF_BVH_MEDIUM);
    if (rc < 0) {
        fprintf(stderr, "metrofarm render: cannot build the BVH: %s\n", mf_strerror(rc));
        mf_scene_destroy(scene);
        return MF_EXIT_FAILURE;
    }
    struct mf_film film;
    if ((rc = mf_film_init(&film, scene->camera.width, scene->camera.height)) == 0) {
        if (!quiet && isatty(STDERR_FILENO))
            a.opt.progress = on_progress;
        struct mf_runner_result res;
        rc = mf_runner_render(scene, bvh, &a.opt, &film, &res);
        if (rc == 0) {
            report(&a, &res, a.opt.threads > 0 ? a.opt.threads : mf_runner_cpu_count());
            rc = write_outputs(&a, &film);
        } else {
            fprintf(stderr, "metrofarm render: %s\n", mf_strerror(rc));
        }
        mf_film_close(&film);
    }
    mf_bvh_destroy(bvh);
    mf_scene_destroy(scene);
    return rc < 0 ? MF_EXIT_FAILURE : MF_EXIT_OK;
}
