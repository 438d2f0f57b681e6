/* The farm's own cost, on the demo Cornell box.
 *
 *   build/bench/bench_farm scaling [repeats] [seconds]
 *       chain-phase mutations/s of the single-process engine (2 threads)
 *       and of the farm in this process with 1 worker x 1 thread,
 *       2 workers x 1 thread and 1 worker x 2 threads; PSSMLT at 256x256.
 *   build/bench/bench_farm coordinator [seconds]
 *       the coordinator loop thread's CPU share while 2 workers send a
 *       512x512 delta per lease about every second.
 *   build/bench/bench_farm headroom WORKERS [seconds]
 *       a load generator speaking the worker protocol (no rendering):
 *       WORKERS connections each send one 512x512 delta per second for a
 *       job of WORKERS chain groups; reports deltas merged per second, the
 *       coordinator's CPU share and the latency of a request queued behind
 *       the deltas.
 *   build/bench/bench_farm deltas [repeats] [seconds]
 *       film delta bytes per worker per second, tiled and compressed (as
 *       sent) against dense float32 (12 bytes a pixel for the same
 *       deltas), for MMLT jobs at 256x256, 1024x1024 and 3840x2160 on 2
 *       workers x 1 thread, 8 groups, paths of at most 5 bounces,
 *       1-second deltas.
 *
 * Repeats alternate the configurations so that drift on a shared machine
 * hits them alike; medians and ranges are printed as Markdown. */
#include <math.h>
#include <poll.h>
#include <pthread.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include <unistd.h>

#include <jansson.h>

#include "base/clock.h"
#include "base/error.h"
#include "base/log.h"
#include "client.h"
#include "coord.h"
#include "engine/engine.h"
#include "farm_cmd.h"
#include "farm_local.h"
#include "render/scene_file.h"
#include "worker.h"

#define WIRE(name) METROFARM__V1__ENVELOPE__BODY_##name

static const char *scene_path = MF_SOURCE_DIR "/scenes/cornell-box.json";

static double thread_cpu(pthread_t t)
{
    clockid_t id;
    struct timespec ts;
    if (pthread_getcpuclockid(t, &id) != 0 || clock_gettime(id, &ts) != 0)
        return 0.0;
    return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
}

static int cmp(const void *a, const void *b)
{
    double x = *(const double *)a, y = *(const double *)b;
    return (x > y) - (x < y);
}

static void stats(double *v, int n, double *med, double *lo, double *hi)
{
    qsort(v, (size_t)n, sizeof(double), cmp);
    *med = n % 2 ? v[n / 2] : 0.5 * (v[n / 2 - 1] + v[n / 2]);
    *lo = v[0];
    *hi = v[n - 1];
}

/* A farm in this process and a client connected to it; exits on failure. */
static void start_farm(struct mf_farm_local *f, struct mf_client *c, int workers, int threads)
{
    char why[600];
    if (mf_farm_local_start(f, workers, threads, why, sizeof(why)) < 0) {
        fprintf(stderr, "bench_farm: %s\n", why);
        exit(1);
    }
    if (mf_client_connect(c, f->addr, f->token, 30.0, why, sizeof(why)) < 0) {
        fprintf(stderr, "bench_farm: %s\n", why);
        exit(1);
    }
    usleep(200 * 1000); /* the workers connect */
}

/* One farm job; returns chain-phase mutations/s, and the coordinator loop
 * thread's CPU seconds per wall second over the job in *coord_share. */
