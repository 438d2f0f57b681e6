/* A worker's clean shutdown against a coordinator that keeps talking: a
 * fake coordinator on 127.0.0.1 (with a small receive window) leases a
 * real worker 16 chains of a 64 x 64 film, and once they render it floods
 * the worker with harmless frames (FetchBegin for no request), sends it
 * SIGTERM and reads nothing for a second. The worker must deliver its
 * last delta (the lease handed back), then end its side of the stream,
 * read the rest and wait for the coordinator to close, and exit 0. A
 * worker that closed at once, with the flood unread, made the kernel reset
 * the connection, and the reset dropped the last delta still in the
 * worker's socket, unsent. Every wait is bounded. */
#include <netinet/in.h>
#include <poll.h>
#include <pthread.h>
#include <setjmp.h>
#include <signal.h>
#include <stdarg.h>
#include <stdatomic.h>
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/socket.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cmocka.h>

#include "base/clock.h"
#include "farmtest.h"
#include "wiretest.h"

static const char scene[] = "{\"camera\": {\"position\": [0, 0, -3], \"look_at\": [0, 0, 0], "
                            "\"up\": [0, 1, 0], \"fov\": 40, \"resolution\": [64, 64]}, "
                            "\"materials\": {\"w\": {\"type\": \"diffuse\", \"albedo\": "
                            "[0.5, 0.5, 0.5]}}, \"shapes\": [{\"type\": \"quad\", "
                            "\"material\": \"w\", \"vertices\": [[-1, -1, 0], [1, -1, 0], "
                            "[1, 1, 0], [-1, 1, 0]]}], \"lights\": [{\"type\": \"point\", "
                            "\"position\": [0, 0, -2], \"intensity\": [5, 5, 5]}]}";

/* Enough chains that a delta covers much of the 64 x 64 film: tens of
 * kilobytes, more than our receive window. */
#define CHAINS 16

static void send_lease(struct mf_client *c, const uint8_t sha[32])
{
    Metrofarm__V1__FileRef f = METROFARM__V1__FILE_REF__INIT, *fp = &f;
    f.path = "s.json";
    f.sha256.data = (uint8_t *)sha;
    f.sha256.len = 32;
    f.size = strlen(scene);
    Metrofarm__V1__RenderSetup rs = METROFARM__V1__RENDER_SETUP__INIT;
    rs.job = "j1";
    rs.scene = "s.json";
    rs.n_files = 1;
    rs.files = &fp;
    rs.max_depth = 3;
    rs.width = 64;
    rs.height = 64;
    Metrofarm__V1__ChainSeed seeds[CHAINS], *sp[CHAINS];
    for (int i = 0; i < CHAINS; i++) {
        metrofarm__v1__chain_seed__init(&seeds[i]);
        seeds[i].id = (uint64_t)i;
        sp[i] = &seeds[i];
    }
    Metrofarm__V1__Lease l = METROFARM__V1__LEASE__INIT;
    l.lease = 1;
    l.epoch = 1;
    l.setup = &rs;
    l.n_chains = CHAINS;
    l.chains = sp;
    l.segment = 20000;
    wt_send(c, WIRE(LEASE), &l);
}

struct flood {
    int fd;
    atomic_int stop;
    long frames;
};

/* FetchBegin frames for a request the worker never made, one about every
 * 0.1 ms, until told to stop (which shuts our write side) or the
 * connection fails. Each send is whole (a blocking socket), so the
 * worker never sees a frame cut short. */
static void *flood_main(void *arg)
{
    struct flood *f = arg;
    Metrofarm__V1__FetchBegin fb = METROFARM__V1__FETCH_BEGIN__INIT;
    fb.request = 999;
    mf_envelope_t env = METROFARM__V1__ENVELOPE__INIT;
    env.body_case = WIRE(FETCH_BEGIN);
    env.fetch_begin = &fb;
    uint8_t *buf;
    size_t len;
    if (mf_frame_pack(&env, MF_FRAME_DEFAULT_LIMIT, &buf, &len) < 0)
        return NULL;
    double end = mf_clock_now() + 15;
    while (!atomic_load(&f->stop) && mf_clock_now() < end &&
           send(f->fd, buf, len, MSG_NOSIGNAL) == (ssize_t)len) {
        f->frames++;
        usleep(100);
    }
    free(buf);
    return NULL;
}

