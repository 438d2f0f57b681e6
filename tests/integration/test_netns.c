/* The farm across machines, simulated with three network namespaces joined
 * by veth pairs: the coordinator in one (listening on all its addresses,
 * so a token is required), a worker in each of the other two, connecting
 * to the coordinator's address on their own link. A job submitted inside
 * the coordinator's namespace runs to its stop rule on both workers and
 * its image mean agrees with a path-traced reference (|z| < 4.5). The
 * workers and a client off loopback speak TLS (the coordinator's log says
 * so); a plaintext Hello from another namespace gets an Error and no
 * Challenge, while the same Hello from the coordinator's loopback is
 * challenged.
 *
 * Then a worker cut off: on a new coordinator (lease timeout 1 s), the
 * worker in namespace 1 has its end of the veth link brought down for
 * 3.5 s in the middle of a job, then up. Its TCP connection survives the
 * cut, so what it rendered meanwhile arrives afterwards. Every lease it
 * held when cut is re-issued (one logged expiry each, and the report's
 * re-issues are those plus the moves that give it work again when it
 * speaks), its deltas under the old epochs are rejected as stale (the
 * report's count is the log's, and at least one), no delta of an older
 * epoch of a lease is applied after one of a newer (the coordinator's
 * --apply-log), none twice, and the image agrees with the reference.
 * All traffic stays inside the namespaces, which the test removes.
 *
 * Skips (exit 77) where namespaces cannot be created (not root, no ip). */
#include <arpa/inet.h>
#include <fcntl.h>
#include <linux/sched.h>
#include <setjmp.h>
#include <signal.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/syscall.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cmocka.h>

#include "farmtest.h"
#include "wiretest.h"

static char dir[256], ns[3][32], veth[3][16];
static pid_t procs[3];

static int sh(const char *fmt, ...) __attribute__((format(printf, 1, 2)));
static int sh(const char *fmt, ...)
{
    char cmd[2048];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(cmd, sizeof(cmd), fmt, ap);
    va_end(ap);
    char full[2300];
    /* Quiet unless the command redirects its own output. */
    snprintf(full, sizeof(full), strchr(cmd, '>') ? "%s 2>/dev/null" : "%s >/dev/null 2>&1", cmd);
    int rc = system(full);
    return WIFEXITED(rc) ? WEXITSTATUS(rc) : -1;
}

static void remove_namespaces(void)
{
    for (int i = 0; i < 3; i++)
        if (ns[i][0])
            sh("ip netns del %s", ns[i]);
}

/* Coordinator namespace 0 links to 1 over 10.201.1.0/24 and to 2 over
 * 10.201.2.0/24. */
static int make_namespaces(void)
{
    int pid = (int)getpid();
    for (int i = 0; i < 3; i++) {
        snprintf(ns[i], sizeof(ns[i]), "mf%d-%d", i, pid);
        if (sh("ip netns add %s", ns[i]) != 0) {
            ns[i][0] = '\0';
            return -1;
        }
        if (sh("ip -n %s link set lo up", ns[i]) != 0)
            return -1;
    }
    for (int k = 1; k <= 2; k++) {
        char a[16], *b = veth[k];
        snprintf(a, sizeof(a), "mfv%d%da", pid % 100000, k);
        snprintf(b, sizeof(veth[k]), "mfv%d%db", pid % 100000, k);
        if (sh("ip link add %s type veth peer name %s", a, b) != 0 ||
            sh("ip link set %s netns %s", a, ns[0]) != 0 ||
            sh("ip link set %s netns %s", b, ns[k]) != 0 ||
            sh("ip -n %s addr add 10.201.%d.1/24 dev %s", ns[0], k, a) != 0 ||
            sh("ip -n %s addr add 10.201.%d.2/24 dev %s", ns[k], k, b) != 0 ||
            sh("ip -n %s link set %s up", ns[0], a) != 0 ||
            sh("ip -n %s link set %s up", ns[k], b) != 0)
            return -1;
    }
    return 0;
}