static double farm_rate(int workers, int threads, int res, double seconds, double *coord_share)
{
    struct mf_farm_local f;
    struct mf_client c;
    start_farm(&f, &c, workers, threads);
    Metrofarm__V1__JobOptions o = METROFARM__V1__JOB_OPTIONS__INIT;
    o.algo = "pssmlt";
    o.time_budget = seconds;
    o.width = o.height = (uint32_t)res;
    o.max_depth = -1;
    o.p_large = -1;
    char job[64], out[4200], state[32];
    double cpu0 = thread_cpu(f.coord_thread), t0 = mf_clock_now();
    if (mf_farm_submit(&c, scene_path, &o, "bench", job, sizeof(job)) != 0 ||
        mf_farm_wait(&c, job, state, sizeof(state)) < 0) {
        fprintf(stderr, "bench_farm: the job did not finish\n");
        exit(1);
    }
    double cpu = thread_cpu(f.coord_thread) - cpu0, wall = mf_clock_now() - t0;
    snprintf(out, sizeof(out), "%s/bench.exr", f.dir);
    mf_farm_fetch(&c, job, out, NULL);
    snprintf(out, sizeof(out), "%s/bench.json", f.dir);
    json_t *r = json_load_file(out, 0, NULL);
    double rate = r ? json_number_value(json_object_get(r, "mutations_per_second")) : 0.0;
    json_decref(r);
    mf_client_close(&c);
    mf_farm_local_stop(&f);
    if (coord_share)
        *coord_share = cpu / wall;
    return rate;
}

static double engine_rate(int threads, int res, double seconds)
{
    char err[600];
    struct mf_scene *scene;
    struct mf_bvh *bvh;
    if (mf_scene_file_load(&scene, scene_path, err, sizeof(err)) < 0) {
        fprintf(stderr, "bench_farm: %s\n", err);
        exit(1);
    }
    mf_camera_set_resolution(&scene->camera, res, res);
    mf_bvh_create(&bvh, scene, MF_BVH_MEDIUM);
    struct mf_engine_options o;
    mf_engine_options_init(&o);
    o.threads = threads;
    o.time_budget = seconds;
    struct mf_engine_result r;
    double rate = 0.0;
    if (mf_engine_render(scene, bvh, &o, &r) == 0) {
        rate = (double)r.mutations / r.chain_seconds;
        mf_engine_result_close(&r);
    }
    mf_bvh_destroy(bvh);
    mf_scene_destroy(scene);
    return rate;
}

static void scaling(int repeats, double seconds)
{
    enum { CONFIGS = 4 };
    static const char *names[CONFIGS] = {"engine, one process, 2 threads",
                                         "farm, 1 worker x 1 thread", "farm, 2 workers x 1 thread",
                                         "farm, 1 worker x 2 threads"};
    double v[CONFIGS][32];
    for (int r = 0; r < repeats; r++) {
        v[0][r] = engine_rate(2, 256, seconds);
        v[1][r] = farm_rate(1, 1, 256, seconds, NULL);
        v[2][r] = farm_rate(2, 1, 256, seconds, NULL);
        v[3][r] = farm_rate(1, 2, 256, seconds, NULL);
        fprintf(stderr, "repeat %d: %.3g %.3g %.3g %.3g\n", r, v[0][r], v[1][r], v[2][r], v[3][r]);
    }
    double ratio21[32], ratio_over[32];
    for (int r = 0; r < repeats; r++) {
        ratio21[r] = v[2][r] / v[1][r];
        ratio_over[r] = v[3][r] / v[0][r];
    }
    printf("| configuration (PSSMLT, 256x256, %.0f s jobs) | mutations/s median | range |\n"
           "|---|---|---|\n",
           seconds);
    for (int k = 0; k < CONFIGS; k++) {
        double m, lo, hi;
        stats(v[k], repeats, &m, &lo, &hi);
        printf("| %s | %.3g | %.3g … %.3g |\n", names[k], m, lo, hi);
    }
    double m, lo, hi;
    stats(ratio21, repeats, &m, &lo, &hi);
    printf("\nscaling, 2 workers / 1 worker (same repeat): median %.2fx, range %.2f … %.2f\n", m,
           lo, hi);
    stats(ratio_over, repeats, &m, &lo, &hi);
    printf("farm (1 worker x 2 threads) / engine (2 threads): median %.3f, range %.3f … %.3f\n", m,
           lo, hi);
}

