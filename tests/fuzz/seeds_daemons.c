/* Seeds of the daemon harnesses (fuzz_coord_dispatch, fuzz_worker_frames):
 * each file is the harness's mode byte, then frames as on the wire, a
 * conversation a real peer could have (and a few it must refuse). The
 * lease ids, epochs and request numbers are the ones the fixture job and a
 * fresh worker give out first. */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "harness.h"
#include "net/auth.h"
#include "net/delta_codec.h"
#include "net/frame.h"

#define E(name) METROFARM__V1__ENVELOPE__BODY_##name

void write_daemon_seeds(const char *dir);

static void stream(const char *dir, const char *target, const char *name, uint8_t mode,
                   const mf_envelope_t *const *envs, int count)
{
    char path[1024];
    snprintf(path, sizeof(path), "%s/%s/%s", dir, target, name);
    FILE *f = fopen(path, "wb");
    if (f == NULL || fwrite(&mode, 1, 1, f) != 1) {
        perror(path);
        exit(1);
    }
    for (int i = 0; i < count; i++) {
        uint8_t *buf;
        size_t len;
        if (mf_frame_pack(envs[i], MF_FRAME_DEFAULT_LIMIT, &buf, &len) < 0)
            exit(1);
        fwrite(buf, 1, len, f);
        free(buf);
    }
    if (fclose(f) != 0)
        exit(1);
}

static const char scene[] = FUZZ_SCENE_JSON;
static uint8_t scene_sha[MF_SHA256_BYTES];

/* The fixture scene as one chunk, or as two (split at half). */
static void scene_chunk(Metrofarm__V1__BlobChunk *b, mf_envelope_t *env, int half, uint64_t req)
{
    size_t n = sizeof(scene) - 1, cut = n / 2;
    metrofarm__v1__blob_chunk__init(b);
    b->sha256.data = scene_sha;
    b->sha256.len = sizeof(scene_sha);
    b->size = n;
    b->offset = half == 2 ? cut : 0;
    b->data.data = (uint8_t *)scene + b->offset;
    b->data.len = half == 0 ? n : half == 1 ? cut : n - cut;
    b->request = req;
    metrofarm__v1__envelope__init(env);
    env->body_case = E(BLOB);
    env->blob = b;
}

/* A chain's handed-back state (1.4): two coordinates a stream. */
static float state_value[2] = {0.25f, 0.75f};
static uint64_t state_modified[2] = {0, 3};
static Metrofarm__V1__PssStream state_streams[3], *state_stream_ptrs[3];

static void chain_state(Metrofarm__V1__ChainState *m, uint64_t id)
{
    metrofarm__v1__chain_state__init(m);
    for (int i = 0; i < 3; i++) {
        metrofarm__v1__pss_stream__init(&state_streams[i]);
        state_streams[i].n_value = state_streams[i].n_modified = 2;
        state_streams[i].value = state_value;
        state_streams[i].modified = state_modified;
        state_stream_ptrs[i] = &state_streams[i];
    }
    m->id = id;
    m->rng_state = 12345;
    m->rng_inc = 7;
    m->iteration = 4;
    m->last_large = 2;
    m->mutations = 40;
    m->target = 0.5f;
    m->n_streams = 3;
    m->streams = state_stream_ptrs;
}

