/* TLS keyed by the tokens (common/net/tls.c): the engine in memory (a
 * handshake, a wrong key, a flipped byte, a replayed record, a replayed
 * handshake) and mf_conn over TLS on 127.0.0.1 (frames both ways, the
 * write accounting, plaintext from loopback, a wrong token). */
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#include <cmocka.h>

#include "base/error.h"
#include "net/conn.h"
#include "net/tls.h"

struct sink {
    uint8_t data[65536];
    size_t len;
};

static int on_plain(void *user, const uint8_t *data, size_t len)
{
    struct sink *s = user;
    assert_true(s->len + len <= sizeof(s->data));
    memcpy(s->data + s->len, data, len);
    s->len += len;
    return 0;
}

/* Moves what from has to send into to; appends it to record when given. */
static int pass(struct mf_tls *from, struct mf_tls *to, struct sink *got, struct sink *record,
                char *why, size_t why_len)
{
    uint8_t *buf;
    size_t len;
    assert_int_equal(mf_tls_take_out(from, &buf, &len), 0);
    if (record && len) {
        assert_true(record->len + len <= sizeof(record->data));
        memcpy(record->data + record->len, buf, len);
        record->len += len;
    }
    int rc = len ? mf_tls_feed(to, buf, len, on_plain, got, why, why_len) : 0;
    free(buf);
    return rc;
}

/* Runs the handshake between a client and a server session; what the
 * server reads meanwhile goes to at_server when given. Returns 0 once both
 * are established, or the first failure (why says which). */
static int handshake_into(struct mf_tls *cl, struct mf_tls *sv, struct sink *record,
                          struct sink *at_server, char *why, size_t why_len)
{
    struct sink junk = {0};
    for (int round = 0; round < 8; round++) {
        int rc = pass(cl, sv, at_server ? at_server : &junk, record, why, why_len);
        if (rc < 0)
            return rc;
        if ((rc = pass(sv, cl, &junk, NULL, why, why_len)) < 0)
            return rc;
        if (mf_tls_established(cl) && mf_tls_established(sv))
            return 0;
    }
    return 1;
}

static int handshake(struct mf_tls *cl, struct mf_tls *sv, struct sink *record, char *why,
                     size_t why_len)
{
    return handshake_into(cl, sv, record, NULL, why, why_len);
}

struct pair {
    struct mf_tls_ctx *sctx, *cctx;
    struct mf_tls *sv, *cl;
};

static void pair_open(struct pair *p, const char *server_token, const char *client_token,
                      const char *role)
{
    char why[200];
    assert_int_equal(
        mf_tls_ctx_create_server(&p->sctx, server_token, "worker-secret", why, sizeof(why)), 0);
    assert_int_equal(mf_tls_ctx_create_client(&p->cctx, client_token, role, why, sizeof(why)), 0);
    assert_int_equal(mf_tls_create(&p->sv, p->sctx), 0);
    assert_int_equal(mf_tls_create(&p->cl, p->cctx), 0);
}

static void pair_close(struct pair *p)
{
    mf_tls_destroy(p->sv);
    mf_tls_destroy(p->cl);
    mf_tls_ctx_destroy(p->sctx);
    mf_tls_ctx_destroy(p->cctx);
}

static void test_tls_psk_depends_on_token_and_role(void **state)
{
    (void)state;
    uint8_t a[MF_TLS_PSK_BYTES], b[MF_TLS_PSK_BYTES], c[MF_TLS_PSK_BYTES];
    assert_int_equal(mf_tls_derive_psk("secret", "client", a), 0);
    assert_int_equal(mf_tls_derive_psk("secret", "worker", b), 0);
    assert_int_equal(mf_tls_derive_psk("secreT", "client", c), 0);
    assert_memory_not_equal(a, b, sizeof(a));
    assert_memory_not_equal(a, c, sizeof(a));
    assert_int_equal(mf_tls_derive_psk("", "client", a), MF_EINVAL);
}

