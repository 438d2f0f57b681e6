/* The cost of TLS on the delta stream: one mf_conn sends dense FilmDelta
 * frames to another on 127.0.0.1, in plaintext and in TLS 1.3 (the
 * daemons' own contexts, keyed by a token), paced on c->queued as the
 * worker and the file sender are. Both ends run on one loop thread, so the
 * CPU time is the sender's and the receiver's together: framing, TCP on
 * loopback and, with TLS, encryption and decryption.
 *
 *   bench_tls [--mib N] [--delta-kib K] [--runs R]
 *
 * Prints one line per run and mode, then the median and range per mode. */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/resource.h>
#include <time.h>

#include "net/conn.h"
#include "net/tls.h"

struct bench {
    uv_loop_t loop;
    uv_tcp_t server;
    struct mf_tls_ctx *sctx, *cctx;
    struct mf_conn *sender, *receiver;
    uint8_t *rgb;
    size_t delta_bytes;
    uint64_t to_send, sent, received, sequence;
    int connected;
};

static double now_s(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
}

static double cpu_s(void)
{
    struct rusage u;
    getrusage(RUSAGE_SELF, &u);
    return (double)u.ru_utime.tv_sec + 1e-6 * (double)u.ru_utime.tv_usec +
           (double)u.ru_stime.tv_sec + 1e-6 * (double)u.ru_stime.tv_usec;
}

/* Sends deltas while fewer than two wait to be written. */
static void pump(struct bench *b)
{
    while (b->sent < b->to_send && b->sender->queued < 2 * b->delta_bytes && !b->sender->closing) {
        Metrofarm__V1__FilmDelta d = METROFARM__V1__FILM_DELTA__INIT;
        d.lease = 1;
        d.sequence = ++b->sequence;
        d.mutations = 1000;
        d.rgb.data = b->rgb;
        d.rgb.len = b->delta_bytes;
        mf_envelope_t env = METROFARM__V1__ENVELOPE__INIT;
        env.body_case = METROFARM__V1__ENVELOPE__BODY_FILM_DELTA;
        env.film_delta = &d;
        if (mf_conn_send(b->sender, &env) < 0) {
            fprintf(stderr, "bench_tls: send failed\n");
            exit(1);
        }
        b->sent += b->delta_bytes;
    }
}

static int on_frame(struct mf_conn *c, mf_envelope_t *env)
{
    struct bench *b = c->user;
    if (c == b->receiver && env->body_case == METROFARM__V1__ENVELOPE__BODY_FILM_DELTA) {
        b->received += env->film_delta->rgb.len;
        if (b->received >= b->to_send) {
            mf_conn_close(b->sender, 0, "done");
            mf_conn_close(b->receiver, 0, "done");
        }
    }
    mf_frame_free(env);
    return 0;
}

static void on_close(struct mf_conn *c, int status, const char *reason)
{
    struct bench *b = c->user;
    if (status < 0)
        fprintf(stderr, "bench_tls: connection closed: %s\n", reason);
    if (c == b->receiver)
        b->receiver = NULL;
    if (!uv_is_closing((uv_handle_t *)&b->server))
        uv_close((uv_handle_t *)&b->server, NULL);
}

static void on_connect(struct mf_conn *c, int status)
{
    struct bench *b = c->user;
    if (status < 0) {
        fprintf(stderr, "bench_tls: connect failed\n");
        exit(1);
    }
    b->connected = 1;
    pump(b);
}

static void on_written(struct mf_conn *c)
{
    struct bench *b = c->user;
    if (c == b->sender)
        pump(b);
}

static const struct mf_conn_ops ops = {on_frame, on_close, on_connect, on_written};

static void on_connection(uv_stream_t *s, int status)
{
    struct bench *b = s->data;
    if (status < 0 || b->receiver)
        return;
    b->receiver = mf_conn_new(&b->loop, &ops, b, 0);
    mf_conn_use_tls(b->receiver, b->sctx);
    if (uv_accept(s, (uv_stream_t *)&b->receiver->tcp) == 0)
        mf_conn_start(b->receiver);
}