static void the_last_delta_survives_a_coordinator_that_keeps_sending(void **state)
{
    (void)state;
    char dir[64] = "/tmp/mf-shutdown-XXXXXX", tok[128], log[128], cache[128], addr[64];
    assert_non_null(mkdtemp(dir));
    snprintf(tok, sizeof(tok), "%s/worker.token", dir);
    snprintf(log, sizeof(log), "%s/worker.log", dir);
    snprintf(cache, sizeof(cache), "%s/cache", dir);
    farmtest_token(tok, "worker-secret");
    int lfd = socket(AF_INET, SOCK_STREAM, 0);
    struct sockaddr_in a = {0};
    a.sin_family = AF_INET;
    a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
    /* A small receive window: while we do not read, the worker's last
     * frames wait in its own socket, where a reset would drop them. */
    int small = 4096;
    assert_int_equal(setsockopt(lfd, SOL_SOCKET, SO_RCVBUF, &small, sizeof(small)), 0);
    assert_int_equal(bind(lfd, (struct sockaddr *)&a, sizeof(a)), 0);
    assert_int_equal(listen(lfd, 4), 0);
    socklen_t al = sizeof(a);
    getsockname(lfd, (struct sockaddr *)&a, &al);
    snprintf(addr, sizeof(addr), "127.0.0.1:%d", ntohs(a.sin_port));
    char *argv[] = {getenv("MF_WORKER_BIN"),
                    "--coordinator",
                    addr,
                    "--threads",
                    "1",
                    "--token-file",
                    tok,
                    "--name",
                    "leaver",
                    "--cache-dir",
                    cache,
                    NULL};
    pid_t worker = farmtest_spawn(argv, log);

    struct pollfd p = {lfd, POLLIN, 0};
    assert_int_equal(poll(&p, 1, 10000), 1);
    int fd = accept(lfd, NULL, NULL);
    assert_true(fd >= 0);
    struct mf_client c;
    wt_wrap_fd(&c, fd);
    wt_welcome_proven(&c, "worker-secret");
    uint8_t sha[32];
    mf_sha256(scene, strlen(scene), sha);
    send_lease(&c, sha);
    /* Its files, then its first delta: the chain renders. */
    mf_envelope_t *e = wt_expect(&c, WIRE(BLOB_REQUEST), 10);
    assert_non_null(e);
    wt_serve_blob(&c, e->blob_request->request, sha, scene, strlen(scene));
    mf_frame_free(e);
    e = wt_expect(&c, WIRE(FILM_DELTA), 20);
    assert_non_null(e);
    assert_false(e->film_delta->last);
    mf_frame_free(e);

    struct flood f = {.fd = fd};
    pthread_t flooder;
    assert_int_equal(pthread_create(&flooder, NULL, flood_main, &f), 0);
    usleep(200 * 1000);
    kill(worker, SIGTERM);
    sleep(1); /* read nothing: its last frames wait in our socket */
    int last = 0, closed = 0;
    double end = mf_clock_now() + 10;
    while (!closed && !last && mf_clock_now() < end) {
        e = wt_next(&c, end - mf_clock_now(), &closed);
        if (e && e->body_case == WIRE(FILM_DELTA) && e->film_delta->lease == 1 &&
            e->film_delta->last)
            last = 1;
        mf_frame_free(e);
    }
    /* Then the end of its stream: it waits for us to close. */
    while (last && !closed && mf_clock_now() < end)
        mf_frame_free(wt_next(&c, end - mf_clock_now(), &closed));
    atomic_store(&f.stop, 1);
    shutdown(fd, SHUT_WR); /* a send blocked on a worker that stopped reading fails now */
    pthread_join(flooder, NULL);
    print_message("flooded the worker with %ld frames; its last delta %s\n", f.frames,
                  last ? "arrived" : "was lost");
    assert_true(f.frames > 0);
    assert_true(last);
    assert_true(closed);
    mf_client_close(&c);
    close(lfd);
    int status = -1, waited = 0;
    while (waitpid(worker, &status, WNOHANG) == 0 && waited++ < 100)
        usleep(100 * 1000);
    if (waited > 100) {
        kill(worker, SIGKILL);
        waitpid(worker, &status, 0);
    }
    assert_true(WIFEXITED(status));
    assert_int_equal(WEXITSTATUS(status), 0);
    assert_int_equal(farmtest_log_count(log, "did not close within"), 0);
    if (getenv("MF_KEEP") == NULL) {
        char cmd[128];
        snprintf(cmd, sizeof(cmd), "rm -rf %s", dir);
        assert_int_equal(system(cmd), 0);
    }
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(the_last_delta_survives_a_coordinator_that_keeps_sending),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
