#include "render_cmd.h"

#include <errno.h>
#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include "base/error.h"
#include "base/log.h"
#include "base/path.h"
#include "engine/report.h"
#include "farm_local.h"
#include "image/exr.h"
#include "image/png.h"
#include "net/wire.h"
#include "render/bvh.h"
#include "render/runner.h"
#include "render/scene_file.h"
#include "render/sds.h"

struct render_args {
    const char *scene;
    const char *out;
    const char *png;
    int width, height; /* 0: the scene's */
    const char *reference;
    int mlt;                /* --algo pssmlt or mmlt: the MCMC engine */
    int in_process;         /* MCMC in this process instead of the embedded farm */
    int workers;            /* embedded farm: local workers (default 1) */
    int caustic_iterations; /* pt, bdpt: the caustic pass's iterations per group */
    struct mf_runner_options opt;
    struct mf_engine_options eng;
};

static void print_help(void)
{
    printf("usage: metrofarm render SCENE [options]\n"
           "\n"
           "SCENE is a metrofarm JSON scene, or a pbrt-v4 file (name ending in .pbrt).\n"
           "\n"
           "  --algo pt|bdpt|pssmlt|mmlt  estimator (default mmlt, through the embedded farm)\n"
           "  --spp N             samples per pixel (default 16)\n"
           "  -o, --output FILE   EXR output (default render.exr)\n"
           "  --png FILE          PNG preview (default: the output name with .png)\n"
           "  --threads N         render threads (default: one per core)\n"
           "  --seed N            random seed (default 0)\n"
           "  --max-depth N       most scattering events per path (default: the scene's)\n"
           "  --resolution WxH    override the scene's image size (same vertical fov)\n"
           "  --mis power|balance MIS heuristic for BDPT (default power)\n"
           "  --sampler sobol|independent  PT/BDPT sample numbers: Owen-scrambled Sobol pairs\n"
           "                    stratified over a pixel's samples (default), or independent\n"
           "  --quiet             no progress bar\n"
           "  --workers N         embedded farm: N local workers sharing --threads (default 1)\n"
           "  -h, --help          this text\n"
           "  --in-process        MCMC: run the engine in this process instead of the\n"
           "                      embedded farm (also used with --reference)\n"
           "\n"
           "MCMC (pssmlt, mmlt), stopping at whichever budget comes first:\n"
           "  --mutations-per-pixel K  mutation budget (default 64 when no budget is given)\n"
           "  --time S            time budget in seconds\n"
           "  --target-rel-error E  stop when the estimated relative error <= E and R-hat <= 1.01\n"
           "  --chains M          chains (default 16 per group)\n"
           "  --groups G          chain groups for the error estimate (default 16)\n"
           "  --pool-size N       seed pool samples (default: sized for 1 %% error of b*)\n"
           "  --reference FILE    an EXR to report the true error against in the trace\n"
           "  --kernel kelemen|gaussian  small-step kernel (default kelemen, 1/1024..1/64)\n"
           "  --p-large P         probability of a large step (default 0.3)\n"
           "  --step-scale K      small steps K times the kernel's default size (default 1)\n"
           "  --separate-direct   also leave direct light to the separate path-traced pass\n"
           "  --chains-see-emitters  let the chains carry emitters seen directly too\n"
           "  --keep-all          leave nothing out that the scene does not need (see the\n"
           "                      report's \"techniques\"; for comparisons)\n"
           "  --caustics auto|on|off  the caustic pass (progressive photon mapping) for light\n"
           "                      seen and lit through smooth surfaces; auto (default): when\n"
           "                      the scene analysis finds such light (also for pt and bdpt)\n"
           "  --caustic-iterations N  with --algo pt or bdpt only: the caustic pass's\n"
           "                      iterations, 1..2^20 (default 32; more shrink its radius,\n"
           "                      and so its bias, further; MCMC sizes the pass by its budget)\n"
           "Writes the image and a stderr layer to the EXR and a JSON report beside it.\n");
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
    mf_engine_options_init(&a->eng);
    /* The default: multiplexed MLT through the embedded farm. */
    a->mlt = 1;
    a->eng.kind = MF_MLT_MMLT;
    a->workers = 1;
    a->caustic_iterations = 32;
    a->reference = NULL;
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
        if (strcmp(f, "--in-process") == 0) {
            a->in_process = 1;
            continue;
        }
        if (strcmp(f, "--separate-direct") == 0) {
            a->eng.separate_direct = 1;
            continue;
        }
        if (strcmp(f, "--chains-see-emitters") == 0) {
            a->eng.separate_emitters = 0;
            continue;
        }
        if (strcmp(f, "--keep-all") == 0) {
            a->eng.keep_all = 1;
            a->opt.keep_all = 1;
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
        if (strcmp(f, "--workers") == 0) {
            a->workers = atoi(v);
            if (a->workers < 1 || a->workers > 16) {
                fprintf(stderr, "metrofarm render: --workers must be 1..16\n");
                return -1;
            }
        } else if (strcmp(f, "--caustics") == 0) {
            if (mf_wire_caustics_parse(v, &a->eng.caustics) < 0) {
                fprintf(stderr,
                        "metrofarm render: --caustics: expected auto, on or off, got '%s'\n", v);
                return -1;
            }
        } else if (strcmp(f, "--caustic-iterations") == 0) {
            if (parse_int(f, v, 1, 1 << 20, &n) < 0)
                return -1;
            a->caustic_iterations = (int)n;
        } else if (strcmp(f, "--algo") == 0) {
            a->mlt = mf_wire_kind_parse(v, &a->eng.kind) == 0;
            if (!a->mlt && mf_wire_algo_parse(v, &a->opt.algo) < 0) {
                fprintf(stderr,
                        "metrofarm render: --algo: expected pt, bdpt, pssmlt or mmlt, got '%s'\n",
                        v);
                return -1;
            }
        } else if (strcmp(f, "--sampler") == 0) {
            if (mf_wire_sampler_parse(v, &a->opt.sampler) < 0) {
                fprintf(stderr,
                        "metrofarm render: --sampler: expected sobol or independent, got '%s'\n",
                        v);
                return -1;
            }
        } else if (strcmp(f, "--mis") == 0) {
            if (mf_wire_mis_parse(v, &a->opt.mis) < 0) {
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
        } else if (strcmp(f, "--mutations-per-pixel") == 0 || strcmp(f, "--time") == 0 ||
                   strcmp(f, "--target-rel-error") == 0) {
            char *end;
            double d = strtod(v, &end);
            if (*end != '\0' || end == v || !(d > 0.0) || !isfinite(d)) {
                fprintf(stderr, "metrofarm render: %s: expected a positive number, got '%s'\n", f,
                        v);
                return -1;
            }
            if (f[2] == 'm')
                a->eng.mutations_per_pixel = d;
            else if (f[2] == 't' && f[3] == 'i')
                a->eng.time_budget = d;
            else
                a->eng.target_rel_error = d;
        } else if (strcmp(f, "--chains") == 0 || strcmp(f, "--groups") == 0) {
            if (parse_int(f, v, 2, 1 << 20, &n) < 0)
                return -1;
            if (f[2] == 'c')
                a->eng.chains = (int)n;
            else if (n > 256) {
                fprintf(stderr, "metrofarm render: --groups: at most 256\n");
                return -1;
            } else
                a->eng.groups = (int)n;
        } else if (strcmp(f, "--pool-size") == 0) {
            if (parse_int(f, v, 1000, 1L << 30, &n) < 0)
                return -1;
            a->eng.pool.size = (size_t)n;
        } else if (strcmp(f, "--kernel") == 0) {
            if (mf_wire_kernel_parse(v, &a->eng.pss.kernel) < 0) {
                fprintf(stderr,
                        "metrofarm render: --kernel: expected kelemen or gaussian, got '%s'\n", v);
                return -1;
            }
        } else if (strcmp(f, "--p-large") == 0) {
            char *end;
            double d = strtod(v, &end);
            if (*end != '\0' || end == v || !(d >= 0.0 && d <= 1.0)) {
                fprintf(stderr,
                        "metrofarm render: --p-large: expected a number in [0, 1], got '%s'\n", v);
                return -1;
            }
            a->eng.pss.p_large = (float)d;
        } else if (strcmp(f, "--step-scale") == 0) {
            char *end;
            double d = strtod(v, &end);
            if (*end != '\0' || end == v ||
                !(d >= MF_PSS_STEP_SCALE_MIN && d <= MF_PSS_STEP_SCALE_MAX)) {
                fprintf(stderr,
                        "metrofarm render: --step-scale: expected a number " MF_PSS_STEP_SCALE_RANGE
                        ", got '%s'\n",
                        v);
                return -1;
            }
            mf_pss_scale_steps(&a->eng.pss, (float)d);
        } else if (strcmp(f, "--reference") == 0) {
            a->reference = v;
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
    if (a->mlt && a->eng.chains > 0 && a->eng.chains < a->eng.groups) {
        fprintf(stderr, "metrofarm render: --chains must be at least --groups (%d)\n",
                a->eng.groups);
        return -1;
    }
    if (a->mlt &&
        !(a->eng.mutations_per_pixel > 0 || a->eng.time_budget > 0 || a->eng.target_rel_error > 0))
        a->eng.mutations_per_pixel = 64;
    a->eng.seed = a->opt.seed;
    a->eng.threads = a->opt.threads;
    a->eng.max_depth = a->opt.max_depth;
    a->eng.mis = a->opt.mis;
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
            mf_path_with_ext(out, ".png", png, sizeof(png));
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

static void on_round(void *user, const struct mf_engine_options *opt, double seconds,
                     uint64_t mutations, double rel_error, double max_rhat)
{
    (void)user;
    double frac = 0.0;
    if (opt->time_budget > 0)
        frac = fmax(frac, seconds / opt->time_budget);
    if (opt->target_rel_error > 0 && rel_error > 0)
        frac = fmax(frac, fmin(1.0, (opt->target_rel_error * opt->target_rel_error) /
                                        (rel_error * rel_error)));
    fprintf(stderr, "\r%6.1f s  %.3g mutations  rel. error %.3g  max R-hat %.3f  [%3.0f%%]   ",
            seconds, (double)mutations, rel_error, max_rhat, 100.0 * fmin(frac, 1.0));
    fflush(stderr);
}

static int load_reference(const char *path, int w, int h, float **out)
{
    int rw, rh;
    char err[1024];
    if (mf_exr_read(path, "", &rw, &rh, out, err, sizeof(err)) < 0) {
        fprintf(stderr, "metrofarm render: --reference: %s\n", err);
        return -1;
    }
    if (rw != w || rh != h) {
        fprintf(stderr, "metrofarm render: --reference: %s is %dx%d, the render is %dx%d\n", path,
                rw, rh, w, h);
        free(*out);
        return -1;
    }
    return 0;
}

static int write_mlt_outputs(const struct render_args *a, const struct mf_engine_result *r)
{
    const char *out = a->out ? a->out : "render.exr";
    struct mf_exr_layer layers[2] = {{"", r->image}, {"stderr", r->stderr_rgb}};
    int rc = mf_exr_write(out, r->width, r->height, layers, 2);
    if (rc < 0) {
        mf_log_error("cannot write %s: %s", out, mf_strerror(rc));
        return rc;
    }
    char png[4096], json[4096];
    if (a->png)
        snprintf(png, sizeof(png), "%s", a->png);
    else
        mf_path_with_ext(out, ".png", png, sizeof(png));
    mf_path_with_ext(out, ".json", json, sizeof(json));
    if ((rc = mf_png_write_preview(png, r->width, r->height, r->image, 0.0f)) < 0)
        mf_log_error("cannot write %s: %s", png, mf_strerror(rc));
    else if ((rc = mf_report_write(json, a->scene, &a->eng, r, NULL)) < 0)
        mf_log_error("cannot write %s: %s", json, mf_strerror(rc));
    else
        printf("wrote %s, %s and %s\n", out, png, json);
    return rc;
}

static void mlt_summary(const struct render_args *a, const struct mf_engine_result *r)
{
    const struct mf_pool *p = &r->pool_stats;
    double cs = r->chain_seconds > 0 ? r->chain_seconds : 1e-9;
    int threads = a->eng.threads > 0 ? a->eng.threads : mf_runner_cpu_count();
    printf("%s: pool %zu samples, b* = %.6g +- %.2g (%.2f %%), weight ESS %.0f, largest share "
           "%.2g, zero %.1f %%\n",
           mf_wire_kind_name(a->eng.kind), p->total, p->b, p->se,
           p->b > 0 ? 100.0 * p->se / p->b : 0.0, p->ess, p->max_share, 100.0 * p->zero_fraction);
    printf("%d chains in %d groups: %.4g mutations in %.2f s, %.3g mutations/s (%.3g per "
           "thread), acceptance small %.2f large %.2f\n",
           r->chains, r->groups, (double)r->mutations, r->chain_seconds, (double)r->mutations / cs,
           (double)r->mutations / cs / threads,
           r->small_proposed ? (double)r->small_accepted / (double)r->small_proposed : 0.0,
           r->large_proposed ? (double)r->large_accepted / (double)r->large_proposed : 0.0);
    printf("estimated relative error %.4g, max R-hat %.4f, min bulk ESS %.0f; non-finite "
           "dropped: %llu proposals, %llu splats; replay mismatches %llu\n",
           r->rel_error, r->conv_valid ? r->conv.max_rhat : -1.0,
           r->conv_valid ? r->conv.min_ess_bulk : -1.0, (unsigned long long)r->nonfinite,
           (unsigned long long)r->film_nonfinite, (unsigned long long)r->replay_mismatches);
    if (isfinite(r->est_relmse_se) && r->est_relmse > 0.0)
        printf("estimated relMSE %.4g +- %.2g (jackknife over groups)\n", r->est_relmse,
               r->est_relmse_se);
    const char *note = mf_report_estimate_note(r);
    if (note)
        printf("note: the error estimate is not yet reliable (%s)\n", note);
    char flags[512];
    if (mf_report_flag_sentence(r, flags, sizeof(flags)) > 0)
        printf("warning: %s\n", flags);
    int thin = mf_report_thin_class(r);
    if (thin >= 0)
        printf("warning: depth %d's b* (%.2g %% of the total) rests on about %.0f effective pool "
               "samples, so the brightness of its light is not yet known; a longer job or "
               "--pool-size gives its class more samples\n",
               r->class_depth[thin], 100.0 * r->class_b[thin] / fmax(r->pool_stats.b, 1e-300),
               r->class_ess[thin]);
}

static int run_mlt(struct render_args *a, const struct mf_scene *scene, const struct mf_bvh *bvh,
                   int quiet)
{
    float *ref = NULL;
    if (a->reference &&
        load_reference(a->reference, scene->camera.width, scene->camera.height, &ref) < 0)
        return MF_EXIT_USAGE;
    a->eng.reference = ref;
    if (!quiet && isatty(STDERR_FILENO))
        a->eng.on_round = on_round;
    struct mf_engine_result r;
    int rc = mf_engine_render(scene, bvh, &a->eng, &r);
    if (a->eng.on_round)
        fputc('\n', stderr);
    free(ref);
    if (rc < 0) {
        fprintf(stderr, "metrofarm render: %s\n", mf_strerror(rc));
        return MF_EXIT_FAILURE;
    }
    int exit_code = MF_EXIT_OK;
    if (r.stop == MF_STOP_NO_LIGHT) {
        if (r.caustic_on && r.caustic.mean > 0.0) {
            printf("the chains have no light of their own (the seed pool's weights are all "
                   "zero): the image is the separate passes', the caustic pass's included\n");
        } else {
            printf("no light reaches the camera: the seed pool's weights are all zero; the image "
                   "holds only what the separate pass found\n");
            exit_code = MF_EXIT_NO_LIGHT;
        }
    } else {
        mlt_summary(a, &r);
    }
    if (write_mlt_outputs(a, &r) < 0)
        exit_code = MF_EXIT_FAILURE;
    mf_engine_result_close(&r);
    return exit_code;
}

/* PT or BDPT with the caustic pass: the runner left out the paths it owns
 * (render/caustic.h); its image, scaled to the film's sums, is added. */
static int add_caustic_pass(const struct mf_scene *scene, const struct mf_bvh *bvh,
                            const struct render_args *a, struct mf_film *film)
{
    struct mf_caustic_options co;
    mf_caustic_options_init(&co);
    co.max_depth = a->opt.max_depth >= 0 ? a->opt.max_depth : scene->integrator.max_depth;
    co.min_depth = a->opt.min_depth;
    co.rr_depth = a->opt.rr_depth >= 0 ? a->opt.rr_depth : scene->integrator.rr_depth;
    co.seed = a->opt.seed;
    co.threads = a->opt.threads > 0 ? a->opt.threads : mf_runner_cpu_count();
    co.photons = mf_caustic_photons_for((uint64_t)film->width * (uint64_t)film->height);
    co.iterations = a->caustic_iterations;
    size_t n = (size_t)film->width * (size_t)film->height * 3;
    float *image = malloc(n * sizeof(float));
    if (image == NULL)
        return MF_ENOMEM;
    struct mf_caustic_result r;
    int rc = mf_caustic_render(scene, bvh, &co, NULL, image, NULL, NULL, &r);
    if (rc == 0) {
        for (size_t i = 0; i < n; i++)
            film->rgb[i] += (double)image[i] * a->opt.spp;
        printf("caustic pass: %d iterations of %llu photons x %d groups in %.2f s, radius %.3g -> "
               "%.3g; relative error: noise %.3g, bias bound %.3g\n",
               r.iterations, (unsigned long long)co.photons, co.groups, r.seconds, r.radius0,
               r.radius_last, sqrt(r.noise_relmse), sqrt(r.bias_relmse));
    }
    free(image);
    return rc;
}

/* Says once, before rendering, when the scene has light that no strategy
 * of the chosen algorithm can sample (render/sds.h). */
static void warn_missing_light(const struct mf_scene *scene, const struct mf_bvh *bvh,
                               const struct render_args *a)
{
    struct mf_engine_options eng = a->eng;
    if (mf_engine_caustics_resolve(scene, bvh, &eng) == MF_CAUSTICS_ON)
        return; /* the caustic pass carries it */
    struct mf_sds_report r;
    mf_sds_analyze(scene, bvh, &r);
    char msg[600];
    const char *algo = !a->mlt
                           ? (a->opt.algo == MF_ALGO_PT ? "PT" : "BDPT")
                           : (a->eng.kind == MF_MLT_MMLT ? "MMLT over BDPT" : "PSSMLT over BDPT");
    mf_sds_describe(scene, &r, algo, msg, sizeof(msg));
    if (msg[0])
        fprintf(stderr, "metrofarm render: warning: %s\n", msg);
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
    if (mf_scene_file_load(&scene, a.scene, err, sizeof(err)) < 0) {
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
    warn_missing_light(scene, bvh, &a);
    if (a.mlt && !a.in_process && a.reference == NULL) {
        /* The embedded farm: a coordinator and a worker on loopback. */
        mf_bvh_destroy(bvh);
        mf_scene_destroy(scene);
        return mf_farm_local_render(a.scene, &a.eng, a.width, a.height, a.out, a.png, quiet,
                                    a.workers);
    }
    if (a.mlt) {
        int code = run_mlt(&a, scene, bvh, quiet);
        mf_bvh_destroy(bvh);
        mf_scene_destroy(scene);
        return code;
    }
    struct mf_film film;
    if ((rc = mf_film_init(&film, scene->camera.width, scene->camera.height)) == 0) {
        if (!quiet && isatty(STDERR_FILENO))
            a.opt.progress = on_progress;
        struct mf_runner_result res;
        struct mf_engine_options eng = a.eng;
        a.opt.caustic_pass = mf_engine_caustics_resolve(scene, bvh, &eng) == MF_CAUSTICS_ON;
        rc = mf_runner_render(scene, bvh, &a.opt, &film, &res);
        if (rc == 0 && a.opt.caustic_pass)
            rc = add_caustic_pass(scene, bvh, &a, &film);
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
