/* Transport security on loopback (H4, docs/security.md "Transport"): a
 * real coordinator with tokens and a real worker forced to TLS (--tls),
 * joined through a TCP proxy in this test that can flip a byte of the
 * worker's TLS records, inject a copy of one, or record the worker's bytes
 * to replay them on a new connection; and fake coordinators that do not
 * know the token. Each assertion names a TLS reason, so with TLS removed
 * (frames in plaintext, guarded by the HMAC handshake only) each test
 * fails.
 *
 * Every process binds 127.0.0.1 with port 0; every wait is bounded. */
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

#include "base/error.h"
#include "farmtest.h"
#include "net/tls.h"
#include "wiretest.h"

static char dir[256], client_tok[300], worker_tok[300], wrong_tok[300], coord_log[300];
static char worker_log[300], coord_addr[64];
static int coord_port;
static pid_t coord_pid, worker_pid;

/* ---- the proxy -------------------------------------------------------- */

enum proxy_mode { PROXY_PASS, PROXY_FLIP, PROXY_INJECT, PROXY_RECORD };

/* Applies mode to the nth TLS application-data record the worker sends
 * on its first connection; later connections pass unchanged. */
struct proxy {
    int listen_fd, port;
    enum proxy_mode mode;
    int nth;
    atomic_int stop, first_byte, upstream_port, done;
    uint8_t record[65536]; /* PROXY_RECORD: the worker's bytes, up to the nth record */
    size_t record_len;
    pthread_t thread;
};

static struct proxy px;

static int connect_local(int port, int *local_port)
{
    int fd = socket(AF_INET, SOCK_STREAM, 0);
    struct sockaddr_in a = {0};
    a.sin_family = AF_INET;
    a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
    a.sin_port = htons((uint16_t)port);
    assert_int_equal(connect(fd, (struct sockaddr *)&a, sizeof(a)), 0);
    socklen_t al = sizeof(a);
    getsockname(fd, (struct sockaddr *)&a, &al);
    if (local_port)
        *local_port = ntohs(a.sin_port);
    return fd;
}

static int send_all(int fd, const uint8_t *p, size_t n)
{
    while (n > 0) {
        ssize_t k = send(fd, p, n, MSG_NOSIGNAL);
        if (k <= 0)
            return -1;
        p += k;
        n -= (size_t)k;
    }
    return 0;
}

/* Forwards the whole records in buf[0..*len) to up, applying the mode. */
static int forward_records(struct proxy *p, int first, int up, uint8_t *buf, size_t *len,
                           int *count)
{
    size_t off = 0;
    while (*len - off >= 5) {
        size_t n = 5 + ((size_t)buf[off + 3] << 8 | buf[off + 4]);
        if (*len - off < n)
            break;
        uint8_t *rec = buf + off;
        int is_nth = first && rec[0] == 0x17 && ++*count == p->nth;
        if (first && p->mode == PROXY_RECORD && *count <= p->nth &&
            p->record_len + n <= sizeof(p->record)) {
            memcpy(p->record + p->record_len, rec, n);
            p->record_len += n;
        }
        if (is_nth && p->mode == PROXY_FLIP)
            rec[5 + (n - 5) / 2] ^= 0x01;
        if (send_all(up, rec, n) < 0)
            return -1;
        if (is_nth && p->mode == PROXY_INJECT && send_all(up, rec, n) < 0)
            return -1;
        if (is_nth)
            atomic_store(&p->done, 1);
        off += n;
    }
    memmove(buf, buf + off, *len - off);
    *len -= off;
    return 0;
}

/* One connection, until either side closes. */
static void relay(struct proxy *p, int down, int first)
{
    int local;
    int up = connect_local(coord_port, &local);
    if (first)
        atomic_store(&p->upstream_port, local);
    static uint8_t buf[1 << 17];
    size_t len = 0;
    int count = 0, tls = -1;
    while (!atomic_load(&p->stop)) {
        struct pollfd fds[2] = {{down, POLLIN, 0}, {up, POLLIN, 0}};
        if (poll(fds, 2, 100) <= 0)
            continue;
        if (fds[1].revents) {
            uint8_t tmp[65536];
            ssize_t n = recv(up, tmp, sizeof(tmp), 0);
            if (n <= 0 || send_all(down, tmp, (size_t)n) < 0)
                break;
        }
        if (fds[0].revents) {
            ssize_t n = recv(down, buf + len, sizeof(buf) - len, 0);
            if (n <= 0)
                break;
            if (tls < 0) {
                tls = buf[0] == 0x16;
                if (first)
                    atomic_store(&p->first_byte, buf[0]);
            }
            len += (size_t)n;
            /* Not TLS: passed as it is (the assertions on TLS reasons fail). */
            int rc =
                tls ? forward_records(p, first, up, buf, &len, &count) : send_all(up, buf, len);
            if (!tls)
                len = 0;
            if (rc < 0)
                break;
        }
    }
    close(up);
    close(down);
}