static void coordinator_share(double seconds)
{
    double share;
    double rate = farm_rate(2, 1, 512, seconds, &share);
    printf("| coordinator loop thread, 2 workers x 1 thread, 512x512, %.0f s job | CPU share of "
           "one core | %.2f %% | (%.3g mutations/s) |\n",
           seconds, 100.0 * share, rate);
}

/* ---- the load generator ----------------------------------------------- */

struct fake {
    struct mf_client c;
    uint64_t lease, epoch, seq;
    int has;
};

static void take_frames(struct fake *w)
{
    for (;;) {
        mf_envelope_t *in = NULL;
        char why[300];
        if (mf_client_recv(&w->c, 0.0, &in, why, sizeof(why)) != 0)
            return;
        if (in->body_case == WIRE(LEASE) && !w->has) {
            w->lease = in->lease->lease;
            w->epoch = in->lease->epoch;
            w->seq = 0;
            w->has = 1;
        }
        mf_frame_free(in);
    }
}

static void headroom(int workers, double seconds)
{
    mf_log_set_level(MF_LOG_WARN);
    char why[600];
    struct mf_farm_local f;
    /* The local farm's own worker renders nothing here: it is stopped as
     * soon as the coordinator runs. */
    if (mf_farm_local_start(&f, 1, 1, why, sizeof(why)) < 0) {
        fprintf(stderr, "bench_farm: %s\n", why);
        exit(1);
    }
    mf_worker_stop(f.worker[0]);
    pthread_join(f.worker_thread[0], NULL);
    mf_worker_destroy(f.worker[0]);
    f.workers = 0;
    struct fake *w = calloc((size_t)workers, sizeof(*w));
    for (int i = 0; i < workers; i++) {
        char name[32];
        snprintf(name, sizeof(name), "load-%d", i);
        if (mf_client_connect_as(&w[i].c, f.addr, f.token, METROFARM__V1__ROLE__ROLE_WORKER, name,
                                 1, 30.0, why, sizeof(why)) < 0) {
            fprintf(stderr, "bench_farm: %s\n", why);
            exit(1);
        }
    }
    struct mf_client c;
    mf_client_connect(&c, f.addr, f.token, 30.0, why, sizeof(why));
    Metrofarm__V1__JobOptions o = METROFARM__V1__JOB_OPTIONS__INIT;
    o.algo = "pssmlt";
    o.time_budget = seconds + 600;
    o.width = o.height = 512;
    o.groups = (uint32_t)workers;
    /* One chain per group: one lease per group, so each fake worker holds
     * exactly the one lease it renews. */
    o.chains = (uint32_t)workers;
    o.max_depth = -1;
    o.p_large = -1;
    o.pool_size = 50000;
    char job[64];
    if (mf_farm_submit(&c, scene_path, &o, "headroom", job, sizeof(job)) != 0) {
        fprintf(stderr, "bench_farm: submit failed\n");
        exit(1);
    }
    /* Wait for every fake worker's lease (the pool takes a moment). */
    for (int t = 0; t < 600; t++) {
        int have = 0;
        for (int i = 0; i < workers; i++) {
            take_frames(&w[i]);
            have += w[i].has;
        }
        if (have == workers)
            break;
        usleep(100 * 1000);
    }
    size_t n = 512u * 512u * 3u;
    float *rgb = calloc(n, sizeof(float));
    for (size_t i = 0; i < n; i++)
        rgb[i] = 1e-3f;
    double t0 = mf_clock_now(), cpu0 = thread_cpu(f.coord_thread);
    uint64_t sent = 0;
    double lat[4096];
    int nlat = 0;
    for (double next = t0; mf_clock_now() - t0 < seconds; next += 1.0) {
        while (mf_clock_now() < next)
            usleep(1000);
        for (int i = 0; i < workers; i++) {
            take_frames(&w[i]);
            if (!w[i].has)
                continue;
            Metrofarm__V1__FilmDelta d = METROFARM__V1__FILM_DELTA__INIT;
            d.lease = w[i].lease;
            d.epoch = w[i].epoch;
            d.sequence = ++w[i].seq;
            d.mutations = 1000;
            d.rgb.data = (uint8_t *)rgb;
            d.rgb.len = n * sizeof(float);
            mf_envelope_t env = METROFARM__V1__ENVELOPE__INIT;
            env.body_case = WIRE(FILM_DELTA);
            env.film_delta = &d;
            if (mf_client_send(&w[i].c, &env) == 0)
                sent++;
            Metrofarm__V1__Heartbeat h = METROFARM__V1__HEARTBEAT__INIT;
            h.n_leases = h.n_epochs = 1;
            h.leases = &w[i].lease;
            h.epochs = &w[i].epoch;
            env.body_case = WIRE(HEARTBEAT);
            env.heartbeat = &h;
            mf_client_send(&w[i].c, &env);
        }
        /* A request queued behind this second's deltas, on the last
         * worker's connection: answered once they are merged. */
        Metrofarm__V1__WorkersQuery q = METROFARM__V1__WORKERS_QUERY__INIT;
        q.request = 7;
        mf_envelope_t env = METROFARM__V1__ENVELOPE__INIT;
        env.body_case = WIRE(WORKERS_QUERY);
        env.workers_query = &q;
        double q0 = mf_clock_now();
        mf_client_send(&w[workers - 1].c, &env);
        for (;;) {
            mf_envelope_t *in = NULL;
            if (mf_client_recv(&w[workers - 1].c, 30.0, &in, why, sizeof(why)) != 0)
                break;
            int done = in->body_case == WIRE(WORKER_LIST);
            mf_frame_free(in);
            if (done) {
                if (nlat < 4096)
                    lat[nlat++] = mf_clock_now() - q0;
                break;
            }
        }
    }
    double wall = mf_clock_now() - t0, cpu = thread_cpu(f.coord_thread) - cpu0;
    /* What the coordinator merged, from its status. */
    Metrofarm__V1__JobQuery jq = METROFARM__V1__JOB_QUERY__INIT;
    jq.request = 9;
    jq.job = job;
    mf_envelope_t env = METROFARM__V1__ENVELOPE__INIT;
    env.body_case = WIRE(JOB_QUERY);
    env.job_query = &jq;
    mf_client_send(&c, &env);
    double merged = 0.0;
    for (;;) {
        mf_envelope_t *in = NULL;
        if (mf_client_recv(&c, 30.0, &in, why, sizeof(why)) != 0)
            break;
        if (in->body_case == WIRE(JOB_STATUS)) {
            merged = (double)in->job_status->jobs[0]->mutations / 1000.0;
            mf_frame_free(in);
            break;
        }
        mf_frame_free(in);
    }
    double m = 0, lo = 0, hi = 0;
    if (nlat > 0)
        stats(lat, nlat, &m, &lo, &hi);
    printf("| %d | %.1f | %.1f | %.1f %% | %.1f ms | %.1f … %.1f ms |\n", workers,
           (double)sent / wall, merged / wall, 100.0 * cpu / wall, 1e3 * m, 1e3 * lo, 1e3 * hi);
    for (int i = 0; i < workers; i++)
        mf_client_close(&w[i].c);
    mf_client_close(&c);
    free(w);
    free(rgb);
    mf_farm_local_stop(&f);
}