/* A TCP connection from namespace ns_name to ip:port. Sockets belong to
 * the namespace they were made in, so the test enters it only for
 * socket(). (setns through syscall: coordinator/sched.h, on the include
 * path, hides the C library's <sched.h>.) */
static int connect_from(const char *ns_name, const char *ip, int port)
{
    char path[128];
    snprintf(path, sizeof(path), "/var/run/netns/%s", ns_name);
    int self = open("/proc/self/ns/net", O_RDONLY), target = open(path, O_RDONLY);
    assert_true(self >= 0 && target >= 0);
    assert_int_equal(syscall(SYS_setns, target, CLONE_NEWNET), 0);
    int fd = socket(AF_INET, SOCK_STREAM, 0);
    assert_int_equal(syscall(SYS_setns, self, CLONE_NEWNET), 0);
    close(self);
    close(target);
    struct sockaddr_in a = {0};
    a.sin_family = AF_INET;
    a.sin_port = htons((uint16_t)port);
    inet_pton(AF_INET, ip, &a.sin_addr);
    assert_int_equal(connect(fd, (struct sockaddr *)&a, sizeof(a)), 0);
    return fd;
}

/* Sends a plaintext Hello from ns_name and returns the first frame back
 * (NULL when the connection closed without one). */
static mf_envelope_t *plaintext_hello(const char *ns_name, const char *ip, int port)
{
    struct mf_client c;
    wt_wrap_fd(&c, connect_from(ns_name, ip, port));
    uint8_t nonce[MF_NONCE_BYTES] = {1};
    Metrofarm__V1__Hello h = METROFARM__V1__HELLO__INIT;
    h.role = METROFARM__V1__ROLE__ROLE_WORKER;
    h.major = MF_PROTO_MAJOR;
    h.minor = MF_PROTO_MINOR;
    h.cores = 1;
    h.nonce.data = nonce;
    h.nonce.len = sizeof(nonce);
    wt_send(&c, WIRE(HELLO), &h);
    mf_envelope_t *e = wt_next(&c, 10, NULL);
    if (e && e->body_case == WIRE(ERROR)) {
        int closed = 0;
        mf_envelope_t *more = wt_next(&c, 10, &closed);
        assert_null(more); /* the Error is the last frame */
        assert_true(closed);
    }
    mf_client_close(&c);
    return e;
}

/* Starts a coordinator in namespace 0 (data folder, port file and log
 * named with tag, more flags in extra) and a worker in each of the
 * others (with --delta-seconds unless NULL), and waits for both; returns
 * the port. */