static void coordinator_seeds(const char *dir)
{
    const char *t = "fuzz_coord_dispatch";
    static float rgb[4 * 4 * 3];
    for (int i = 0; i < 48; i++)
        rgb[i] = 0.01f * (float)(i % 7);

    Metrofarm__V1__Hello hello = METROFARM__V1__HELLO__INIT;
    hello.role = METROFARM__V1__ROLE__ROLE_CLIENT;
    hello.major = MF_PROTO_MAJOR;
    hello.minor = MF_PROTO_MINOR;
    hello.build = "metrofarm";
    hello.cores = 2;
    hello.name = "c";
    uint8_t nonce[MF_NONCE_BYTES] = {7};
    hello.nonce.data = nonce;
    hello.nonce.len = sizeof(nonce);
    mf_envelope_t e_hello = METROFARM__V1__ENVELOPE__INIT;
    e_hello.body_case = E(HELLO);
    e_hello.hello = &hello;
    uint8_t mac[MF_MAC_BYTES] = {1};
    Metrofarm__V1__Auth auth = METROFARM__V1__AUTH__INIT;
    auth.mac.data = mac;
    auth.mac.len = sizeof(mac);
    mf_envelope_t e_auth = METROFARM__V1__ENVELOPE__INIT;
    e_auth.body_case = E(AUTH);
    e_auth.auth = &auth;
    Metrofarm__V1__JobQuery jq = METROFARM__V1__JOB_QUERY__INIT;
    jq.request = 3;
    mf_envelope_t e_query = METROFARM__V1__ENVELOPE__INIT;
    e_query.body_case = E(JOB_QUERY);
    e_query.job_query = &jq;
    const mf_envelope_t *pre[] = {&e_hello, &e_auth, &e_query};
    stream(dir, t, "preauth-bad-auth", 0, pre, 3);
    const mf_envelope_t *early[] = {&e_query};
    stream(dir, t, "preauth-query", 0, early, 1);

    /* A client: upload, submit, ask about it. */
    Metrofarm__V1__BlobChunk b1, b2;
    mf_envelope_t e_b1, e_b2, e_whole;
    Metrofarm__V1__BlobChunk bw;
    scene_chunk(&b1, &e_b1, 1, 1);
    scene_chunk(&b2, &e_b2, 2, 1);
    scene_chunk(&bw, &e_whole, 0, 1);
    Metrofarm__V1__FileRef f = METROFARM__V1__FILE_REF__INIT, *files[1] = {&f};
    f.path = "scene.json";
    f.sha256.data = scene_sha;
    f.sha256.len = sizeof(scene_sha);
    f.size = sizeof(scene) - 1;
    Metrofarm__V1__JobOptions o = METROFARM__V1__JOB_OPTIONS__INIT;
    o.algo = "mmlt";
    o.mutations_per_pixel = 100;
    o.chains = 8;
    o.groups = 8;
    o.pool_size = 128;
    o.max_depth = 3;
    o.p_large = -1;
    Metrofarm__V1__Submit s = METROFARM__V1__SUBMIT__INIT;
    s.request = 2;
    s.name = "seed";
    s.scene = "scene.json";
    s.n_files = 1;
    s.files = files;
    s.options = &o;
    mf_envelope_t e_submit = METROFARM__V1__ENVELOPE__INIT;
    e_submit.body_case = E(SUBMIT);
    e_submit.submit = &s;
    Metrofarm__V1__Watch wa = METROFARM__V1__WATCH__INIT;
    wa.request = 4;
    mf_envelope_t e_watch = METROFARM__V1__ENVELOPE__INIT;
    e_watch.body_case = E(WATCH);
    e_watch.watch = &wa;
    Metrofarm__V1__WorkersQuery wq = METROFARM__V1__WORKERS_QUERY__INIT;
    wq.request = 5;
    mf_envelope_t e_workers = METROFARM__V1__ENVELOPE__INIT;
    e_workers.body_case = E(WORKERS_QUERY);
    e_workers.workers_query = &wq;
    Metrofarm__V1__Cancel ca = METROFARM__V1__CANCEL__INIT;
    ca.request = 6;
    ca.job = "0-000000";
    mf_envelope_t e_cancel = METROFARM__V1__ENVELOPE__INIT;
    e_cancel.body_case = E(CANCEL);
    e_cancel.cancel = &ca;
    Metrofarm__V1__Fetch fe = METROFARM__V1__FETCH__INIT;
    fe.request = 7;
    fe.job = "0-000000";
    fe.what = "exr";
    mf_envelope_t e_fetch = METROFARM__V1__ENVELOPE__INIT;
    e_fetch.body_case = E(FETCH);
    e_fetch.fetch = &fe;
    const mf_envelope_t *client[] = {&e_b1,    &e_b2,      &e_submit, &e_query,
                                     &e_watch, &e_workers, &e_cancel, &e_fetch};
    stream(dir, t, "client-submit", 1, client, 8);
    const mf_envelope_t *client_whole[] = {&e_whole, &e_submit, &e_watch, &e_query};
    stream(dir, t, "client-submit-beside-fixture", 5, client_whole, 4);
    const mf_envelope_t *unuploaded[] = {&e_submit, &e_b2, &e_query};
    stream(dir, t, "client-submit-not-uploaded", 1, unuploaded, 3);
    const mf_envelope_t *fixture_q[] = {&e_query, &e_watch, &e_watch, &e_workers, &e_fetch};
    stream(dir, t, "client-fixture-queries", 5, fixture_q, 5);

    /* A worker with the fixture's leases: heartbeats, deltas (dense and
     * tiled), a blob request, its last delta. */
    uint64_t ids[2] = {1, 2}, epochs[2] = {1, 1};
    Metrofarm__V1__Heartbeat hb = METROFARM__V1__HEARTBEAT__INIT;
    hb.n_leases = hb.n_epochs = 2;
    hb.leases = ids;
    hb.epochs = epochs;
    mf_envelope_t e_hb = METROFARM__V1__ENVELOPE__INIT;
    e_hb.body_case = E(HEARTBEAT);
    e_hb.heartbeat = &hb;
    Metrofarm__V1__FilmDelta dense = METROFARM__V1__FILM_DELTA__INIT;
    dense.lease = 1;
    dense.epoch = 1;
    dense.sequence = 1;
    dense.mutations = 800;
    dense.small_proposed = 700;
    dense.small_accepted = 300;
    dense.large_proposed = 100;
    dense.large_accepted = 20;
    dense.rgb.data = (uint8_t *)rgb;
    dense.rgb.len = sizeof(rgb);
    mf_envelope_t e_dense = METROFARM__V1__ENVELOPE__INIT;
    e_dense.body_case = E(FILM_DELTA);
    e_dense.film_delta = &dense;
    struct mf_delta_encoding enc;
    if (mf_delta_codec_encode(&enc, rgb, 4, 4, 16, MF_DELTA_CODEC_SHUFFLE_ZSTD) < 0)
        exit(1);
    Metrofarm__V1__FilmTile tile = METROFARM__V1__FILM_TILE__INIT, *tiles[1] = {&tile};
    tile.index = enc.tiles[0].index;
    tile.data.data = (uint8_t *)enc.tiles[0].data;
    tile.data.len = enc.tiles[0].len;
    Metrofarm__V1__FilmDelta tiled = dense;
    tiled.lease = 2;
    tiled.rgb.data = NULL;
    tiled.rgb.len = 0;
    tiled.tile_size = 16;
    tiled.tile_codec = MF_DELTA_CODEC_SHUFFLE_ZSTD;
    tiled.parts = 1;
    tiled.n_tiles = enc.count > 0 ? 1 : 0;
    tiled.tiles = tiles;
    mf_envelope_t e_tiled = METROFARM__V1__ENVELOPE__INIT;
    e_tiled.body_case = E(FILM_DELTA);
    e_tiled.film_delta = &tiled;
    Metrofarm__V1__FilmDelta last = dense;
    last.sequence = 2;
    last.last = 1;
    /* Handed back with its chains' states (1.4). */
    Metrofarm__V1__ChainState st0, st1, *states[2] = {&st0, &st1};
    chain_state(&st0, 0);
    chain_state(&st1, 2);
    last.n_chains = 2;
    last.chains = states;
    mf_envelope_t e_last = METROFARM__V1__ENVELOPE__INIT;
    e_last.body_case = E(FILM_DELTA);
    e_last.film_delta = &last;
    Metrofarm__V1__BlobRequest br = METROFARM__V1__BLOB_REQUEST__INIT;
    br.sha256 = f.sha256;
    br.request = 1;
    mf_envelope_t e_br = METROFARM__V1__ENVELOPE__INIT;
    e_br.body_case = E(BLOB_REQUEST);
    e_br.blob_request = &br;
    const mf_envelope_t *worker[] = {&e_br, &e_hb, &e_dense, &e_tiled, &e_dense, &e_hb, &e_last};
    stream(dir, t, "worker-fixture-deltas", 6, worker, 7);
    const mf_envelope_t *stray[] = {&e_hb, &e_dense, &e_submit};
    stream(dir, t, "worker-no-job-then-submit", 2, stray, 3);
    const mf_envelope_t *as_client[] = {&e_query, &e_dense};
    stream(dir, t, "client-sends-delta", 5, as_client, 2);
    mf_delta_codec_encoding_close(&enc);
}

