/* metrofarm-worker: renders leased chains for a coordinator
 * (docs/operations.md). SIGTERM or SIGINT: last deltas, leases returned,
 * exit 0. */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "base/heap.h"
#include "base/log.h"
#include "base/stop_signal.h"
#include "net/frame.h"
#include "worker.h"

static struct mf_worker *running;

static void on_signal(int sig)
{
    (void)sig;
    if (running)
        mf_worker_stop(running);
}

static void usage(FILE *f)
{
    fprintf(f, "usage: metrofarm-worker --coordinator HOST:PORT [options]\n"
               "  --threads N        render threads (default: one per core)\n"
               "  --token-file F     worker token (needed when the coordinator has one)\n"
               "  --tls              TLS even to a loopback coordinator (always used off "
               "loopback)\n"
               "  --name NAME        shown in 'metrofarm workers' (default host-pid)\n"
               "  --cache-dir DIR    scene cache (default ~/.cache/metrofarm)\n"
               "  --cache-max-mib N  keep the cached scene files under N MiB (0: no limit)\n"
               "  --delta-seconds S  time between film deltas (default 1)\n"
               "  --delta-part-kib N a film delta's tiles per frame (default: a quarter of the "
               "frame limit)\n"
               "  --delta-compression auto|on|off\n"
               "                     zstd on the film deltas (default auto: off to a loopback "
               "coordinator)\n"
               "  --verbose          log debug messages\n"
               "  --version          print the version and protocol version\n"
               "  -h, --help         this text\n"
               "environment: $METROFARM_COORDINATOR stands in for --coordinator\n"
               "exit: 0 stopped by SIGTERM or SIGINT, 1 cannot start (address, token), 2 bad "
               "flags\n");
}

int main(int argc, char **argv)
{
    mf_heap_tune();
    struct mf_worker_options o;
    mf_worker_options_init(&o);
    const char *env = getenv("METROFARM_COORDINATOR");
    if (env && env[0])
        o.coordinator = env;
    for (int i = 1; i < argc; i++) {
        const char *a = argv[i], *v = i + 1 < argc ? argv[i + 1] : NULL;
        if (strcmp(a, "--help") == 0 || strcmp(a, "-h") == 0) {
            usage(stdout);
            return 0;
        }
        if (strcmp(a, "--version") == 0) {
            printf("%s (protocol %u.%u)\n", MF_BUILD_ID, MF_PROTO_MAJOR, MF_PROTO_MINOR);
            return 0;
        }
        if (strcmp(a, "--verbose") == 0) {
            mf_log_set_level(MF_LOG_DEBUG);
            continue;
        }
        if (strcmp(a, "--tls") == 0) {
            o.tls = 1;
            continue;
        }
        if (v == NULL) {
            fprintf(stderr, "metrofarm-worker: %s needs a value (or is unknown)\n", a);
            return 2;
        }
        i++;
        if (strcmp(a, "--coordinator") == 0)
            o.coordinator = v;
        else if (strcmp(a, "--threads") == 0)
            o.threads = atoi(v);
        else if (strcmp(a, "--token-file") == 0)
            o.token_file = v;
        else if (strcmp(a, "--name") == 0)
            o.name = v;
        else if (strcmp(a, "--cache-dir") == 0)
            o.cache_dir = v;
        else if (strcmp(a, "--cache-max-mib") == 0)
            o.cache_max = (uint64_t)strtoull(v, NULL, 10) << 20;
        else if (strcmp(a, "--delta-seconds") == 0)
            o.delta_seconds = atof(v);
        else if (strcmp(a, "--delta-part-kib") == 0)
            o.delta_part_bytes = (size_t)strtoull(v, NULL, 10) << 10;
        else if (strcmp(a, "--delta-compression") == 0) {
            static const char *const modes[] = {"auto", "on", "off"};
            int k = 0;
            while (k < 3 && strcmp(v, modes[k]) != 0)
                k++;
            if (k == 3) {
                fprintf(stderr,
                        "metrofarm-worker: --delta-compression: expected auto, on or "
                        "off, got '%s'\n",
                        v);
                return 2;
            }
            o.delta_compression = k;
        } else {
            fprintf(stderr, "metrofarm-worker: unknown option %s\n", a);
            usage(stderr);
            return 2;
        }
    }
    if (o.threads < 0 || o.threads > 1024 || !(o.delta_seconds >= 0.01 && o.delta_seconds <= 600)) {
        fprintf(stderr, "metrofarm-worker: --threads must be 0..1024 and --delta-seconds "
                        "0.01..600\n");
        return 2;
    }
    char why[600];
    struct mf_worker *w;
    if (mf_worker_create(&w, &o, why, sizeof(why)) < 0) {
        fprintf(stderr, "metrofarm-worker: %s\n", why);
        return 1;
    }
    running = w;
    mf_stop_signal_install(on_signal);
    int rc = mf_worker_run(w);
    running = NULL;
    mf_worker_destroy(w);
    return rc == 0 ? 0 : 1;
}
