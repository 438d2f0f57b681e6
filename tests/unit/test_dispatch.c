/* The coordinator's dispatch table (coordinator/dispatch.c) without
 * sockets: peers on detached connections (server_peer_detached) are fed
 * one frame each. A frame from a role or in a state its row does not
 * allow fails the connection with one message naming the role, the state
 * and the frame; a frame its row allows is handled and the connection
 * stays. */
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#include <cmocka.h>

#include "base/log.h"
#include "base/path.h"
#include "coord_int.h"

#define CLIENT METROFARM__V1__ROLE__ROLE_CLIENT
#define WORKER METROFARM__V1__ROLE__ROLE_WORKER

struct fixture {
    char dir[64];
    struct mf_coord *co;
};

static int setup(void **state)
{
    struct fixture *f = calloc(1, sizeof(*f));
    snprintf(f->dir, sizeof(f->dir), "/tmp/mf-test-dispatch-XXXXXX");
    assert_non_null(mkdtemp(f->dir));
    struct mf_coord_options opt;
    mf_coord_options_init(&opt);
    opt.listen = "127.0.0.1:0";
    opt.data_dir = f->dir;
    char why[300];
    assert_int_equal(mf_coord_create(&f->co, &opt, why, sizeof(why)), 0);
    *state = f;
    return 0;
}

static int teardown(void **state)
{
    struct fixture *f = *state;
    mf_coord_destroy(f->co);
    mf_path_remove_tree(f->dir);
    free(f);
    return 0;
}

/* Feeds env to a new peer of role (0: before its Hello); returns the
 * peer, whose connection says whether it was failed and why. */
static struct peer *feed(struct mf_coord *co, int role, const mf_envelope_t *env)
{
    struct peer *p = server_peer_detached(co, role);
    assert_non_null(p);
    uint8_t *buf;
    size_t len;
    assert_int_equal(mf_frame_pack(env, MF_FRAME_DEFAULT_LIMIT, &buf, &len), 0);
    mf_conn_feed(p->conn, buf, len);
    free(buf);
    return p;
}

static void refused_with(struct mf_coord *co, int role, const mf_envelope_t *env, const char *why)
{
    uint64_t before = co->bad_frames;
    struct peer *p = feed(co, role, env);
    assert_true(p->conn->failed);
    assert_string_equal(p->conn->reason, why);
    assert_int_equal(co->bad_frames, before + 1);
}

static void wrong_role_or_state_is_refused_by_name(void **state)
{
    struct fixture *f = *state;
    Metrofarm__V1__JobQuery q = METROFARM__V1__JOB_QUERY__INIT;
    mf_envelope_t query = METROFARM__V1__ENVELOPE__INIT;
    query.body_case = METROFARM__V1__ENVELOPE__BODY_JOB_QUERY;
    query.job_query = &q;
    Metrofarm__V1__Heartbeat h = METROFARM__V1__HEARTBEAT__INIT;
    mf_envelope_t heartbeat = METROFARM__V1__ENVELOPE__INIT;
    heartbeat.body_case = METROFARM__V1__ENVELOPE__BODY_HEARTBEAT;
    heartbeat.heartbeat = &h;
    Metrofarm__V1__Hello hello_msg = METROFARM__V1__HELLO__INIT;
    mf_envelope_t hello = METROFARM__V1__ENVELOPE__INIT;
    hello.body_case = METROFARM__V1__ENVELOPE__BODY_HELLO;
    hello.hello = &hello_msg;
    Metrofarm__V1__Lease lease_msg = METROFARM__V1__LEASE__INIT;
    mf_envelope_t lease = METROFARM__V1__ENVELOPE__INIT;
    lease.body_case = METROFARM__V1__ENVELOPE__BODY_LEASE;
    lease.lease = &lease_msg;

    refused_with(f->co, WORKER, &query, "a worker may not send job_query");
    refused_with(f->co, CLIENT, &heartbeat, "a client may not send heartbeat");
    refused_with(f->co, 0, &query, "a peer before its hello may not send job_query");
    refused_with(f->co, CLIENT, &hello, "a client may not send hello");
    /* After a good Hello, before the Auth. */
    hello_msg.role = CLIENT;
    hello_msg.major = MF_PROTO_MAJOR;
    struct peer *p = feed(f->co, 0, &hello);
    assert_false(p->conn->failed);
    assert_int_equal(p->state, PEER_CHALLENGED);
    uint8_t *buf;
    size_t len;
    assert_int_equal(mf_frame_pack(&query, MF_FRAME_DEFAULT_LIMIT, &buf, &len), 0);
    mf_conn_feed(p->conn, buf, len);
    free(buf);
    assert_true(p->conn->failed);
    assert_string_equal(p->conn->reason, "a client before its auth may not send job_query");
    /* Only the coordinator sends leases: in no row. */
    refused_with(f->co, WORKER, &lease, "a worker may not send lease");

    /* Allowed: handled, the connection stays. */
    uint64_t bad = f->co->bad_frames;
    assert_false(feed(f->co, WORKER, &heartbeat)->conn->failed);
    assert_false(feed(f->co, CLIENT, &query)->conn->failed);
    assert_int_equal(f->co->bad_frames, bad);
}

int main(void)
{
    mf_log_set_level(MF_LOG_ERROR);
    const struct CMUnitTest tests[] = {
        cmocka_unit_test_setup_teardown(wrong_role_or_state_is_refused_by_name, setup, teardown),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
