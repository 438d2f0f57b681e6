/* /metrics: the coordinator's counters in Prometheus's text exposition
 * format 0.0.4 (one "# HELP" and "# TYPE" line per family, then its
 * samples), written on the loop into a growing buffer. The lease and
 * delta counters are the sums of the jobs' own (struct mf_sched_counts),
 * which a job keeps after it ends; a job removed by --keep-days takes its
 * share with it, so those counters can fall then (Prometheus reads that
 * as a counter reset). */
#include "coord_int.h"
#include "http.h"

#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

/* The upper bounds (seconds) of the loop-lag buckets: the 100-ms timer
 * firing late by more than a few milliseconds means something held the
 * loop (a statistics update, a large merge). */
static const double lag_bounds[COORD_LAG_BUCKETS] = {0.001, 0.0025, 0.005, 0.01,
                                                     0.025, 0.05,   0.1,   0.5};

struct text {
    char *buf;
    size_t len, cap;
    int failed;
};

static void put(struct text *t, const char *fmt, ...) __attribute__((format(printf, 2, 3)));
static void put(struct text *t, const char *fmt, ...)
{
    for (int tries = 0; tries < 2 && !t->failed; tries++) {
        va_list ap;
        va_start(ap, fmt);
        int n = vsnprintf(t->buf ? t->buf + t->len : NULL, t->buf ? t->cap - t->len : 0, fmt, ap);
        va_end(ap);
        if (n < 0) {
            t->failed = 1;
            return;
        }
        if (t->buf && t->len + (size_t)n < t->cap) {
            t->len += (size_t)n;
            return;
        }
        size_t cap = (t->cap ? 2 * t->cap : 8192) + (size_t)n + 1;
        char *b = realloc(t->buf, cap);
        if (b == NULL) {
            t->failed = 1;
            return;
        }
        t->buf = b;
        t->cap = cap;
    }
}

static void family(struct text *t, const char *name, const char *type, const char *help)
{
    put(t, "# HELP %s %s\n# TYPE %s %s\n", name, help, name, type);
}

/* A label value with its backslashes, quotes and newlines escaped. */
static void escape(char *out, size_t n, const char *v)
{
    size_t k = 0;
    for (; *v && k + 3 < n; v++) {
        if (*v == '\\' || *v == '"' || *v == '\n') {
            out[k++] = '\\';
            out[k++] = *v == '\n' ? 'n' : *v;
        } else {
            out[k++] = *v;
        }
    }
    out[k] = '\0';
}

static void jobs(struct text *t, const struct mf_coord *co)
{
    static const char *const names[] = {"queued", "pool", "running", "done", "failed", "cancelled"};
    size_t by_state[6] = {0};
    for (size_t i = 0; i < co->job_count; i++)
        if ((int)co->jobs[i]->state >= 0 && co->jobs[i]->state < 6)
            by_state[co->jobs[i]->state]++;
    family(t, "metrofarm_jobs", "gauge", "Jobs the coordinator holds, by state.");
    for (int s = 0; s < 6; s++)
        put(t, "metrofarm_jobs{state=\"%s\"} %zu\n", names[s], by_state[s]);
}

static void leases_and_deltas(struct text *t, const struct mf_coord *co)
{
    struct mf_sched_counts sum = {0};
    for (size_t i = 0; i < co->job_count; i++) {
        const struct mf_sched_counts *c = &co->jobs[i]->sj.counts;
        sum.issued += c->issued;
        sum.reissued += c->reissued;
        sum.moved += c->moved;
        sum.split += c->split;
        sum.refused += c->refused;
        sum.applied += c->applied;
        sum.duplicates += c->duplicates;
        sum.stale += c->stale;
        sum.malformed += c->malformed;
        sum.unknown += c->unknown;
        sum.implausible += c->implausible;
    }
    family(t, "metrofarm_leases_total", "counter",
           "Leases by event: issued, re-issued after expiry, moved to a joining worker, split, "
           "handed back unrendered.");
    put(t,
        "metrofarm_leases_total{event=\"issued\"} %llu\n"
        "metrofarm_leases_total{event=\"reissued\"} %llu\n"
        "metrofarm_leases_total{event=\"moved\"} %llu\n"
        "metrofarm_leases_total{event=\"split\"} %llu\n"
        "metrofarm_leases_total{event=\"refused\"} %llu\n",
        (unsigned long long)sum.issued, (unsigned long long)sum.reissued,
        (unsigned long long)sum.moved, (unsigned long long)sum.split,
        (unsigned long long)sum.refused);
    family(t, "metrofarm_deltas_total", "counter", "Film deltas by what the merge did with them.");
    put(t,
        "metrofarm_deltas_total{result=\"applied\"} %llu\n"
        "metrofarm_deltas_total{result=\"duplicate\"} %llu\n"
        "metrofarm_deltas_total{result=\"stale\"} %llu\n"
        "metrofarm_deltas_total{result=\"malformed\"} %llu\n"
        "metrofarm_deltas_total{result=\"unknown\"} %llu\n"
        "metrofarm_deltas_total{result=\"implausible\"} %llu\n",
        (unsigned long long)sum.applied, (unsigned long long)sum.duplicates,
        (unsigned long long)sum.stale, (unsigned long long)sum.malformed,
        (unsigned long long)sum.unknown, (unsigned long long)sum.implausible);
}