static void test_tls_carries_bytes_both_ways(void **state)
{
    (void)state;
    struct pair p;
    pair_open(&p, "client-secret", "client-secret", "client");
    /* Written before the handshake: held, then sent when it is done. */
    assert_int_equal(mf_tls_write(p.cl, (const uint8_t *)"early", 5), 0);
    char why[200] = "";
    struct sink got = {0};
    assert_int_equal(handshake_into(p.cl, p.sv, NULL, &got, why, sizeof(why)), 0);
    assert_string_equal(mf_tls_identity(p.sv), "client");
    assert_int_equal(got.len, 5);
    assert_memory_equal(got.data, "early", 5);
    static uint8_t big[40000];
    for (size_t i = 0; i < sizeof(big); i++)
        big[i] = (uint8_t)(i * 7);
    assert_int_equal(mf_tls_write(p.sv, big, sizeof(big)), 0);
    got.len = 0;
    assert_int_equal(pass(p.sv, p.cl, &got, NULL, why, sizeof(why)), 0);
    assert_int_equal(got.len, sizeof(big));
    assert_memory_equal(got.data, big, sizeof(big));
    pair_close(&p);
}

static void test_tls_wrong_token_fails_the_handshake(void **state)
{
    (void)state;
    struct pair p;
    pair_open(&p, "client-secret", "guessed", "client");
    char why[200] = "";
    assert_int_equal(handshake(p.cl, p.sv, NULL, why, sizeof(why)), MF_ETLS);
    assert_non_null(strstr(why, "TLS handshake"));
    assert_false(mf_tls_established(p.sv));
    pair_close(&p);
    /* The worker's key does not open the client identity. */
    pair_open(&p, "client-secret", "worker-secret", "client");
    assert_int_equal(handshake(p.cl, p.sv, NULL, why, sizeof(why)), MF_ETLS);
    pair_close(&p);
    pair_open(&p, "client-secret", "worker-secret", "worker");
    assert_int_equal(handshake(p.cl, p.sv, NULL, why, sizeof(why)), 0);
    assert_string_equal(mf_tls_identity(p.sv), "worker");
    pair_close(&p);
}

/* One record of application data from the client, taken out whole. */
static void client_record(struct pair *p, const char *text, uint8_t **buf, size_t *len)
{
    assert_int_equal(mf_tls_write(p->cl, (const uint8_t *)text, strlen(text)), 0);
    assert_int_equal(mf_tls_take_out(p->cl, buf, len), 0);
    assert_true(*len > 5 + strlen(text));
    assert_int_equal((*buf)[0], 0x17); /* application data */
}

static void test_tls_a_flipped_byte_fails_the_session(void **state)
{
    (void)state;
    struct pair p;
    pair_open(&p, "client-secret", "client-secret", "client");
    char why[200] = "";
    assert_int_equal(handshake(p.cl, p.sv, NULL, why, sizeof(why)), 0);
    uint8_t *rec;
    size_t len;
    client_record(&p, "Lease{job=../../x}", &rec, &len);
    rec[len / 2] ^= 0x01;
    struct sink got = {0};
    assert_int_equal(mf_tls_feed(p.sv, rec, len, on_plain, &got, why, sizeof(why)), MF_ETLS);
    assert_int_equal(got.len, 0);
    assert_non_null(strstr(why, "TLS: "));
    free(rec);
    /* Dead: nothing more is read. */
    client_record(&p, "again", &rec, &len);
    assert_int_equal(mf_tls_feed(p.sv, rec, len, on_plain, &got, why, sizeof(why)), MF_ETLS);
    assert_int_equal(got.len, 0);
    free(rec);
    pair_close(&p);
}

static void test_tls_a_record_replayed_in_its_session_fails(void **state)
{
    (void)state;
    struct pair p;
    pair_open(&p, "client-secret", "client-secret", "client");
    char why[200] = "";
    assert_int_equal(handshake(p.cl, p.sv, NULL, why, sizeof(why)), 0);
    uint8_t *rec;
    size_t len;
    client_record(&p, "Cancel{job=a}", &rec, &len);
    struct sink got = {0};
    assert_int_equal(mf_tls_feed(p.sv, rec, len, on_plain, &got, why, sizeof(why)), 0);
    assert_int_equal(got.len, strlen("Cancel{job=a}"));
    assert_int_equal(mf_tls_feed(p.sv, rec, len, on_plain, &got, why, sizeof(why)), MF_ETLS);
    assert_int_equal(got.len, strlen("Cancel{job=a}"));
    assert_non_null(strstr(why, "TLS: "));
    free(rec);
    pair_close(&p);
}

