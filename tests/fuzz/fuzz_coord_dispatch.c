/* The coordinator's dispatch with no socket: each input gets a fresh
 * coordinator (its own loop and data folder) and one peer on a detached
 * connection (server_peer_detached), fed the input's frames one at a time
 * through the connection's frame reader and the server's on_frame, as if
 * read from one connection. The first byte picks the peer:
 *   bits 0-1: 0 before its Hello, 1 a client, 2 a worker (3 is 0 again);
 *   bit 2:    a fixture job first: another detached client uploads
 *             FUZZ_SCENE_JSON and submits it, and the job's seed pool is
 *             done, so a worker is leased its chains at once.
 * Between frames the loop runs without waiting, then waits only for work
 * queued on the thread pool (scene loads, seed pools), and every write
 * counts as done; the coordinator's own tick is stopped so that no timer
 * decides what happens. After the last frame one statistics tick and one
 * lease expiry run, and the coordinator is destroyed: everything must be
 * freed (LeakSanitizer). */
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#include "base/clock.h"
#include "coord_int.h"
#include "harness.h"

#define TARGET "fuzz_coord_dispatch"

static int alive(struct mf_coord *co, const struct peer *p)
{
    for (struct peer *q = co->peers; q; q = q->next)
        if (q == p)
            return 1;
    return 0;
}

/* Runs what the last frame set going: writes complete (so a file being
 * sent goes on chunk by chunk), callbacks run, thread-pool work ends. */
static void settle(struct mf_coord *co)
{
    for (int round = 0; round < 256; round++) {
        int pending = 0;
        for (struct peer *q = co->peers; q; q = q->next)
            if (q->conn->queued > 0 && !q->conn->closing) {
                pending = 1;
                mf_conn_detached_written(q->conn);
            }
        uv_run(&co->loop, UV_RUN_NOWAIT);
        while (co->loop.active_reqs.count > 0)
            uv_run(&co->loop, UV_RUN_ONCE);
        if (!pending)
            break;
    }
}

static void feed_envelope(struct mf_coord *co, struct peer *p, const mf_envelope_t *env)
{
    uint8_t *buf;
    size_t len;
    if (mf_frame_pack(env, MF_FRAME_DEFAULT_LIMIT, &buf, &len) < 0)
        abort();
    mf_conn_feed(p->conn, buf, len);
    free(buf);
    settle(co);
}

/* A client uploads the fixture scene and submits it: after settle the job
 * has its seed pool and waits for workers. The client stays connected
 * (a job whose submitter has gone is dropped before it is queued). */
static void fixture_job(struct mf_coord *co)
{
    struct peer *c = server_peer_detached(co, METROFARM__V1__ROLE__ROLE_CLIENT);
    if (c == NULL)
        abort();
    static const char scene[] = FUZZ_SCENE_JSON;
    uint8_t sha[MF_SHA256_BYTES];
    mf_sha256(scene, sizeof(scene) - 1, sha);
    Metrofarm__V1__BlobChunk b = METROFARM__V1__BLOB_CHUNK__INIT;
    b.sha256.data = sha;
    b.sha256.len = sizeof(sha);
    b.size = sizeof(scene) - 1;
    b.data.data = (uint8_t *)scene;
    b.data.len = sizeof(scene) - 1;
    b.request = 1;
    mf_envelope_t env = METROFARM__V1__ENVELOPE__INIT;
    env.body_case = WIRE(BLOB);
    env.blob = &b;
    feed_envelope(co, c, &env);

    Metrofarm__V1__FileRef f = METROFARM__V1__FILE_REF__INIT, *files[1] = {&f};
    f.path = "scene.json";
    f.sha256 = b.sha256;
    f.size = b.size;
    Metrofarm__V1__JobOptions o = METROFARM__V1__JOB_OPTIONS__INIT;
    o.algo = "pssmlt";
    o.mutations_per_pixel = 1000;
    o.chains = 8;
    o.groups = 8;
    o.pool_size = 256;
    o.seed = 1;
    o.max_depth = -1;
    o.p_large = -1;
    Metrofarm__V1__Submit s = METROFARM__V1__SUBMIT__INIT;
    s.request = 2;
    s.name = "fixture";
    s.scene = "scene.json";
    s.n_files = 1;
    s.files = files;
    s.options = &o;
    env.body_case = WIRE(SUBMIT);
    env.submit = &s;
    feed_envelope(co, c, &env);
    if (co->job_count != 1 || co->jobs[0]->state != JOB_RUNNING) {
        fprintf(stderr, TARGET ": the fixture job did not start\n");
        abort();
    }
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size);

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    if (size < 1)
        return 0;
    char dir[300], why[300];
    fuzz_fresh_dir(TARGET, dir, sizeof(dir));
    struct mf_coord_options opt;
    mf_coord_options_init(&opt);
    opt.listen = "127.0.0.1:0"; /* bound, never connected to */
    opt.data_dir = dir;
    opt.frame_limit = 1u << 20;
    opt.max_queued = 4u << 20;
    struct mf_coord *co;
    if (mf_coord_create(&co, &opt, why, sizeof(why)) < 0) {
        fprintf(stderr, TARGET ": %s\n", why);
        abort();
    }
    uv_timer_stop(&co->tick);
    static const int roles[4] = {0, METROFARM__V1__ROLE__ROLE_CLIENT,
                                 METROFARM__V1__ROLE__ROLE_WORKER, 0};
    if (data[0] & 4)
        fixture_job(co);
    struct peer *p = server_peer_detached(co, roles[data[0] & 3]);
    if (p == NULL)
        abort();
    settle(co);
    size_t off = 1;
    for (int n = 0; off < size && n < FUZZ_MAX_FRAMES && alive(co, p); n++) {
        size_t take = fuzz_next_frame(data, size, off);
        mf_conn_feed(p->conn, data + off, take);
        off += take;
        settle(co);
    }
    finish_tick(co, mf_clock_now(), 1);
    lease_expire(co);
    settle(co);
    mf_coord_destroy(co);
    mf_path_remove_tree(dir);
    return 0;
}