static int start_farm(const char *tag, const char *const *extra, const char *delta_seconds)
{
    char tok[300], wtok[300], data[300], port_file[300], log[300];
    snprintf(tok, sizeof(tok), "%s/client.token", dir);
    snprintf(wtok, sizeof(wtok), "%s/worker.token", dir);
    snprintf(data, sizeof(data), "%s/data-%s", dir, tag);
    snprintf(port_file, sizeof(port_file), "%s/port-%s", dir, tag);
    snprintf(log, sizeof(log), "%s/coordinator-%s.log", dir, tag);
    farmtest_token(tok, "netns-client");
    farmtest_token(wtok, "netns-worker");
    const char *coord = getenv("MF_COORD_BIN"), *worker = getenv("MF_WORKER_BIN");
    char *cargv[32] = {"ip",          "netns",
                       "exec",        ns[0],
                       (char *)coord, "--listen",
                       "0.0.0.0:0",   "--data-dir",
                       data,          "--port-file",
                       port_file,     "--token-file",
                       tok,           "--worker-token-file",
                       wtok};
    int n = 15;
    for (int i = 0; extra && extra[i] && n < 31; i++)
        cargv[n++] = (char *)extra[i];
    cargv[n] = NULL;
    procs[0] = farmtest_spawn(cargv, log);
    int port = farmtest_port(port_file);
    assert_true(port > 0);
    for (int k = 1; k <= 2; k++) {
        char addr[64], name[16], cache[300];
        snprintf(addr, sizeof(addr), "10.201.%d.1:%d", k, port);
        snprintf(name, sizeof(name), "ns%d", k);
        snprintf(cache, sizeof(cache), "%s/cache%d", dir, k);
        snprintf(log, sizeof(log), "%s/worker%d-%s.log", dir, k, tag);
        char *wargv[] = {"ip",
                         "netns",
                         "exec",
                         ns[k],
                         (char *)worker,
                         "--coordinator",
                         addr,
                         "--threads",
                         "1",
                         "--token-file",
                         wtok,
                         "--name",
                         name,
                         "--cache-dir",
                         cache,
                         delta_seconds ? "--delta-seconds" : NULL,
                         (char *)delta_seconds,
                         NULL};
        procs[k] = farmtest_spawn(wargv, log);
    }
    char out[300], list[1024];
    snprintf(out, sizeof(out), "%s/workers.txt", dir);
    snprintf(list, sizeof(list),
             "ip netns exec %s %s workers --coordinator 127.0.0.1:%d --token-file %s", ns[0],
             getenv("MF_CLI"), port, tok);
    const char *const names[2] = {"ns1", "ns2"};
    assert_int_equal(farmtest_wait_workers(list, out, names, 2), 2);
    return port;
}

static void a_job_runs_across_three_namespaces(void **state)
{
    (void)state;
    /* Off loopback, no token: refused at start-up with a reason. */
    assert_int_equal(sh("ip netns exec %s %s --listen 0.0.0.0:0 --data-dir %s/refused", ns[0],
                        getenv("MF_COORD_BIN"), dir),
                     1);
    int port = start_farm("tls", NULL, NULL);
    char tok[300], coord_log[300], out[300], list[1024];
    snprintf(tok, sizeof(tok), "%s/client.token", dir);
    snprintf(coord_log, sizeof(coord_log), "%s/coordinator-tls.log", dir);
    snprintf(out, sizeof(out), "%s/workers.txt", dir);
    const char *const names[2] = {"ns1", "ns2"};
    /* Both joined over TLS, from off loopback. */
    assert_int_equal(farmtest_log_count(coord_log, "cores over TLS"), 2);
    assert_int_equal(farmtest_log_count(coord_log, "joined from 10.201."), 2);
    /* A client off loopback uses TLS by itself. */
    snprintf(list, sizeof(list),
             "ip netns exec %s %s workers --coordinator 10.201.1.1:%d --token-file %s", ns[1],
             getenv("MF_CLI"), port, tok);
    assert_int_equal(farmtest_wait_workers(list, out, names, 2), 2);
    /* Plaintext off loopback: an Error that says why, then the close. */
    mf_envelope_t *e = plaintext_hello(ns[1], "10.201.1.1", port);
    assert_non_null(e);
    assert_int_equal(e->body_case, WIRE(ERROR));
    print_message("plaintext from %s: %s\n", ns[1], e->error->message);
    assert_non_null(strstr(e->error->message, "plaintext is accepted only from loopback"));
    mf_frame_free(e);
    /* The same Hello on the coordinator's loopback is challenged. */
    e = plaintext_hello(ns[0], "127.0.0.1", port);
    assert_non_null(e);
    assert_int_equal(e->body_case, WIRE(CHALLENGE));
    mf_frame_free(e);
    assert_int_equal(sh("timeout 120 ip netns exec %s %s submit %s/scenes/cornell-box.json "
                        "--resolution 32x32 --time 5 --seed 9 --wait -o %s/n.exr "
                        "--coordinator 127.0.0.1:%d --token-file %s",
                        ns[0], getenv("MF_CLI"), MF_SOURCE_DIR, dir, port, tok),
                     0);
    char rep[300];
    snprintf(rep, sizeof(rep), "%s/n.json", dir);
    json_t *r = farmtest_report(rep);
    json_t *ws = json_object_get(json_object_get(r, "farm"), "workers");
    assert_int_equal(json_array_size(ws), 2);
    for (size_t i = 0; i < 2; i++)
        assert_true(json_number_value(json_object_get(json_array_get(ws, i), "mutations")) > 0);
    double mean, se;
    farmtest_reference(32, 512, &mean, &se);
    farmtest_check_mean(r, "three namespaces", mean, se);
    json_decref(r);
}