static void *proxy_main(void *arg)
{
    struct proxy *p = arg;
    int first = 1;
    while (!atomic_load(&p->stop)) {
        struct pollfd f = {p->listen_fd, POLLIN, 0};
        if (poll(&f, 1, 100) <= 0)
            continue;
        int down = accept(p->listen_fd, NULL, NULL);
        if (down < 0)
            continue;
        relay(p, down, first);
        first = 0;
    }
    return NULL;
}

static int listen_local(int *port)
{
    int fd = socket(AF_INET, SOCK_STREAM, 0);
    struct sockaddr_in a = {0};
    a.sin_family = AF_INET;
    a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
    assert_int_equal(bind(fd, (struct sockaddr *)&a, sizeof(a)), 0);
    assert_int_equal(listen(fd, 8), 0);
    socklen_t al = sizeof(a);
    getsockname(fd, (struct sockaddr *)&a, &al);
    *port = ntohs(a.sin_port);
    return fd;
}

static void proxy_start(enum proxy_mode mode, int nth)
{
    memset(&px, 0, sizeof(px));
    px.mode = mode;
    px.nth = nth;
    atomic_init(&px.stop, 0);
    atomic_init(&px.first_byte, -1);
    atomic_init(&px.upstream_port, 0);
    atomic_init(&px.done, 0);
    px.listen_fd = listen_local(&px.port);
    assert_int_equal(pthread_create(&px.thread, NULL, proxy_main, &px), 0);
}

static void proxy_stop(void)
{
    if (px.listen_fd <= 0)
        return;
    atomic_store(&px.stop, 1);
    pthread_join(px.thread, NULL);
    close(px.listen_fd);
    px.listen_fd = 0;
}

/* ---- processes and logs ------------------------------------------------ */

static void make_dir(void)
{
    snprintf(dir, sizeof(dir), "/tmp/mf-transport-XXXXXX");
    assert_non_null(mkdtemp(dir));
    snprintf(client_tok, sizeof(client_tok), "%s/client.token", dir);
    snprintf(worker_tok, sizeof(worker_tok), "%s/worker.token", dir);
    snprintf(wrong_tok, sizeof(wrong_tok), "%s/wrong.token", dir);
    snprintf(coord_log, sizeof(coord_log), "%s/coordinator.log", dir);
    snprintf(worker_log, sizeof(worker_log), "%s/worker.log", dir);
    farmtest_token(client_tok, "client-secret");
    farmtest_token(worker_tok, "worker-secret");
    farmtest_token(wrong_tok, "guessed-secret");
}

static int start_coordinator(void **state)
{
    (void)state;
    make_dir();
    char port_file[300], data[300];
    snprintf(port_file, sizeof(port_file), "%s/port", dir);
    snprintf(data, sizeof(data), "%s/data", dir);
    char *argv[] = {getenv("MF_COORD_BIN"),
                    "--listen",
                    "127.0.0.1:0",
                    "--data-dir",
                    data,
                    "--port-file",
                    port_file,
                    "--token-file",
                    client_tok,
                    "--worker-token-file",
                    worker_tok,
                    NULL};
    coord_pid = farmtest_spawn(argv, coord_log);
    coord_port = farmtest_port(port_file);
    assert_true(coord_port > 0);
    snprintf(coord_addr, sizeof(coord_addr), "127.0.0.1:%d", coord_port);
    return 0;
}

static void stop_pid(pid_t *pid)
{
    if (*pid <= 0)
        return;
    kill(*pid, SIGTERM);
    int waited = 0;
    while (waitpid(*pid, NULL, WNOHANG) == 0 && waited++ < 100)
        usleep(100 * 1000);
    if (waited > 100) {
        kill(*pid, SIGKILL);
        waitpid(*pid, NULL, 0);
    }
    *pid = 0;
}

static int stop_all(void **state)
{
    (void)state;
    stop_pid(&worker_pid);
    proxy_stop();
    stop_pid(&coord_pid);
    if (getenv("MF_KEEP") == NULL) {
        char cmd[400];
        snprintf(cmd, sizeof(cmd), "rm -rf %s", dir);
        assert_int_equal(system(cmd), 0);
    } else {
        print_message("kept %s\n", dir);
    }
    return 0;
}