static void worker_seeds(const char *dir)
{
    const char *t = "fuzz_worker_frames";
    uint8_t nonce[MF_NONCE_BYTES] = {9}, proof[MF_MAC_BYTES] = {3};
    Metrofarm__V1__Challenge ch = METROFARM__V1__CHALLENGE__INIT;
    ch.nonce.data = nonce;
    ch.nonce.len = sizeof(nonce);
    mf_envelope_t e_ch = METROFARM__V1__ENVELOPE__INIT;
    e_ch.body_case = E(CHALLENGE);
    e_ch.challenge = &ch;
    Metrofarm__V1__Welcome we = METROFARM__V1__WELCOME__INIT;
    we.build = "metrofarm";
    we.connection = 1;
    we.minor = MF_PROTO_MINOR;
    we.proof.data = proof;
    we.proof.len = sizeof(proof);
    mf_envelope_t e_we = METROFARM__V1__ENVELOPE__INIT;
    e_we.body_case = E(WELCOME);
    e_we.welcome = &we;
    const mf_envelope_t *hs[] = {&e_ch, &e_we};
    stream(dir, t, "handshake-bad-proof", 0, hs, 2);

    Metrofarm__V1__FileRef f = METROFARM__V1__FILE_REF__INIT, *files[1] = {&f};
    f.path = "scene.json";
    f.sha256.data = scene_sha;
    f.sha256.len = sizeof(scene_sha);
    f.size = sizeof(scene) - 1;
    Metrofarm__V1__ChainSeed cs = METROFARM__V1__CHAIN_SEED__INIT, *chains[1] = {&cs};
    cs.id = 1;
    cs.pool_index = 5;
    cs.weight = 0.01f;
    /* A chain that continues from a handed-back state (1.4). */
    Metrofarm__V1__ChainState handed;
    chain_state(&handed, 1);
    cs.state = &handed;
    cs.continue_rng = 1;
    Metrofarm__V1__RenderSetup rs = METROFARM__V1__RENDER_SETUP__INIT;
    rs.job = "j1";
    rs.scene = "scene.json";
    rs.n_files = 1;
    rs.files = files;
    rs.max_depth = 5;
    rs.rr_depth = 3;
    rs.width = 4;
    rs.height = 4;
    rs.seed = 1;
    rs.p_large = 0.3;
    rs.s_min = 1.0 / 1024;
    rs.s_max = 1.0 / 64;
    rs.sigma = 0.01;
    rs.skip_s0 = 1;
    Metrofarm__V1__Lease lease = METROFARM__V1__LEASE__INIT;
    lease.lease = 3;
    lease.epoch = 1;
    lease.setup = &rs;
    lease.n_chains = 1;
    lease.chains = chains;
    lease.segment = 100;
    lease.heartbeat_seconds = 1.5;
    mf_envelope_t e_lease = METROFARM__V1__ENVELOPE__INIT;
    e_lease.body_case = E(LEASE);
    e_lease.lease = &lease;
    Metrofarm__V1__FetchBegin fb = METROFARM__V1__FETCH_BEGIN__INIT;
    fb.request = 1;
    fb.sha256 = f.sha256;
    fb.size = f.size;
    mf_envelope_t e_fb = METROFARM__V1__ENVELOPE__INIT;
    e_fb.body_case = E(FETCH_BEGIN);
    e_fb.fetch_begin = &fb;
    Metrofarm__V1__BlobChunk b1, b2;
    mf_envelope_t e_b1, e_b2;
    scene_chunk(&b1, &e_b1, 1, 1);
    scene_chunk(&b2, &e_b2, 2, 1);
    Metrofarm__V1__LeaseEnd end = METROFARM__V1__LEASE_END__INIT;
    end.lease = 3;
    end.epoch = 1;
    end.reason = "job done";
    end.flush = 1;
    mf_envelope_t e_end = METROFARM__V1__ENVELOPE__INIT;
    e_end.body_case = E(LEASE_END);
    e_end.lease_end = &end;
    Metrofarm__V1__Error err = METROFARM__V1__ERROR__INIT;
    err.code = 1;
    err.message = "no such blob";
    err.request = 2;
    mf_envelope_t e_err = METROFARM__V1__ENVELOPE__INIT;
    e_err.body_case = E(ERROR);
    e_err.error = &err;
    Metrofarm__V1__Lease lease2 = lease;
    lease2.lease = 4;
    mf_envelope_t e_lease2 = e_lease;
    e_lease2.lease = &lease2;
    const mf_envelope_t *run[] = {&e_lease, &e_fb, &e_b1, &e_b2, &e_lease2, &e_end, &e_err};
    stream(dir, t, "lease-fetch-end", 1, run, 7);
    const mf_envelope_t *waiting[] = {&e_lease, &e_end, &e_fb, &e_b1};
    stream(dir, t, "lease-ended-while-fetching", 1, waiting, 4);
    Metrofarm__V1__RenderSetup bad = rs;
    bad.job = "../../x";
    Metrofarm__V1__Lease lease3 = lease;
    lease3.setup = &bad;
    mf_envelope_t e_bad = e_lease;
    e_bad.lease = &lease3;
    const mf_envelope_t *unsafe[] = {&e_bad, &e_ch};
    stream(dir, t, "unsafe-job-then-challenge", 1, unsafe, 2);
}

void write_daemon_seeds(const char *dir)
{
    mf_sha256(scene, sizeof(scene) - 1, scene_sha);
    coordinator_seeds(dir);
    worker_seeds(dir);
}