/* The leases the coordinator says worker `name` holds (-1: not listed). */
static int leases_of(int port, const char *name)
{
    char out[300], line[512];
    snprintf(out, sizeof(out), "%s/leases.txt", dir);
    if (sh("timeout 20 ip netns exec %s %s workers --coordinator 127.0.0.1:%d --token-file "
           "%s/client.token > %s",
           ns[0], getenv("MF_CLI"), port, dir, out) != 0)
        return -1;
    FILE *f = fopen(out, "r");
    int leases = -1;
    while (f && fgets(line, sizeof(line), f)) {
        char who[64], where[64];
        unsigned cores, n;
        if (sscanf(line, "%63s %63s %u %u", who, where, &cores, &n) == 4 && strcmp(who, name) == 0)
            leases = (int)n;
    }
    if (f)
        fclose(f);
    return leases;
}

/* The apply log: no (lease, epoch, sequence) twice, and no delta of a
 * lease applied under an epoch older than one already applied. Returns
 * the deltas applied. */
static int check_apply_log(const char *path)
{
    enum { MAX = 20000 };
    static unsigned long long seen[MAX][3], newest[4096];
    memset(newest, 0, sizeof(newest));
    int n = 0;
    FILE *f = fopen(path, "r");
    assert_non_null(f);
    char line[512];
    while (fgets(line, sizeof(line), f)) {
        unsigned long long l, e, s, m;
        if (sscanf(line, "apply %*s %llu %llu %llu %llu", &l, &e, &s, &m) != 4)
            continue;
        assert_true(l < 4096 && n < MAX);
        assert_true(e >= newest[l]);
        newest[l] = e;
        for (int i = 0; i < n; i++)
            assert_false(seen[i][0] == l && seen[i][1] == e && seen[i][2] == s);
        seen[n][0] = l;
        seen[n][1] = e;
        seen[n][2] = s;
        n++;
    }
    fclose(f);
    return n;
}