/* A worker named name with --tls, to HOST:PORT, with the given token. */
static void start_worker(const char *to, const char *token_file, const char *name)
{
    char cache[300];
    snprintf(cache, sizeof(cache), "%s/cache-%s", dir, name);
    char *argv[] = {getenv("MF_WORKER_BIN"),
                    "--coordinator",
                    (char *)to,
                    "--tls",
                    "--threads",
                    "1",
                    "--token-file",
                    (char *)token_file,
                    "--name",
                    (char *)name,
                    "--cache-dir",
                    cache,
                    NULL};
    worker_pid = farmtest_spawn(argv, worker_log);
}

/* Waits up to 20 s until needle occurs at least times times. */
static void await_log(const char *path, const char *needle, int times)
{
    for (int i = 0; i < 200; i++) {
        if (farmtest_log_count(path, needle) >= times)
            return;
        usleep(100 * 1000);
    }
    fail_msg("%s: no '%s' (x%d) within 20 s", path, needle, times);
}

static const char *joined(const char *name)
{
    static char s[200];
    snprintf(s, sizeof(s), "worker %s joined from", name);
    return s;
}

/* ---- a real coordinator ------------------------------------------------ */

static void a_worker_with_a_wrong_token_is_refused_in_the_tls_handshake(void **state)
{
    (void)state;
    start_worker(coord_addr, wrong_tok, "wrong");
    await_log(coord_log, "closed: TLS handshake: ", 1);
    await_log(worker_log, "connection to the coordinator ended: TLS handshake", 1);
    assert_int_equal(farmtest_log_count(coord_log, joined("wrong")), 0);
    /* The right token from the same kind of worker joins over TLS. */
    stop_pid(&worker_pid);
    start_worker(coord_addr, worker_tok, "right");
    await_log(coord_log, "worker right joined", 1);
    assert_int_equal(farmtest_log_count(coord_log, "cores over TLS"), 1);
}

static void upstream_closed(char *out, size_t n, const char *what)
{
    snprintf(out, n, "connection 127.0.0.1:%d closed: %s", atomic_load(&px.upstream_port), what);
}

/* The worker's records: its Finished, Hello and Auth, then frames after
 * the handshake (the first a heartbeat): the 4th is past authentication. */
static void tampered_session(enum proxy_mode mode)
{
    proxy_start(mode, 4);
    char to[64], closed[200];
    snprintf(to, sizeof(to), "127.0.0.1:%d", px.port);
    start_worker(to, worker_tok, "relayed");
    await_log(coord_log, joined("relayed"), 1);
    upstream_closed(closed, sizeof(closed), "TLS: ");
    await_log(coord_log, closed, 1);
    assert_int_equal(atomic_load(&px.first_byte), MF_TLS_RECORD_HANDSHAKE);
    assert_int_equal(atomic_load(&px.done), 1);
    print_message("coordinator: '%s...'\n", closed);
    /* The coordinator serves on: the worker comes back through a clean
     * relay, and a client over TLS lists it. */
    await_log(coord_log, joined("relayed"), 2);
    char list[1200], out[300];
    snprintf(out, sizeof(out), "%s/workers.txt", dir);
    snprintf(list, sizeof(list), "timeout 60 %s workers --tls --coordinator %s --token-file %s",
             getenv("MF_CLI"), coord_addr, client_tok);
    const char *const names[] = {"relayed"};
    assert_int_equal(farmtest_wait_workers(list, out, names, 1), 1);
}

static void a_flipped_byte_in_a_tls_session_closes_it_and_the_coordinator_serves_on(void **state)
{
    (void)state;
    tampered_session(PROXY_FLIP);
}

static void a_record_injected_into_a_tls_session_closes_it(void **state)
{
    (void)state;
    tampered_session(PROXY_INJECT);
}

static void a_replayed_session_does_not_authenticate(void **state)
{
    (void)state;
    /* Recorded: ClientHello, Finished, Hello and Auth of a session that
     * authenticated. */
    proxy_start(PROXY_RECORD, 3);
    char to[64];
    snprintf(to, sizeof(to), "127.0.0.1:%d", px.port);
    start_worker(to, worker_tok, "recorded");
    await_log(coord_log, joined("recorded"), 1);
    for (int i = 0; i < 100 && !atomic_load(&px.done); i++)
        usleep(100 * 1000);
    assert_int_equal(atomic_load(&px.done), 1);
    int local;
    int fd = connect_local(coord_port, &local);
    assert_int_equal(send_all(fd, px.record, px.record_len), 0);
    /* Read until the coordinator closes (bounded). */
    for (int i = 0; i < 100; i++) {
        struct pollfd f = {fd, POLLIN, 0};
        uint8_t tmp[4096];
        if (poll(&f, 1, 100) > 0 && recv(fd, tmp, sizeof(tmp), 0) <= 0)
            break;
    }
    close(fd);
    char closed[200];
    snprintf(closed, sizeof(closed), "connection 127.0.0.1:%d closed: TLS handshake: ", local);
    await_log(coord_log, closed, 1);
    assert_int_equal(farmtest_log_count(coord_log, joined("recorded")), 1);
}

