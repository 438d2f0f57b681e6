/* Writes the binary seed corpora into CORPUS/<target>/: for fuzz_frame a
 * few real frames (length prefix and Envelope), one file each, and one
 * file holding two frames back to back; for fuzz_exr and fuzz_teximage
 * small images of every format; for the daemon harnesses conversations
 * (seeds_daemons.c). The JSON and pbrt seeds are text, kept by hand. */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "image/exr.h"
#include "image/png.h"
#include "net/delta_codec.h"
#include "net/frame.h"

void write_daemon_seeds(const char *dir);

static void write_bytes(const char *dir, const char *target, const char *name, const void *b,
                        size_t n)
{
    char path[1024];
    snprintf(path, sizeof(path), "%s/%s/%s", dir, target, name);
    FILE *f = fopen(path, "wb");
    if (f == NULL || fwrite(b, 1, n, f) != n || fclose(f) != 0) {
        perror(path);
        exit(1);
    }
}

static void copy_file(const char *from, const char *dir, const char *target, const char *name)
{
    static unsigned char buf[1 << 16];
    FILE *f = fopen(from, "rb");
    if (f == NULL) {
        perror(from);
        exit(1);
    }
    size_t n = fread(buf, 1, sizeof(buf), f);
    fclose(f);
    write_bytes(dir, target, name, buf, n);
}