/* One transfer; writes its wall and CPU seconds. */
static void run(int tls, uint64_t bytes, size_t delta_bytes, double *wall, double *cpu)
{
    struct bench b;
    memset(&b, 0, sizeof(b));
    char why[200];
    uv_loop_init(&b.loop);
    if (mf_tls_ctx_create_server(&b.sctx, "bench-token", NULL, why, sizeof(why)) < 0 ||
        (tls && mf_tls_ctx_create_client(&b.cctx, "bench-token", "worker", why, sizeof(why)) < 0)) {
        fprintf(stderr, "bench_tls: %s\n", why);
        exit(1);
    }
    b.delta_bytes = delta_bytes;
    b.to_send = bytes / delta_bytes * delta_bytes;
    b.rgb = malloc(delta_bytes);
    for (size_t i = 0; i < delta_bytes; i++)
        b.rgb[i] = (uint8_t)(i * 2654435761u >> 13);
    uv_tcp_init(&b.loop, &b.server);
    b.server.data = &b;
    struct sockaddr_in a;
    uv_ip4_addr("127.0.0.1", 0, &a);
    uv_tcp_bind(&b.server, (struct sockaddr *)&a, 0);
    uv_listen((uv_stream_t *)&b.server, 4, on_connection);
    int len = sizeof(a);
    uv_tcp_getsockname(&b.server, (struct sockaddr *)&a, &len);
    b.sender = mf_conn_new(&b.loop, &ops, &b, 0);
    mf_conn_use_tls(b.sender, b.cctx);
    double t0 = now_s(), c0 = cpu_s();
    mf_conn_connect(b.sender, (struct sockaddr *)&a);
    uv_run(&b.loop, UV_RUN_DEFAULT);
    *wall = now_s() - t0;
    *cpu = cpu_s() - c0;
    if (b.received < b.to_send) {
        fprintf(stderr, "bench_tls: only %llu of %llu bytes arrived\n",
                (unsigned long long)b.received, (unsigned long long)b.to_send);
        exit(1);
    }
    uv_loop_close(&b.loop);
    mf_tls_ctx_destroy(b.sctx);
    mf_tls_ctx_destroy(b.cctx);
    free(b.rgb);
}

static int cmp_double(const void *x, const void *y)
{
    double a = *(const double *)x, b = *(const double *)y;
    return (a > b) - (a < b);
}

int main(int argc, char **argv)
{
    double mib = 1024, delta_kib = 768;
    int runs = 3;
    for (int i = 1; i + 1 < argc; i += 2) {
        if (strcmp(argv[i], "--mib") == 0)
            mib = atof(argv[i + 1]);
        else if (strcmp(argv[i], "--delta-kib") == 0)
            delta_kib = atof(argv[i + 1]);
        else if (strcmp(argv[i], "--runs") == 0)
            runs = atoi(argv[i + 1]);
    }
    if (!(mib >= 1 && delta_kib >= 1 && delta_kib <= 60 * 1024 && runs >= 1 && runs <= 99)) {
        fprintf(stderr, "usage: bench_tls [--mib N] [--delta-kib K (<= 61440)] [--runs R]\n");
        return 2;
    }
    uint64_t bytes = (uint64_t)(mib * 1048576.0);
    size_t delta = (size_t)(delta_kib * 1024.0);
    double rate[2][99], cpu_per[2][99];
    for (int r = 0; r < runs; r++)
        for (int tls = 0; tls < 2; tls++) {
            double wall, cpu;
            run(tls, bytes, delta, &wall, &cpu);
            rate[tls][r] = (double)bytes / 1048576.0 / wall;
            cpu_per[tls][r] = cpu / ((double)bytes / 1073741824.0);
            printf("run %d %-9s %7.1f MiB/s  %6.3f CPU s per GiB (wall %.2f s)\n", r + 1,
                   tls ? "tls" : "plaintext", rate[tls][r], cpu_per[tls][r], wall);
        }
    for (int tls = 0; tls < 2; tls++) {
        qsort(rate[tls], (size_t)runs, sizeof(double), cmp_double);
        qsort(cpu_per[tls], (size_t)runs, sizeof(double), cmp_double);
        printf("%-9s median %7.1f MiB/s [%.1f, %.1f]  %6.3f CPU s/GiB [%.3f, %.3f]\n",
               tls ? "tls" : "plaintext", rate[tls][runs / 2], rate[tls][0], rate[tls][runs - 1],
               cpu_per[tls][runs / 2], cpu_per[tls][0], cpu_per[tls][runs - 1]);
    }
    return 0;
}
