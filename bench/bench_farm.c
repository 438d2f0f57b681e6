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
 *   build/bench/bench_farm scale WORKERS [seconds] [size]
 *       WORKERS simulated workers (the load generator's protocol, no
 *       rendering) on one job of 16 groups at size x size (1024), each
 *       sending a tiled, compressed delta per lease per second (spread
 *       over the second) whose film has a share MF_BENCH_FILL (0.02) of
 *       its pixels set, across every tile; reports deltas sent and
 *       applied per second, bytes per second into the coordinator, the
 *       loop thread's and the thread pool's CPU, and the latency from a
 *       delta's sending to its line in the apply log (applied).
 *   build/bench/bench_farm deltas [repeats] [seconds]
 *       film delta bytes per worker per second, tiled and compressed (as
 *       sent) against dense float32 (12 bytes a pixel for the same
 *       deltas), for MMLT jobs at 256x256, 1024x1024 and 3840x2160 on 2
 *       workers x 1 thread, 8 groups, paths of at most 5 bounces,
 *       1-second deltas.
 *
 * Repeats alternate the configurations so that drift on a shared machine
 * hits them alike; medians and ranges are printed as Markdown. */
#include <fcntl.h>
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
#include "net/delta_codec.h"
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
    /* Compressed, as a worker on another machine sends its deltas (the
     * bytes are what the deltas mode measures). */
    if (mf_farm_local_start(f, workers, threads, MF_DELTA_COMPRESSION_ON, why, sizeof(why)) < 0) {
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
    if (mf_farm_local_start(&f, 1, 1, MF_DELTA_COMPRESSION_ON, why, sizeof(why)) < 0) {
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

/* ---- many simulated workers on a large film ---------------------------- */

#define SIM_LEASES 4
#define SIM_SEQS 64

struct sim {
    struct mf_client c;
    uint64_t lease[SIM_LEASES], epoch[SIM_LEASES], seq[SIM_LEASES];
    int n;
};

/* Leases in and out (a move or split sends a LeaseEnd). */
static void sim_take(struct sim *w)
{
    for (;;) {
        mf_envelope_t *in = NULL;
        char why[300];
        if (mf_client_recv(&w->c, 0.0, &in, why, sizeof(why)) != 0)
            return;
        if (in->body_case == WIRE(LEASE) && w->n < SIM_LEASES) {
            w->lease[w->n] = in->lease->lease;
            w->epoch[w->n] = in->lease->epoch;
            w->seq[w->n++] = 0;
        } else if (in->body_case == WIRE(LEASE_END)) {
            for (int k = 0; k < w->n; k++)
                if (w->lease[k] == in->lease_end->lease) {
                    w->n--;
                    w->lease[k] = w->lease[w->n];
                    w->epoch[k] = w->epoch[w->n];
                    w->seq[k] = w->seq[w->n];
                    break;
                }
        }
        mf_frame_free(in);
    }
}

/* A film of size^2 pixels of which a share fill (spread over the whole
 * film, so every tile is sent) holds small positive values: the splats of
 * one lease's chains in a second. Encoded once, sent by every simulated
 * worker. */
static int sim_encode(struct mf_delta_encoding *e, int size, double fill)
{
    size_t n = (size_t)size * (size_t)size;
    float *rgb = calloc(3 * n, sizeof(float));
    if (rgb == NULL)
        return -1;
    uint64_t x = 88172645463325252ULL;
    for (size_t i = 0; i < n; i++) {
        x ^= x << 13;
        x ^= x >> 7;
        x ^= x << 17;
        if ((double)(x >> 11) * 0x1.0p-53 < fill)
            for (int k = 0; k < 3; k++)
                rgb[3 * i + k] = 1e-3f * (float)(1 + ((x >> (8 * k)) & 255));
    }
    int rc = mf_delta_codec_encode(e, rgb, size, size, MF_DELTA_TILE, MF_DELTA_CODEC_SHUFFLE_ZSTD);
    free(rgb);
    return rc;
}

static void sim_send(struct sim *w, int k, const struct mf_delta_encoding *e,
                     Metrofarm__V1__FilmTile **tiles, uint64_t *bytes)
{
    Metrofarm__V1__FilmDelta d = METROFARM__V1__FILM_DELTA__INIT;
    d.lease = w->lease[k];
    d.epoch = w->epoch[k];
    d.sequence = ++w->seq[k];
    d.mutations = 1000;
    d.tile_size = (uint32_t)e->grid.tile;
    d.tile_codec = (uint32_t)e->codec;
    d.parts = 1;
    d.n_tiles = e->count;
    d.tiles = tiles;
    mf_envelope_t env = METROFARM__V1__ENVELOPE__INIT;
    env.body_case = WIRE(FILM_DELTA);
    env.film_delta = &d;
    if (mf_client_send(&w->c, &env) == 0)
        *bytes += metrofarm__v1__envelope__get_packed_size(&env) + 4;
    Metrofarm__V1__Heartbeat h = METROFARM__V1__HEARTBEAT__INIT;
    h.n_leases = h.n_epochs = (size_t)w->n;
    h.leases = w->lease;
    h.epochs = w->epoch;
    env.body_case = WIRE(HEARTBEAT);
    env.heartbeat = &h;
    mf_client_send(&w->c, &env);
}

/* The apply log's new lines: each applied (lease, sequence) against when
 * it was sent. sent[lease - first][sequence % SIM_SEQS]. */
static void sim_applied(FILE *log, double (*sent)[SIM_SEQS], uint64_t first, size_t span,
                        double *lat, int *nlat, int cap, uint64_t *applied)
{
    char line[400];
    while (fgets(line, sizeof(line), log)) {
        unsigned long long lease, epoch, seq, mut;
        if (sscanf(line, "apply %*s %llu %llu %llu %llu", &lease, &epoch, &seq, &mut) != 4)
            continue;
        (*applied)++;
        if (lease < first || lease - first >= span)
            continue;
        double t = sent[lease - first][seq % SIM_SEQS];
        if (t > 0 && *nlat < cap)
            lat[(*nlat)++] = mf_clock_now() - t;
    }
    clearerr(log);
}

static double process_cpu(void)
{
    struct timespec t;
    clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &t);
    return (double)t.tv_sec + 1e-9 * (double)t.tv_nsec;
}

static void *on_sim_coord(void *arg)
{
    mf_coord_run(arg);
    return NULL;
}

/* WORKERS simulated workers, each sending a tiled delta of a size^2 film
 * per lease per second, spread over the second, on one job of 16 groups
 * and one chain per worker (16 leases a group: one a worker). The
 * coordinator runs in this process without checkpoints; the apply log
 * says when each delta was applied. */
static void scale(int workers, double seconds, int size, double fill)
{
    char dir[4096], why[600], token_path[4200], log_path[4200], data[4200];
    const char *tmp = getenv("TMPDIR");
    snprintf(dir, sizeof(dir), "%s/metrofarm-scale-XXXXXX", tmp && tmp[0] ? tmp : "/tmp");
    if (mkdtemp(dir) == NULL) {
        perror("bench_farm: mkdtemp");
        exit(1);
    }
    char token[72];
    uint64_t x = (uint64_t)time(NULL) ^ ((uint64_t)getpid() << 32);
    for (int i = 0; i < 64; i++) {
        x = x * 6364136223846793005ULL + 1442695040888963407ULL;
        token[i] = "0123456789abcdef"[(x >> 60) & 15];
    }
    token[64] = '\0';
    snprintf(token_path, sizeof(token_path), "%s/token", dir);
    snprintf(log_path, sizeof(log_path), "%s/apply.log", dir);
    snprintf(data, sizeof(data), "%s/data", dir);
    int tfd = open(token_path, O_WRONLY | O_CREAT | O_EXCL, 0600);
    FILE *tf = tfd >= 0 ? fdopen(tfd, "w") : NULL;
    if (tf == NULL || fprintf(tf, "%s\n", token) < 0 || fclose(tf) != 0) {
        fprintf(stderr, "bench_farm: cannot write %s\n", token_path);
        exit(1);
    }
    struct mf_coord_options co;
    mf_coord_options_init(&co);
    co.listen = "127.0.0.1:0";
    co.data_dir = data;
    co.client_token = token_path;
    co.checkpoint_interval = 0;
    co.apply_log = log_path;
    struct mf_coord *coord;
    pthread_t coord_thread;
    if (mf_coord_create(&coord, &co, why, sizeof(why)) < 0 ||
        pthread_create(&coord_thread, NULL, on_sim_coord, coord) != 0) {
        fprintf(stderr, "bench_farm: %s\n", why);
        exit(1);
    }
    char addr[64];
    snprintf(addr, sizeof(addr), "127.0.0.1:%d", mf_coord_port(coord));
    struct sim *w = calloc((size_t)workers, sizeof(*w));
    for (int i = 0; i < workers; i++) {
        char name[32];
        snprintf(name, sizeof(name), "sim-%d", i);
        if (mf_client_connect_as(&w[i].c, addr, token, METROFARM__V1__ROLE__ROLE_WORKER, name, 1,
                                 30.0, why, sizeof(why)) < 0) {
            fprintf(stderr, "bench_farm: worker %d: %s\n", i, why);
            exit(1);
        }
    }
    struct mf_client c;
    if (mf_client_connect(&c, addr, token, 30.0, why, sizeof(why)) < 0) {
        fprintf(stderr, "bench_farm: %s\n", why);
        exit(1);
    }
    Metrofarm__V1__JobOptions o = METROFARM__V1__JOB_OPTIONS__INIT;
    o.algo = "pssmlt";
    o.time_budget = seconds + 600;
    o.width = o.height = (uint32_t)size;
    o.groups = 16;
    o.chains = (uint32_t)(workers > 16 ? workers : 16);
    o.max_depth = -1;
    o.p_large = -1;
    o.pool_size = 50000;
    char job[64];
    if (mf_farm_submit(&c, scene_path, &o, "scale", job, sizeof(job)) != 0) {
        fprintf(stderr, "bench_farm: submit failed\n");
        exit(1);
    }
    int have = 0;
    for (int t = 0; t < 3000 && have < workers; t++) {
        have = 0;
        for (int i = 0; i < workers; i++) {
            sim_take(&w[i]);
            have += w[i].n > 0;
        }
        usleep(100 * 1000);
    }
    struct mf_delta_encoding e;
    if (sim_encode(&e, size, fill) < 0) {
        fprintf(stderr, "bench_farm: cannot encode the delta\n");
        exit(1);
    }
    Metrofarm__V1__FilmTile *tile = calloc(e.count + 1, sizeof(*tile));
    Metrofarm__V1__FilmTile **tiles = calloc(e.count + 1, sizeof(*tiles));
    for (size_t i = 0; i < e.count; i++) {
        metrofarm__v1__film_tile__init(&tile[i]);
        tile[i].index = e.tiles[i].index;
        tile[i].data.data = (uint8_t *)e.tiles[i].data;
        tile[i].data.len = e.tiles[i].len;
        tiles[i] = &tile[i];
    }
    uint64_t first = UINT64_MAX, last = 0;
    for (int i = 0; i < workers; i++)
        for (int k = 0; k < w[i].n; k++) {
            first = w[i].lease[k] < first ? w[i].lease[k] : first;
            last = w[i].lease[k] > last ? w[i].lease[k] : last;
        }
    size_t span = first <= last ? (size_t)(last - first + 1) + 1024 : 1;
    double(*sent)[SIM_SEQS] = calloc(span, sizeof(*sent));
    int cap = (int)(seconds * workers * SIM_LEASES) + 1024, nlat = 0;
    double *lat = calloc((size_t)cap, sizeof(double));
    FILE *log = fopen(log_path, "r");
    uint64_t bytes = 0, deltas = 0, applied = 0, applied0 = 0;
    double t0 = mf_clock_now(), cpu0 = thread_cpu(coord_thread), gen0 = thread_cpu(pthread_self());
    double proc0 = process_cpu();
    if (log)
        sim_applied(log, sent, first, span, lat, &nlat, 0, &applied0);
    for (int second = 0; mf_clock_now() - t0 < seconds; second++) {
        for (int i = 0; i < workers; i++) {
            double at = t0 + second + (double)i / workers;
            while (mf_clock_now() < at) {
                if (log)
                    sim_applied(log, sent, first, span, lat, &nlat, cap, &applied);
                usleep(500);
            }
            sim_take(&w[i]);
            for (int k = 0; k < w[i].n; k++) {
                if (w[i].lease[k] >= first && w[i].lease[k] - first < span)
                    sent[w[i].lease[k] - first][(w[i].seq[k] + 1) % SIM_SEQS] = mf_clock_now();
                sim_send(&w[i], k, &e, tiles, &bytes);
                deltas++;
            }
        }
    }
    /* What was sent drains (bounded): the last deltas' latency counts too. */
    for (double end = mf_clock_now() + 30.0; log && applied < deltas && mf_clock_now() < end;) {
        for (int i = 0; i < workers; i++)
            sim_take(&w[i]);
        sim_applied(log, sent, first, span, lat, &nlat, cap, &applied);
        usleep(1000);
    }
    double wall = mf_clock_now() - t0;
    double loop = thread_cpu(coord_thread) - cpu0, gen = thread_cpu(pthread_self()) - gen0;
    double pool = process_cpu() - proc0 - loop - gen;
    double m = 0, lo = 0, hi = 0, p90 = 0;
    if (nlat > 0) {
        stats(lat, nlat, &m, &lo, &hi);
        p90 = lat[(int)(0.9 * (nlat - 1))];
    }
    printf("| %d | %dx%d | %d | %.1f | %.1f | %.3g | %.1f %% | %.0f %% | %.0f ms | %.0f ms | %.0f "
           "ms | %.1f s |\n",
           workers, size, size, have, (double)deltas / wall, (double)applied / wall,
           (double)bytes / wall, 100.0 * loop / wall, 100.0 * pool / wall, 1e3 * m, 1e3 * p90,
           1e3 * hi, wall);
    if (log)
        fclose(log);
    for (int i = 0; i < workers; i++)
        mf_client_close(&w[i].c);
    mf_client_close(&c);
    mf_coord_stop(coord);
    pthread_join(coord_thread, NULL);
    mf_coord_destroy(coord);
    mf_delta_codec_encoding_close(&e);
    free(tile);
    free(tiles);
    free(sent);
    free(lat);
    free(w);
    char cmd[4300];
    snprintf(cmd, sizeof(cmd), "rm -rf '%s'", dir);
    if (system(cmd) != 0)
        fprintf(stderr, "bench_farm: cannot remove %s\n", dir);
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
    if (argc >= 3 && strcmp(argv[1], "scale") == 0) {
        const char *fill = getenv("MF_BENCH_FILL");
        printf("| simulated workers | film | holding a lease | deltas sent/s | deltas applied/s | "
               "bytes/s in | loop CPU | pool threads CPU | receipt-to-applied median | p90 | max "
               "| wall |\n|---|---|---|---|---|---|---|---|---|---|---|---|\n");
        scale(atoi(argv[2]), argc > 3 ? atof(argv[3]) : 10.0, argc > 4 ? atoi(argv[4]) : 1024,
              fill ? atof(fill) : 0.02);
        return 0;
    }
    if (argc >= 2 && strcmp(argv[1], "deltas") == 0) {
        int repeats = argc > 2 ? atoi(argv[2]) : 3;
        if (repeats < 1 || repeats > 32)
            repeats = 3;
        delta_bytes(repeats, argc > 3 ? atof(argv[3]) : 10.0);
        return 0;
    }
    fprintf(stderr,
            "usage: bench_farm scaling [repeats] [seconds] | coordinator [seconds] | "
            "headroom WORKERS [seconds] | scale WORKERS [seconds] [size] | deltas [repeats] "
            "[seconds]\n");
    return 2;
}