/* One job at w x h; per worker, bytes/s as sent and as dense: the two
 * workers' bytes over the job's wall time (submit to done), halved. */
static void delta_rates(int w, int h, double seconds, double *sent, double *dense, double *frames)
{
    struct mf_farm_local f;
    struct mf_client c;
    start_farm(&f, &c, 2, 1);
    Metrofarm__V1__JobOptions o = METROFARM__V1__JOB_OPTIONS__INIT;
    o.algo = "mmlt";
    o.time_budget = seconds;
    o.width = (uint32_t)w;
    o.height = (uint32_t)h;
    o.groups = 8;
    o.max_depth = 5;
    o.p_large = -1;
    char job[64], state[32];
    double t0 = mf_clock_now();
    if (mf_farm_submit(&c, scene_path, &o, "bench", job, sizeof(job)) != 0 ||
        mf_farm_wait(&c, job, state, sizeof(state)) < 0) {
        fprintf(stderr, "bench_farm: the job did not finish\n");
        exit(1);
    }
    double wall = mf_clock_now() - t0, deltas = 0.0, parts = 0.0;
    *sent = *dense = 0.0;
    for (int i = 0; i < f.workers; i++) {
        struct mf_worker_delta_counts k;
        mf_worker_get_delta_counts(f.worker[i], &k);
        *sent += (double)k.bytes / wall / f.workers;
        *dense += (double)k.dense_bytes / wall / f.workers;
        deltas += (double)k.deltas;
        parts += (double)k.frames;
    }
    *frames = deltas > 0 ? parts / deltas : 0.0;
    mf_client_close(&c);
    mf_farm_local_stop(&f);
}