static void write_frames(const char *dir, const char *name, const mf_envelope_t *const *envs,
                         int count)
{
    char path[1024];
    snprintf(path, sizeof(path), "%s/fuzz_frame/%s", dir, name);
    FILE *f = fopen(path, "wb");
    if (f == NULL) {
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
    fclose(f);
}

/* fuzz_delta: tiled film deltas of a 100 x 70 film, one payload each
 * (no length prefix), in all three codecs and two tile sizes. */
static void write_tiled_delta(const char *dir, const char *name, int tile, int codec)
{
    static float rgb[100 * 70 * 3];
    for (size_t i = 0; i < sizeof(rgb) / sizeof(rgb[0]); i += 37)
        rgb[i] = (float)i * 0.25f;
    struct mf_delta_encoding e;
    if (mf_delta_codec_encode(&e, rgb, 100, 70, tile, codec) < 0)
        exit(1);
    Metrofarm__V1__FilmTile tiles[64], *ptrs[64];
    Metrofarm__V1__FilmDelta d = METROFARM__V1__FILM_DELTA__INIT;
    d.lease = d.epoch = d.sequence = 1;
    d.mutations = 100;
    d.tile_size = (uint32_t)tile;
    d.tile_codec = (uint32_t)codec;
    d.parts = 1;
    for (size_t i = 0; i < e.count && i < 64; i++) {
        metrofarm__v1__film_tile__init(&tiles[i]);
        tiles[i].index = e.tiles[i].index;
        tiles[i].data.data = (uint8_t *)e.tiles[i].data;
        tiles[i].data.len = e.tiles[i].len;
        ptrs[i] = &tiles[i];
        d.n_tiles = i + 1;
    }
    d.tiles = ptrs;
    mf_envelope_t env = METROFARM__V1__ENVELOPE__INIT;
    env.body_case = METROFARM__V1__ENVELOPE__BODY_FILM_DELTA;
    env.film_delta = &d;
    uint8_t *buf;
    size_t len;
    if (mf_frame_pack(&env, MF_FRAME_DEFAULT_LIMIT, &buf, &len) < 0)
        exit(1);
    write_bytes(dir, "fuzz_delta", name, buf + 4, len - 4);
    free(buf);
    mf_delta_codec_encoding_close(&e);
}

static void write_images(const char *dir)
{
    /* 2x2 RGB TGA, bottom row first. */
    static const unsigned char tga_raw[18 + 12] = {0,  0,  2,  0,  0,   0, 0,   0, 0,  0,
                                                   0,  0,  2,  0,  2,   0, 24,  0, 30, 20,
                                                   10, 60, 50, 40, 255, 0, 128, 3, 2,  1};
    /* 3x2 RGBA TGA, top row first, RLE: a run of 4 and a raw packet of 2. */
    static const unsigned char tga_rle[18 + 14] = {
        0,  0,    10,   0,  0,  0,   0,   0, 0,   0,   0,   0,   3, 0, 2, 0,
        32, 0x28, 0x83, 32, 64, 128, 128, 1, 255, 255, 255, 255, 0, 0, 0, 0};
    static const char pfm_header[] = "PF\n2 2\n-1.0\n";
    unsigned char pfm[sizeof(pfm_header) - 1 + 12 * 4];
    memcpy(pfm, pfm_header, sizeof(pfm_header) - 1);
    for (int i = 0; i < 12; i++) {
        float v = (float)i * 0.5f;
        memcpy(pfm + sizeof(pfm_header) - 1 + 4 * i, &v, 4); /* little-endian hosts */
    }
    write_bytes(dir, "fuzz_teximage", "raw.tga", tga_raw, sizeof(tga_raw));
    write_bytes(dir, "fuzz_teximage", "rle.tga", tga_rle, sizeof(tga_rle));
    write_bytes(dir, "fuzz_teximage", "rgb.pfm", pfm, sizeof(pfm));
    float rgb[4 * 3 * 3], err[4 * 3 * 3];
    for (int i = 0; i < 36; i++) {
        rgb[i] = (float)i / 35.0f;
        err[i] = 0.01f * (float)i;
    }
    char tmp[256];
    snprintf(tmp, sizeof(tmp), "%s/seed.tmp.png", dir);
    if (mf_png_write_preview(tmp, 4, 3, rgb, 0.0f) < 0)
        exit(1);
    copy_file(tmp, dir, "fuzz_teximage", "rgb.png");
    remove(tmp);
    snprintf(tmp, sizeof(tmp), "%s/seed.tmp.exr", dir);
    struct mf_exr_layer layers[2] = {{"", rgb}, {"stderr", err}};
    if (mf_exr_write(tmp, 4, 3, layers, 2) < 0)
        exit(1);
    copy_file(tmp, dir, "fuzz_teximage", "rgb.exr");
    copy_file(tmp, dir, "fuzz_exr", "rgb_stderr.exr");
    remove(tmp);
}

int main(int argc, char **argv)
{
    if (argc != 2) {
        fprintf(stderr, "usage: %s CORPUS\n", argv[0]);
        return 2;
    }
    write_images(argv[1]);
    Metrofarm__V1__Hello hello = METROFARM__V1__HELLO__INIT;
    hello.role = METROFARM__V1__ROLE__ROLE_WORKER;
    hello.major = MF_PROTO_MAJOR;
    hello.build = "metrofarm 0.1.0";
    hello.cores = 2;
    hello.name = "w1";
    mf_envelope_t e_hello = METROFARM__V1__ENVELOPE__INIT;
    e_hello.body_case = METROFARM__V1__ENVELOPE__BODY_HELLO;
    e_hello.hello = &hello;

    uint64_t leases[2] = {3, 4}, epochs[2] = {1, 2};
    Metrofarm__V1__Heartbeat hb = METROFARM__V1__HEARTBEAT__INIT;
    hb.n_leases = hb.n_epochs = 2;
    hb.leases = leases;
    hb.epochs = epochs;
    mf_envelope_t e_hb = METROFARM__V1__ENVELOPE__INIT;
    e_hb.body_case = METROFARM__V1__ENVELOPE__BODY_HEARTBEAT;
    e_hb.heartbeat = &hb;

    uint8_t sha[32] = {1, 2, 3};
    Metrofarm__V1__FileRef file = METROFARM__V1__FILE_REF__INIT;
    file.path = "scene.json";
    file.sha256.data = sha;
    file.sha256.len = sizeof(sha);
    file.size = 123;
    Metrofarm__V1__FileRef *files[1] = {&file};
    Metrofarm__V1__JobOptions opt = METROFARM__V1__JOB_OPTIONS__INIT;
    opt.algo = "mmlt";
    opt.time_budget = 10.0;
    opt.chains = 64;
    opt.kernel = "gaussian";
    Metrofarm__V1__Submit submit = METROFARM__V1__SUBMIT__INIT;
    submit.request = 7;
    submit.name = "box";
    submit.scene = "scene.json";
    submit.n_files = 1;
    submit.files = files;
    submit.options = &opt;
    mf_envelope_t e_submit = METROFARM__V1__ENVELOPE__INIT;
    e_submit.body_case = METROFARM__V1__ENVELOPE__BODY_SUBMIT;
    e_submit.submit = &submit;

    float rgb[4 * 3] = {0.5f, 1.0f, 2.0f};
    Metrofarm__V1__FilmDelta delta = METROFARM__V1__FILM_DELTA__INIT;
    delta.lease = 3;
    delta.epoch = 1;
    delta.sequence = 1;
    delta.mutations = 1000;
    delta.rgb.data = (uint8_t *)rgb;
    delta.rgb.len = sizeof(rgb);
    delta.last = 1;
    mf_envelope_t e_delta = METROFARM__V1__ENVELOPE__INIT;
    e_delta.body_case = METROFARM__V1__ENVELOPE__BODY_FILM_DELTA;
    e_delta.film_delta = &delta;

    Metrofarm__V1__ChainSeed seed = METROFARM__V1__CHAIN_SEED__INIT;
    seed.id = 1;
    seed.depth = 3;
    seed.weight = 0.25f;
    Metrofarm__V1__ChainSeed *seeds[1] = {&seed};
    Metrofarm__V1__RenderSetup setup = METROFARM__V1__RENDER_SETUP__INIT;
    setup.job = "j1";
    setup.scene = "scene.json";
    setup.n_files = 1;
    setup.files = files;
    setup.width = 4;
    setup.height = 1;
    Metrofarm__V1__Lease lease = METROFARM__V1__LEASE__INIT;
    lease.lease = 3;
    lease.setup = &setup;
    lease.n_chains = 1;
    lease.chains = seeds;
    mf_envelope_t e_lease = METROFARM__V1__ENVELOPE__INIT;
    e_lease.body_case = METROFARM__V1__ENVELOPE__BODY_LEASE;
    e_lease.lease = &lease;

    const mf_envelope_t *one[1];
    one[0] = &e_hello;
    write_frames(argv[1], "hello", one, 1);
    one[0] = &e_hb;
    write_frames(argv[1], "heartbeat", one, 1);
    one[0] = &e_submit;
    write_frames(argv[1], "submit", one, 1);
    one[0] = &e_delta;
    write_frames(argv[1], "film_delta", one, 1);
    one[0] = &e_lease;
    write_frames(argv[1], "lease", one, 1);
    const mf_envelope_t *two[2] = {&e_hello, &e_hb};
    write_frames(argv[1], "hello_heartbeat", two, 2);
    write_tiled_delta(argv[1], "tiled_shuffle_64", 64, MF_DELTA_CODEC_SHUFFLE_ZSTD);
    write_tiled_delta(argv[1], "tiled_zstd_16", 16, MF_DELTA_CODEC_ZSTD);
    write_tiled_delta(argv[1], "tiled_raw_16", 16, MF_DELTA_CODEC_RAW);
    write_daemon_seeds(argv[1]);
    return 0;
}
