/* metrofarm-coordinator: the daemon clients submit jobs to and workers
 * connect to (docs/operations.md). */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "base/heap.h"
#include "base/log.h"
#include "base/stop_signal.h"
#include "coord.h"
#include "net/frame.h"

static struct mf_coord *running;

static void usage(FILE *f)
{
    fprintf(f, "usage: metrofarm-coordinator [options]\n"
               "  --listen HOST:PORT       address to serve (default 127.0.0.1:7878; port 0: any)\n"
               "  --data-dir DIR           job store, scenes and results (default metrofarm-data)\n"
               "  --token-file F           client token (required unless --listen is loopback)\n"
               "  --worker-token-file F    separate worker token (default: the client token)\n"
               "  --port-file F            write the bound port here once listening\n"
               "  --lease-timeout S        seconds before a silent worker's chains move (10)\n"
               "  --max-frame-mib N        largest frame accepted (64)\n"
               "  --keep-days N            remove finished jobs and unused blobs after N days "
               "(0: keep)\n"
               "  --max-film-mib N         memory for the running jobs' films together (8192)\n"
               "  --load-timeout S         seconds a worker may fetch and load a scene (300)\n"
               "  --max-queued-mib N       bytes waiting for one connection before it is dropped "
               "(64)\n"
               "  --pool-threads N         threads for seed pools and second looks (default: one "
               "per core)\n"
               "  --max-running N          jobs rendering at once (4)\n"
               "  --checkpoint-interval S  seconds between a running job's film checkpoints "
               "(5; 0: none)\n"
               "  --apply-log F            tests: append a line per applied delta and "
               "checkpoint\n"
               "  --http HOST:PORT         serve the dashboard, JSON API and /metrics here "
               "(off;\n"
               "                           not loopback: needs --token-file and HTTPS)\n"
               "  --http-port-file F       write the bound HTTP port here once listening\n"
               "  --http-cert F            PEM certificate: serve HTTPS (with --http-key)\n"
               "  --http-key F             PEM private key of --http-cert\n"
               "  --verbose                log debug messages\n"
               "  --version                print the version and protocol version\n"
               "  -h, --help               this text\n"
               "exit: 0 stopped by SIGTERM or SIGINT, 1 cannot start (address, data folder,\n"
               "      token), 2 bad flags\n");
}

static void on_signal(int sig)
{
    (void)sig;
    if (running)
        mf_coord_stop(running);
}

int main(int argc, char **argv)
{
    mf_heap_tune();
    struct mf_coord_options o;
    mf_coord_options_init(&o);
    for (int i = 1; i < argc; i++) {
        const char *a = argv[i];
        const char *v = i + 1 < argc ? argv[i + 1] : NULL;
        int takes = 1;
        if (strcmp(a, "--help") == 0 || strcmp(a, "-h") == 0) {
            usage(stdout);
            return 0;
        }
        if (strcmp(a, "--version") == 0) {
            printf("%s (protocol %u.%u)\n", MF_BUILD_ID, MF_PROTO_MAJOR, MF_PROTO_MINOR);
            return 0;
        } else if (strcmp(a, "--verbose") == 0) {
            mf_log_set_level(MF_LOG_DEBUG);
            takes = 0;
        } else if (v == NULL) {
            fprintf(stderr, "metrofarm-coordinator: %s needs a value (or is unknown)\n", a);
            usage(stderr);
            return 2;
        } else if (strcmp(a, "--listen") == 0) {
            o.listen = v;
        } else if (strcmp(a, "--data-dir") == 0) {
            o.data_dir = v;
        } else if (strcmp(a, "--token-file") == 0) {
            o.client_token = v;
        } else if (strcmp(a, "--worker-token-file") == 0) {
            o.worker_token = v;
        } else if (strcmp(a, "--port-file") == 0) {
            o.port_file = v;
        } else if (strcmp(a, "--lease-timeout") == 0) {
            o.lease_timeout = atof(v);
        } else if (strcmp(a, "--max-frame-mib") == 0) {
            o.frame_limit = (size_t)atol(v) << 20;
        } else if (strcmp(a, "--keep-days") == 0) {
            o.keep_days = atof(v);
        } else if (strcmp(a, "--max-film-mib") == 0) {
            o.max_film_bytes = atof(v) * (1u << 20);
        } else if (strcmp(a, "--load-timeout") == 0) {
            o.load_timeout = atof(v);
        } else if (strcmp(a, "--max-queued-mib") == 0) {
            o.max_queued = (size_t)atol(v) << 20;
        } else if (strcmp(a, "--pool-threads") == 0) {
            o.pool_threads = atoi(v);
        } else if (strcmp(a, "--http") == 0) {
            o.http = v;
        } else if (strcmp(a, "--http-port-file") == 0) {
            o.http_port_file = v;
        } else if (strcmp(a, "--http-cert") == 0) {
            o.http_cert = v;
        } else if (strcmp(a, "--http-key") == 0) {
            o.http_key = v;
        } else if (strcmp(a, "--max-running") == 0) {
            o.max_running = atoi(v);
        } else if (strcmp(a, "--checkpoint-interval") == 0) {
            o.checkpoint_interval = atof(v);
        } else if (strcmp(a, "--apply-log") == 0) {
            o.apply_log = v;
        } else {
            fprintf(stderr, "metrofarm-coordinator: unknown option %s\n", a);
            usage(stderr);
            return 2;
        }
        i += takes;
    }
    if (!(o.lease_timeout > 0.05 && o.lease_timeout < 3600) || !(o.load_timeout > 0) ||
        !(o.max_film_bytes >= (1u << 20)) || !(o.keep_days >= 0) || o.frame_limit < (1u << 20) ||
        o.max_queued < (1u << 20) || o.max_running < 1 || o.pool_threads < 0 ||
        !(o.checkpoint_interval == 0 ||
          (o.checkpoint_interval >= 0.1 && o.checkpoint_interval <= 86400))) {
        fprintf(stderr,
                "metrofarm-coordinator: --lease-timeout must be 0.05..3600 s, --load-timeout "
                "above 0, --max-film-mib at least 1, --keep-days at least 0, "
                "--max-frame-mib and --max-queued-mib at least 1, --max-running at least 1, "
                "--checkpoint-interval 0 or 0.1..86400 s\n");
        return 2;
    }
    char why[600];
    struct mf_coord *co;
    if (mf_coord_create(&co, &o, why, sizeof(why)) < 0) {
        fprintf(stderr, "metrofarm-coordinator: %s\n", why);
        return 1;
    }
    running = co;
    /* uv_async_send is async-signal-safe: the handler only asks the loop
     * to stop. */
    mf_stop_signal_install(on_signal);
    mf_coord_run(co);
    mf_coord_destroy(co);
    return 0;
}