static void test_tls_a_replayed_handshake_does_not_authenticate(void **state)
{
    (void)state;
    struct pair p;
    pair_open(&p, "client-secret", "client-secret", "client");
    char why[200] = "";
    struct sink record = {0};
    assert_int_equal(handshake(p.cl, p.sv, &record, why, sizeof(why)), 0);
    assert_int_equal(mf_tls_write(p.cl, (const uint8_t *)"Submit", 6), 0);
    struct sink got = {0};
    assert_int_equal(pass(p.cl, p.sv, &got, &record, why, sizeof(why)), 0);
    assert_int_equal(got.len, 6);
    /* Everything the client sent, to a fresh session of the server. */
    struct mf_tls *again;
    assert_int_equal(mf_tls_create(&again, p.sctx), 0);
    got.len = 0;
    int rc = mf_tls_feed(again, record.data, record.len, on_plain, &got, why, sizeof(why));
    assert_int_equal(rc, MF_ETLS);
    assert_false(mf_tls_established(again));
    assert_int_equal(got.len, 0);
    mf_tls_destroy(again);
    pair_close(&p);
}

static void test_tls_plaintext_is_not_tls(void **state)
{
    (void)state;
    struct pair p;
    pair_open(&p, "client-secret", "client-secret", "client");
    char why[200] = "";
    struct sink got = {0};
    const uint8_t frame[] = {0, 0, 0, 4, 1, 2, 3, 4};
    assert_int_equal(mf_tls_feed(p.sv, frame, sizeof(frame), on_plain, &got, why, sizeof(why)),
                     MF_ETLS);
    assert_int_equal(got.len, 0);
    pair_close(&p);
}

/* ---- mf_conn over TLS on 127.0.0.1 ------------------------------------ */

struct loop_test {
    uv_loop_t loop;
    uv_tcp_t server;
    struct mf_tls_ctx *sctx, *cctx;
    struct mf_conn *accepted, *client;
    int connected, written, frames_at_server, frames_at_client, closed;
    char first_reason[200];
};

static int on_frame(struct mf_conn *c, mf_envelope_t *env)
{
    struct loop_test *t = c->user;
    assert_int_equal(env->body_case, METROFARM__V1__ENVELOPE__BODY_ERROR);
    if (c == t->accepted) {
        t->frames_at_server++;
        assert_int_equal(mf_conn_send(c, env), 0); /* echo */
    } else {
        t->frames_at_client++;
        assert_string_equal(env->error->message, "ping");
        mf_conn_close(c, 0, "done");
    }
    mf_frame_free(env);
    return 0;
}

static void on_close(struct mf_conn *c, int status, const char *reason)
{
    struct loop_test *t = c->user;
    (void)status;
    if (t->closed == 0)
        snprintf(t->first_reason, sizeof(t->first_reason), "%s", reason);
    if (++t->closed == 2)
        uv_close((uv_handle_t *)&t->server, NULL);
    if (c == t->accepted)
        t->accepted = NULL; /* freed after this returns */
    else if (t->accepted && !t->accepted->closing)
        mf_conn_close(t->accepted, 0, "client gone");
}

static void send_ping(struct mf_conn *c)
{
    Metrofarm__V1__Error e = METROFARM__V1__ERROR__INIT;
    e.message = "ping";
    mf_envelope_t env = METROFARM__V1__ENVELOPE__INIT;
    env.body_case = METROFARM__V1__ENVELOPE__BODY_ERROR;
    env.error = &e;
    assert_int_equal(mf_conn_send(c, &env), 0);
}

static void on_connect(struct mf_conn *c, int status)
{
    struct loop_test *t = c->user;
    assert_int_equal(status, 0);
    t->connected = 1;
    if (c->tls_ctx)
        assert_non_null(c->tls); /* on_connect came after the TLS handshake */
    send_ping(c);
}

/* Only for frames: a sender pacing itself on this must not be told of
 * the TLS handshake's writes, or it sends before the session can carry
 * anything. */
static void on_written(struct mf_conn *c)
{
    struct loop_test *t = c->user;
    if (c->tls)
        assert_true(mf_tls_established(c->tls));
    t->written++;
}

static const struct mf_conn_ops ops = {on_frame, on_close, on_connect, on_written};