static void a_worker_cut_off_past_the_lease_timeout(void **state)
{
    (void)state;
    char apply[300], log[300];
    snprintf(apply, sizeof(apply), "%s/apply-cut.log", dir);
    snprintf(log, sizeof(log), "%s/coordinator-cut.log", dir);
    const char *extra[] = {"--lease-timeout", "1", "--apply-log", apply, NULL};
    int port = start_farm("cut", extra, "0.25");
    char idfile[300], job[64];
    snprintf(idfile, sizeof(idfile), "%s/job-cut.txt", dir);
    assert_int_equal(sh("timeout 60 ip netns exec %s %s submit %s/scenes/cornell-box.json "
                        "--resolution 32x32 --time 25 --seed 11 --coordinator 127.0.0.1:%d "
                        "--token-file %s/client.token > %s",
                        ns[0], getenv("MF_CLI"), MF_SOURCE_DIR, port, dir, idfile),
                     0);
    FILE *f = fopen(idfile, "r");
    assert_non_null(f);
    assert_int_equal(fscanf(f, "%63s", job), 1);
    fclose(f);
    /* Both render (bounded wait), then ns1 is cut off past the lease
     * timeout: 3.5 s against 1 s, well before the budget ends (under the
     * sanitizers the pool alone can take half of it). */
    int held = 0;
    for (int i = 0; i < 100 && (held < 1 || leases_of(port, "ns2") < 1); i++) {
        usleep(200 * 1000);
        held = leases_of(port, "ns1");
    }
    assert_true(held >= 1);
    held = leases_of(port, "ns1");
    assert_int_equal(sh("ip -n %s link set %s down", ns[1], veth[1]), 0);
    usleep(3500 * 1000);
    assert_int_equal(sh("ip -n %s link set %s up", ns[1], veth[1]), 0);
    assert_int_equal(sh("timeout 90 ip netns exec %s %s watch %s --coordinator 127.0.0.1:%d "
                        "--token-file %s/client.token",
                        ns[0], getenv("MF_CLI"), job, port, dir),
                     0);
    assert_int_equal(sh("timeout 60 ip netns exec %s %s fetch %s -o %s/cut.exr --coordinator "
                        "127.0.0.1:%d --token-file %s/client.token",
                        ns[0], getenv("MF_CLI"), job, dir, port, dir),
                     0);
    char rep[300];
    snprintf(rep, sizeof(rep), "%s/cut.json", dir);
    json_t *r = farmtest_report(rep);
    double reissued = farmtest_number(r, "farm", "leases_reissued");
    double moved = farmtest_number(r, "farm", "leases_moved");
    double stale = farmtest_number(r, "farm", "stale_deltas_rejected");
    int expired = farmtest_log_count(log, "by worker ns1: re-issuing");
    int stale_logged = farmtest_log_count(log, "from ns1: the lease was re-issued");
    int applied = check_apply_log(apply);
    json_t *ch = json_object_get(json_object_get(r, "farm"), "chains");
    print_message("cut: ns1 held %d leases; %d expired, re-issued %.0f (moved %.0f), stale deltas "
                  "rejected %.0f (%d from ns1 logged), %d deltas applied; chains handed back "
                  "%.0f, continued %.0f\n",
                  held, expired, reissued, moved, stale, stale_logged, applied,
                  json_number_value(json_object_get(ch, "handed_back")),
                  json_number_value(json_object_get(ch, "continued")));
    assert_int_equal(expired, held);
    assert_true(reissued == held + moved);
    assert_true(stale >= 1);
    assert_true(stale == stale_logged);
    double mean, se;
    farmtest_reference(32, 512, &mean, &se);
    farmtest_check_mean(r, "a worker cut off", mean, se);
    json_decref(r);
}

static int stop_procs(void **state)
{
    (void)state;
    for (int i = 2; i >= 0; i--)
        if (procs[i] > 0) {
            kill(procs[i], SIGTERM);
            waitpid(procs[i], NULL, 0);
            procs[i] = 0;
        }
    return 0;
}

int main(void)
{
    if (getenv("MF_CLI") == NULL || getenv("MF_COORD_BIN") == NULL ||
        getenv("MF_WORKER_BIN") == NULL) {
        fprintf(stderr, "test_netns: set MF_CLI, MF_COORD_BIN and MF_WORKER_BIN (ctest does)\n");
        return 1;
    }
    if (geteuid() != 0 || make_namespaces() < 0) {
        remove_namespaces();
        fprintf(stderr, "test_netns: skipped: cannot create network namespaces and veth pairs "
                        "here (needs root and iproute2)\n");
        return 77;
    }
    snprintf(dir, sizeof(dir), "/tmp/mf-netns-XXXXXX");
    if (mkdtemp(dir) == NULL) {
        remove_namespaces();
        return 1;
    }
    const struct CMUnitTest tests[] = {
        cmocka_unit_test_teardown(a_job_runs_across_three_namespaces, stop_procs),
        cmocka_unit_test_teardown(a_worker_cut_off_past_the_lease_timeout, stop_procs),
    };
    int rc = cmocka_run_group_tests(tests, NULL, NULL);
    remove_namespaces();
    char cmd[400];
    if (getenv("MF_KEEP")) {
        fprintf(stderr, "kept %s\n", dir);
    } else {
        snprintf(cmd, sizeof(cmd), "rm -rf %s", dir);
        if (system(cmd) != 0)
            rc = 1;
    }
    return rc;
}
