/* Owns the embedded farm: its folder, its token, the coordinator's and
 * the workers' threads, and `metrofarm render`'s use of it. */
#include "farm_local.h"

#include <errno.h>
#include <fcntl.h>
#include <jansson.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include "base/error.h"
#include "base/log.h"
#include "base/path.h"
#include "client.h"
#include "coord.h"
#include "engine/report.h"
#include "farm_cmd.h"
#include "net/auth.h"
#include "net/wire.h"
#include "render/runner.h"
#include "render_cmd.h"
#include "worker.h"

static double jnum(json_t *o, const char *a, const char *b)
{
    json_t *v = json_object_get(o, a);
    if (b)
        v = json_object_get(v, b);
    return json_is_number(v) ? json_number_value(v) : 0.0;
}

/* The same summary the in-process engine prints, from the job's report. */
static void print_summary(json_t *r)
{
    const char *algo = json_string_value(json_object_get(r, "algorithm"));
    double b = jnum(r, "pool", "b"), se = jnum(r, "pool", "b_se");
    printf("%s: pool %.0f samples, b* = %.6g +- %.2g (%.2f %%), weight ESS %.0f, largest share "
           "%.2g, zero %.1f %%\n",
           algo ? algo : "?", jnum(r, "pool", "samples"), b, se, b > 0 ? 100.0 * se / b : 0.0,
           jnum(r, "pool", "weight_ess"), jnum(r, "pool", "max_share"),
           100.0 * jnum(r, "pool", "zero_fraction"));
    printf("%.0f chains in %.0f groups: %.4g mutations, %.3g mutations/s, acceptance small %.2f "
           "large %.2f\n",
           jnum(r, "chains", NULL),
           (double)json_array_size(
               json_object_get(json_object_get(r, "groups"), "tile_rel_rms_per_group")),
           jnum(r, "mutations", NULL), jnum(r, "mutations_per_second", NULL),
           jnum(r, "acceptance", "small"), jnum(r, "acceptance", "large"));
    char rhat[48] = "n/a (fewer than 4 batches)";
    if (json_is_number(json_object_get(json_object_get(r, "convergence"), "max_rhat")))
        snprintf(rhat, sizeof(rhat), "%.4f", jnum(r, "convergence", "max_rhat"));
    printf("estimated relative error %.4g, max R-hat %s; non-finite dropped: %.0f proposals, "
           "%.0f splats; replay mismatches %.0f; leases re-issued %.0f\n",
           jnum(r, "est_rel_error", NULL), rhat, jnum(r, "counts", "nonfinite_proposals"),
           jnum(r, "counts", "nonfinite_splats"), jnum(r, "counts", "replay_mismatches"),
           jnum(r, "farm", "leases_reissued"));
}

static void *on_coord_thread(void *arg)
{
    mf_coord_run(arg);
    return NULL;
}

static void *on_worker_thread(void *arg)
{
    mf_worker_run(arg);
    return NULL;
}

/* 32 random bytes in hex, written to a file only this user can read. */
static int make_token(struct mf_farm_local *f, char *why, size_t why_len)
{
    uint8_t rnd[MF_NONCE_BYTES];
    snprintf(f->token_path, sizeof(f->token_path), "%s/token", f->dir);
    int fd = -1;
    if (mf_auth_nonce(rnd) == 0) {
        mf_sha256_hex(rnd, f->token);
        fd = open(f->token_path, O_WRONLY | O_CREAT | O_EXCL, 0600);
    }
    int ok = fd >= 0 && write(fd, f->token, strlen(f->token)) == (ssize_t)strlen(f->token);
    if (fd >= 0 && close(fd) != 0)
        ok = 0;
    if (!ok) {
        snprintf(why, why_len, "cannot make a token for the local farm: %s", strerror(errno));
        return MF_EIO;
    }
    return 0;
}

int mf_farm_local_start(struct mf_farm_local *f, int workers, int threads, int delta_compression,
                        char *why, size_t why_len)
{
    memset(f, 0, sizeof(*f));
    const char *tmp = getenv("TMPDIR");
    snprintf(f->dir, sizeof(f->dir), "%s/metrofarm-XXXXXX", tmp && tmp[0] ? tmp : "/tmp");
    if (workers < 1 || workers > MF_FARM_LOCAL_MAX || mkdtemp(f->dir) == NULL) {
        snprintf(why, why_len, "cannot create a folder for the local farm: %s", strerror(errno));
        return MF_EIO;
    }
    char data[4200];
    snprintf(data, sizeof(data), "%s/coordinator", f->dir);
    int rc = make_token(f, why, why_len);
    if (rc < 0)
        return rc;
    struct mf_coord_options co;
    mf_coord_options_init(&co);
    co.listen = "127.0.0.1:0";
    co.data_dir = data;
    co.client_token = f->token_path;
    co.pool_threads = threads * workers;
    /* Its data folder goes with the process, so no restart could ever read
     * a checkpoint: writing one (a copy of every group's film on the loop,
     * then the file) would be work for nothing. */
    co.checkpoint_interval = 0;
    rc = mf_coord_create(&f->coord, &co, why, why_len);
    if (rc < 0)
        return rc;
    if (pthread_create(&f->coord_thread, NULL, on_coord_thread, f->coord) != 0) {
        mf_coord_destroy(f->coord);
        f->coord = NULL;
        snprintf(why, why_len, "cannot start the coordinator's thread");
        return MF_ENOMEM;
    }
    snprintf(f->addr, sizeof(f->addr), "127.0.0.1:%d", mf_coord_port(f->coord));
    for (int i = 0; i < workers; i++) {
        char cache[4200], name[32];
        snprintf(cache, sizeof(cache), "%s/worker-cache-%d", f->dir, i);
        snprintf(name, sizeof(name), workers == 1 ? "local" : "local-%d", i);
        struct mf_worker_options wo;
        mf_worker_options_init(&wo);
        wo.coordinator = f->addr;
        wo.threads = threads;
        wo.cache_dir = cache;
        wo.name = name;
        wo.token_file = f->token_path;
        wo.delta_compression = delta_compression;
        wo.local_films = 1;
        if ((rc = mf_worker_create(&f->worker[i], &wo, why, why_len)) < 0)
            return rc;
        if (pthread_create(&f->worker_thread[i], NULL, on_worker_thread, f->worker[i]) != 0) {
            mf_worker_destroy(f->worker[i]);
            f->worker[i] = NULL;
            snprintf(why, why_len, "cannot start a worker's thread");
            return MF_ENOMEM;
        }
        f->workers = i + 1;
    }
    return 0;
}