static void on_connection(uv_stream_t *s, int status)
{
    struct loop_test *t = s->data;
    assert_int_equal(status, 0);
    t->accepted = mf_conn_new(&t->loop, &ops, t, 0);
    assert_non_null(t->accepted);
    mf_conn_use_tls(t->accepted, t->sctx);
    assert_int_equal(uv_accept(s, (uv_stream_t *)&t->accepted->tcp), 0);
    mf_conn_start(t->accepted);
}

static void on_deadline(uv_timer_t *timer)
{
    fail_msg("the loop did not finish in 10 s");
    (void)timer;
}

/* client_token NULL: plaintext. */
static void run_conn(const char *client_token, struct loop_test *t)
{
    char why[200];
    memset(t, 0, sizeof(*t));
    assert_int_equal(uv_loop_init(&t->loop), 0);
    assert_int_equal(mf_tls_ctx_create_server(&t->sctx, "client-secret", NULL, why, sizeof(why)),
                     0);
    if (client_token)
        assert_int_equal(
            mf_tls_ctx_create_client(&t->cctx, client_token, "client", why, sizeof(why)), 0);
    uv_tcp_init(&t->loop, &t->server);
    t->server.data = t;
    struct sockaddr_in a;
    uv_ip4_addr("127.0.0.1", 0, &a);
    assert_int_equal(uv_tcp_bind(&t->server, (struct sockaddr *)&a, 0), 0);
    assert_int_equal(uv_listen((uv_stream_t *)&t->server, 4, on_connection), 0);
    int len = sizeof(a);
    uv_tcp_getsockname(&t->server, (struct sockaddr *)&a, &len);
    t->client = mf_conn_new(&t->loop, &ops, t, 0);
    mf_conn_use_tls(t->client, t->cctx);
    assert_int_equal(mf_conn_connect(t->client, (struct sockaddr *)&a), 0);
    uv_timer_t deadline;
    uv_timer_init(&t->loop, &deadline);
    uv_timer_start(&deadline, on_deadline, 10000, 0);
    uv_unref((uv_handle_t *)&deadline);
    uv_run(&t->loop, UV_RUN_DEFAULT);
    uv_close((uv_handle_t *)&deadline, NULL);
    uv_run(&t->loop, UV_RUN_DEFAULT);
    assert_int_equal(uv_loop_close(&t->loop), 0);
    mf_tls_ctx_destroy(t->sctx);
    mf_tls_ctx_destroy(t->cctx);
}

static void test_conn_frames_travel_in_tls(void **state)
{
    (void)state;
    struct loop_test t;
    run_conn("client-secret", &t);
    assert_int_equal(t.connected, 1);
    assert_int_equal(t.frames_at_server, 1);
    assert_int_equal(t.frames_at_client, 1);
    assert_true(t.written >= 2); /* on_written for each side's frame */
    assert_int_equal(t.closed, 2);
}

static void test_conn_takes_plaintext_from_loopback(void **state)
{
    (void)state;
    struct loop_test t;
    run_conn(NULL, &t);
    assert_int_equal(t.frames_at_server, 1);
    assert_int_equal(t.frames_at_client, 1);
}

static void test_conn_a_wrong_token_closes_both_ends(void **state)
{
    (void)state;
    struct loop_test t;
    run_conn("guessed", &t);
    assert_int_equal(t.connected, 0); /* on_connect never said 0 */
    assert_int_equal(t.frames_at_server, 0);
    assert_int_equal(t.closed, 2);
    assert_non_null(strstr(t.first_reason, "TLS handshake"));
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_tls_psk_depends_on_token_and_role),
        cmocka_unit_test(test_tls_carries_bytes_both_ways),
        cmocka_unit_test(test_tls_wrong_token_fails_the_handshake),
        cmocka_unit_test(test_tls_a_flipped_byte_fails_the_session),
        cmocka_unit_test(test_tls_a_record_replayed_in_its_session_fails),
        cmocka_unit_test(test_tls_a_replayed_handshake_does_not_authenticate),
        cmocka_unit_test(test_tls_plaintext_is_not_tls),
        cmocka_unit_test(test_conn_frames_travel_in_tls),
        cmocka_unit_test(test_conn_takes_plaintext_from_loopback),
        cmocka_unit_test(test_conn_a_wrong_token_closes_both_ends),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