static void connections(struct text *t, const struct mf_coord *co)
{
    uint64_t in = co->counters.bytes_in, out = co->counters.bytes_out;
    int workers = 0, clients = 0;
    for (const struct peer *p = co->peers; p; p = p->next) {
        in += p->conn->bytes_in;
        out += p->conn->bytes_out;
        workers += p->state == PEER_READY && p->role == METROFARM__V1__ROLE__ROLE_WORKER;
        clients += p->state == PEER_READY && p->role != METROFARM__V1__ROLE__ROLE_WORKER;
    }
    family(t, "metrofarm_received_bytes_total", "counter",
           "Bytes read from the farm's connections (workers and clients; not HTTP).");
    put(t, "metrofarm_received_bytes_total %llu\n", (unsigned long long)in);
    family(t, "metrofarm_sent_bytes_total", "counter", "Bytes written to the farm's connections.");
    put(t, "metrofarm_sent_bytes_total %llu\n", (unsigned long long)out);
    family(t, "metrofarm_connections", "gauge", "Authenticated connections, by role.");
    put(t, "metrofarm_connections{role=\"worker\"} %d\nmetrofarm_connections{role=\"client\"} %d\n",
        workers, clients);
    family(t, "metrofarm_worker_mutations_per_second", "gauge",
           "Each connected worker's mutations per second, smoothed over the last seconds.");
    for (const struct peer *p = co->peers; p; p = p->next) {
        if (p->state != PEER_READY || p->role != METROFARM__V1__ROLE__ROLE_WORKER)
            continue;
        char name[160];
        escape(name, sizeof(name), p->name);
        put(t, "metrofarm_worker_mutations_per_second{worker=\"%s\",id=\"%d\"} %.6g\n", name,
            p->worker_id, p->rate);
    }
}

static void refusals(struct text *t, const struct mf_coord *co)
{
    const struct coord_counters *c = &co->counters;
    family(t, "metrofarm_refusals_total", "counter",
           "What was refused, by reason (each logged once where it happened).");
    put(t,
        "metrofarm_refusals_total{reason=\"malformed_frame\"} %llu\n"
        "metrofarm_refusals_total{reason=\"connection_refused\"} %llu\n"
        "metrofarm_refusals_total{reason=\"bad_request\"} %llu\n"
        "metrofarm_refusals_total{reason=\"http_bad_request\"} %llu\n",
        (unsigned long long)co->bad_frames, (unsigned long long)co->refused_connections,
        (unsigned long long)co->bad_requests,
        (unsigned long long)atomic_load(&c->http_bad_requests));
    family(t, "metrofarm_authentication_failures_total", "counter",
           "Failed authentications, on the farm's port and on the HTTP port.");
    put(t,
        "metrofarm_authentication_failures_total{port=\"farm\"} %llu\n"
        "metrofarm_authentication_failures_total{port=\"http\"} %llu\n",
        (unsigned long long)co->auth_failures,
        (unsigned long long)atomic_load(&c->http_auth_failures));
    family(t, "metrofarm_http_requests_total", "counter", "HTTP requests answered.");
    put(t, "metrofarm_http_requests_total %llu\n",
        (unsigned long long)atomic_load(&c->http_requests));
}

static void lag(struct text *t, const struct mf_coord *co)
{
    const struct coord_counters *c = &co->counters;
    family(t, "metrofarm_event_loop_lag_seconds", "histogram",
           "How late a 100-ms timer on the coordinator's loop fires.");
    uint64_t cum = 0;
    for (int i = 0; i < COORD_LAG_BUCKETS; i++) {
        cum += c->lag_bucket[i];
        put(t, "metrofarm_event_loop_lag_seconds_bucket{le=\"%g\"} %llu\n", lag_bounds[i],
            (unsigned long long)cum);
    }
    put(t,
        "metrofarm_event_loop_lag_seconds_bucket{le=\"+Inf\"} %llu\n"
        "metrofarm_event_loop_lag_seconds_sum %.9g\n"
        "metrofarm_event_loop_lag_seconds_count %llu\n",
        (unsigned long long)c->lag_count, c->lag_sum, (unsigned long long)c->lag_count);
}

char *http_metrics_text(struct mf_coord *co)
{
    struct text t = {0};
    jobs(&t, co);
    leases_and_deltas(&t, co);
    connections(&t, co);
    refusals(&t, co);
    lag(&t, co);
    if (t.failed) {
        free(t.buf);
        return NULL;
    }
    return t.buf;
}

void http_metrics_lag(struct mf_coord *co, double due, double now)
{
    struct coord_counters *c = &co->counters;
    double late = now > due ? now - due : 0.0;
    int b = 0;
    while (b < COORD_LAG_BUCKETS && late > lag_bounds[b])
        b++;
    c->lag_bucket[b]++;
    c->lag_count++;
    c->lag_sum += late;
}