/* ---- fake coordinators -------------------------------------------------- */

/* Accepts the worker's next connection within 10 s. */
static int accept_within(int listen_fd)
{
    struct pollfd f = {listen_fd, POLLIN, 0};
    assert_true(poll(&f, 1, 10000) > 0);
    int fd = accept(listen_fd, NULL, NULL);
    assert_true(fd >= 0);
    return fd;
}

/* Plays a TLS coordinator keyed by token: returns the first frame the
 * worker sends in it (NULL when the session fails, with why). */
static mf_envelope_t *fake_tls_coordinator(int listen_fd, const char *token, char *why,
                                           size_t why_len)
{
    struct mf_tls_ctx *ctx;
    assert_int_equal(mf_tls_ctx_create_server(&ctx, "client-x", token, why, why_len), 0);
    struct mf_client c;
    wt_wrap_fd(&c, accept_within(listen_fd));
    assert_int_equal(mf_client_use_tls(&c, ctx), 0);
    mf_envelope_t *in = NULL;
    int rc = mf_client_recv(&c, 10, &in, why, why_len);
    assert_int_not_equal(rc, 1); /* no timeout: the worker answers or hangs up */
    mf_client_close(&c);
    mf_tls_ctx_destroy(ctx);
    return rc == 0 ? in : NULL;
}

static void a_worker_refuses_a_coordinator_without_the_token(void **state)
{
    (void)state;
    make_dir();
    int port;
    int lfd = listen_local(&port);
    snprintf(coord_addr, sizeof(coord_addr), "127.0.0.1:%d", port);
    start_worker(coord_addr, worker_tok, "careful");
    char why[300] = "";
    /* A coordinator with another token cannot finish the handshake. */
    mf_envelope_t *in = fake_tls_coordinator(lfd, "not-the-token", why, sizeof(why));
    assert_null(in);
    print_message("fake coordinator: %s\n", why);
    assert_non_null(strstr(why, "TLS handshake"));
    await_log(worker_log, "connection to the coordinator ended: TLS handshake", 1);
    /* A plaintext coordinator gets a ClientHello, and its Challenge ends
     * the connection: the worker never speaks plaintext to it. */
    struct mf_client c;
    wt_wrap_fd(&c, accept_within(lfd));
    uint8_t first = 0;
    struct pollfd f = {c.fd, POLLIN, 0};
    assert_true(poll(&f, 1, 10000) > 0);
    assert_int_equal(recv(c.fd, &first, 1, MSG_PEEK), 1);
    assert_int_equal(first, MF_TLS_RECORD_HANDSHAKE);
    uint8_t nonce[MF_NONCE_BYTES] = {0};
    Metrofarm__V1__Challenge ch = METROFARM__V1__CHALLENGE__INIT;
    ch.nonce.data = nonce;
    ch.nonce.len = MF_NONCE_BYTES;
    wt_send(&c, WIRE(CHALLENGE), &ch);
    await_log(worker_log, "connection to the coordinator ended: TLS handshake", 2);
    mf_client_close(&c);
    /* With the token, the same fake gets the worker's Hello: the refusals
     * above were the key's doing. */
    in = fake_tls_coordinator(lfd, "worker-secret", why, sizeof(why));
    assert_non_null(in);
    assert_int_equal(in->body_case, WIRE(HELLO));
    mf_frame_free(in);
    close(lfd);
}

int main(void)
{
    if (getenv("MF_CLI") == NULL || getenv("MF_COORD_BIN") == NULL ||
        getenv("MF_WORKER_BIN") == NULL) {
        fprintf(stderr,
                "test_transport: set MF_CLI, MF_COORD_BIN and MF_WORKER_BIN (ctest does)\n");
        return 1;
    }
    const struct CMUnitTest tests[] = {
        cmocka_unit_test_setup_teardown(a_worker_with_a_wrong_token_is_refused_in_the_tls_handshake,
                                        start_coordinator, stop_all),
        cmocka_unit_test_teardown(a_worker_refuses_a_coordinator_without_the_token, stop_all),
        cmocka_unit_test_setup_teardown(
            a_flipped_byte_in_a_tls_session_closes_it_and_the_coordinator_serves_on,
            start_coordinator, stop_all),
        cmocka_unit_test_setup_teardown(a_record_injected_into_a_tls_session_closes_it,
                                        start_coordinator, stop_all),
        cmocka_unit_test_setup_teardown(a_replayed_session_does_not_authenticate, start_coordinator,
                                        stop_all),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