static void delta_bytes(int repeats, double seconds)
{
    static const int sizes[][2] = {{256, 256}, {1024, 1024}, {3840, 2160}};
    enum { NS = 3 };
    double sent[NS][32], dense[NS][32], frames[NS][32];
    for (int r = 0; r < repeats; r++)
        for (int k = 0; k < NS; k++)
            delta_rates(sizes[k][0], sizes[k][1], seconds, &sent[k][r], &dense[k][r],
                        &frames[k][r]);
    printf("| film | dense B/s per worker, median (range) | tiled+zstd B/s per worker, median "
           "(range) | ratio | frames per delta |\n|---|---|---|---|---|\n");
    for (int k = 0; k < NS; k++) {
        double ratio[32], sm, sl, sh, dm, dl, dh, rm, rl, rh, fm, fl, fh;
        for (int r = 0; r < repeats; r++)
            ratio[r] = sent[k][r] > 0 ? dense[k][r] / sent[k][r] : 0.0;
        stats(sent[k], repeats, &sm, &sl, &sh);
        stats(dense[k], repeats, &dm, &dl, &dh);
        stats(ratio, repeats, &rm, &rl, &rh);
        stats(frames[k], repeats, &fm, &fl, &fh);
        printf("| %dx%d | %.3g (%.3g … %.3g) | %.3g (%.3g … %.3g) | %.0f× (%.0f … %.0f) | %.2g "
               "(%.2g … %.2g) |\n",
               sizes[k][0], sizes[k][1], dm, dl, dh, sm, sl, sh, rm, rl, rh, fm, fl, fh);
    }
}

int main(int argc, char **argv)
{
    mf_log_set_level(MF_LOG_WARN);
    if (argc >= 2 && strcmp(argv[1], "scaling") == 0) {
        int repeats = argc > 2 ? atoi(argv[2]) : 3;
        double seconds = argc > 3 ? atof(argv[3]) : 10.0;
        if (repeats < 1 || repeats > 32)
            repeats = 3;
        scaling(repeats, seconds);
        return 0;
    }
    if (argc >= 2 && strcmp(argv[1], "coordinator") == 0) {
        coordinator_share(argc > 2 ? atof(argv[2]) : 15.0);
        return 0;
    }
    if (argc >= 3 && strcmp(argv[1], "headroom") == 0) {
        printf("| simulated workers | deltas sent/s | deltas merged/s | coordinator CPU | "
               "queued-request latency median | range |\n|---|---|---|---|---|---|\n");
        headroom(atoi(argv[2]), argc > 3 ? atof(argv[3]) : 10.0);
        return 0;
    }
    if (argc >= 2 && strcmp(argv[1], "deltas") == 0) {
        int repeats = argc > 2 ? atoi(argv[2]) : 3;
        if (repeats < 1 || repeats > 32)
            repeats = 3;
        delta_bytes(repeats, argc > 3 ? atof(argv[3]) : 10.0);
        return 0;
    }
    fprintf(stderr, "usage: bench_farm scaling [repeats] [seconds] | coordinator [seconds] | "
                    "headroom WORKERS [seconds] | deltas [repeats] [seconds]\n");
    return 2;
}