void mf_farm_local_stop(struct mf_farm_local *f)
{
    for (int i = 0; i < f->workers; i++)
        mf_worker_stop(f->worker[i]);
    for (int i = 0; i < f->workers; i++) {
        pthread_join(f->worker_thread[i], NULL);
        mf_worker_destroy(f->worker[i]);
    }
    if (f->coord) {
        mf_coord_stop(f->coord);
        pthread_join(f->coord_thread, NULL);
        mf_coord_destroy(f->coord);
    }
    if (f->dir[0])
        mf_path_remove_tree(f->dir);
    memset(f, 0, sizeof(*f));
}

int mf_farm_local_render(const char *scene, const struct mf_engine_options *e, int width,
                         int height, const char *out, const char *png, int quiet, int workers)
{
    /* The farm's own log stays out of the way of the command's output: the
     * command has already reported the scene's warnings once, naming the
     * user's file, and the embedded daemons would repeat each (twice, with
     * their internal paths). Re-issued leases show in the final summary. */
    mf_log_set_level(MF_LOG_ERROR);
    char why[600];
    struct mf_farm_local farm;
    int code = MF_EXIT_FAILURE;
    int cores = e->threads > 0 ? e->threads : mf_runner_cpu_count();
    int per = cores / workers > 0 ? cores / workers : 1;
    if (mf_farm_local_start(&farm, workers, per, MF_DELTA_COMPRESSION_AUTO, why, sizeof(why)) < 0) {
        fprintf(stderr, "metrofarm render: cannot start the embedded farm: %s\n", why);
        goto done;
    }
    struct mf_client c;
    if (mf_client_connect(&c, farm.addr, farm.token, 30.0, why, sizeof(why)) < 0) {
        fprintf(stderr, "metrofarm: %s\n", why);
        goto done;
    }
    Metrofarm__V1__JobOptions o = METROFARM__V1__JOB_OPTIONS__INIT;
    mf_wire_options_to_msg(&o, e, width, height);
    char job[64], state[32] = "";
    code = mf_farm_submit(&c, scene, &o, NULL, job, sizeof(job));
    if (code == MF_EXIT_OK && mf_farm_watch(&c, job, quiet, state, sizeof(state)) < 0)
        code = MF_EXIT_FAILURE;
    if (code == MF_EXIT_OK && mf_farm_fetch(&c, job, out ? out : "render.exr", png) < 0)
        code = MF_EXIT_FAILURE;
    if (code == MF_EXIT_OK && !mf_wire_job_state_is(state, MF_WIRE_JOB_DONE))
        code = MF_EXIT_JOB_FAILED;
    if (code == MF_EXIT_OK) {
        /* The report tells whether light reached the camera. */
        char rep[4200];
        mf_path_with_ext(out ? out : "render.exr", ".json", rep, sizeof(rep));
        json_t *r = json_load_file(rep, 0, NULL);
        const char *stop = r ? json_string_value(json_object_get(r, "stop")) : NULL;
        json_t *cp = json_object_get(json_object_get(r, "estimators"), "caustic_pass");
        double caustic = json_number_value(json_object_get(cp, "mean_luminance"));
        if (stop && strcmp(stop, mf_report_stop_name(MF_STOP_NO_LIGHT)) == 0 && caustic > 0.0) {
            printf("the chains have no light of their own (the seed pool's weights are all "
                   "zero): the image is the separate passes', the caustic pass's included\n");
        } else if (stop && strcmp(stop, mf_report_stop_name(MF_STOP_NO_LIGHT)) == 0) {
            printf("no light reaches the camera: the seed pool's weights are all zero; the "
                   "image holds only what the separate pass found\n");
            code = MF_EXIT_NO_LIGHT;
        } else if (r) {
            print_summary(r);
        }
        json_decref(r);
    }
    mf_client_close(&c);
done:
    mf_farm_local_stop(&farm);
    return code;
}
