/* The HTTP server (docs/http.md): libmicrohttpd with a thread per
 * connection, answering only from the snapshot the loop publishes
 * (http.h), and the loop's side: the timer that measures the loop's lag
 * and publishes, and the wake-up that carries cancels to the loop.
 *
 * Bounds: at most HTTP_CONNECTIONS connections (HTTP_PER_IP from one
 * address), HTTP_TIMEOUT seconds of silence per connection, HTTP_MEMORY
 * bytes per connection for the request line and headers (a larger header
 * gets 431 from the library), and no request body. */
#include "http.h"
#include "coord_int.h"

#include <errno.h>
#include <jansson.h>
#include <math.h>
#include <microhttpd.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "base/clock.h"
#include "base/error.h"
#include "base/log.h"
#include "http_web.h"

#define HTTP_CONNECTIONS 64
#define HTTP_PER_IP 32
#define HTTP_TIMEOUT 10
#define HTTP_MEMORY (32 * 1024)
#define HTTP_TICK_MS 100
#define HTTP_PUBLISH 0.5 /* seconds between snapshots, at the least */

static enum MHD_Result send_blob(struct MHD_Connection *c, unsigned status, struct http_blob *b,
                                 const char *type)
{
    struct MHD_Response *r = MHD_create_response_from_buffer_with_free_callback_cls(
        b->len, b->data, (MHD_ContentReaderFreeCallback)http_blob_unref, b);
    if (r == NULL) {
        http_blob_unref(b);
        return MHD_NO;
    }
    MHD_add_response_header(r, "Content-Type", type);
    MHD_add_response_header(r, "Cache-Control", "no-store");
    MHD_add_response_header(r, "X-Content-Type-Options", "nosniff");
    enum MHD_Result rc = MHD_queue_response(c, status, r);
    MHD_destroy_response(r);
    return rc;
}

/* An error as {"error": why} (why names what was wrong). */
static enum MHD_Result send_error(struct mf_http *h, struct MHD_Connection *c, unsigned status,
                                  const char *fmt, ...) __attribute__((format(printf, 4, 5)));
static enum MHD_Result send_error(struct mf_http *h, struct MHD_Connection *c, unsigned status,
                                  const char *fmt, ...)
{
    char why[300];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(why, sizeof(why), fmt, ap);
    va_end(ap);
    if (status == MHD_HTTP_BAD_REQUEST || status == MHD_HTTP_CONTENT_TOO_LARGE)
        atomic_fetch_add(&h->co->counters.http_bad_requests, 1);
    json_t *o = json_pack("{s:s, s:i}", "error", why, "status", (int)status);
    struct http_blob *b = http_blob_take(o ? json_dumps(o, JSON_COMPACT) : NULL);
    json_decref(o);
    if (b == NULL)
        return MHD_NO;
    return send_blob(c, status, b, "application/json");
}

/* Constant time in the bytes compared (the length is not secret). */
static int token_equal(const char *a, const char *b)
{
    size_t n = strlen(a), m = strlen(b);
    unsigned char d = n != m;
    for (size_t i = 0; i < n && i < m; i++)
        d |= (unsigned char)(a[i] ^ b[i]);
    return d == 0;
}

static int authorized(const struct mf_http *h, struct MHD_Connection *c)
{
    if (h->token[0] == '\0')
        return 1;
    const char *v = MHD_lookup_connection_value(c, MHD_HEADER_KIND, MHD_HTTP_HEADER_AUTHORIZATION);
    if (v == NULL || strncmp(v, "Bearer ", 7) != 0)
        return 0;
    return token_equal(v + 7, h->token);
}

/* The view of job id in the published snapshot, with a reference to the
 * blob asked for (json or png); NULL when there is no such job. */
static struct http_blob *job_blob(struct mf_http *h, const char *id, int png, char *path,
                                  size_t path_len)
{
    struct http_blob *b = NULL;
    pthread_mutex_lock(&h->lock);
    for (size_t i = 0; i < h->snap.job_count; i++) {
        struct http_job_view *v = &h->snap.job[i];
        if (strcmp(v->id, id) != 0)
            continue;
        b = http_blob_ref(png ? v->png : v->json);
        if (path)
            snprintf(path, path_len, "%s", v->png_path);
        break;
    }
    pthread_mutex_unlock(&h->lock);
    return b;
}

static int job_known(struct mf_http *h, const char *id, int *ended)
{
    int found = 0;
    pthread_mutex_lock(&h->lock);
    for (size_t i = 0; i < h->snap.job_count && !found; i++)
        if (strcmp(h->snap.job[i].id, id) == 0) {
            found = 1;
            *ended = h->snap.job[i].ended;
        }
    pthread_mutex_unlock(&h->lock);
    return found;
}

/* A finished job's result.png, read on this thread (its path came with
 * the snapshot; the loop does not write it again). */
static struct http_blob *read_png(const char *path)
{
    FILE *f = path[0] ? fopen(path, "rb") : NULL;
    if (f == NULL)
        return NULL;
    struct http_blob *b = NULL;
    if (fseek(f, 0, SEEK_END) == 0) {
        long n = ftell(f);
        if (n > 0 && n < (1L << 30) && fseek(f, 0, SEEK_SET) == 0 &&
            (b = http_blob_new(NULL, (size_t)n)) != NULL &&
            fread(b->data, 1, (size_t)n, f) != (size_t)n) {
            http_blob_unref(b);
            b = NULL;
        }
    }
    fclose(f);
    return b;
}

/* Queues a cancel for the loop; 202, as the loop does it a moment later. */
static enum MHD_Result post_cancel(struct mf_http *h, struct MHD_Connection *c, const char *id)
{
    int ended = 0;
    if (!job_known(h, id, &ended))
        return send_error(h, c, MHD_HTTP_NOT_FOUND, "no job '%s'", id);
    if (ended)
        return send_error(h, c, MHD_HTTP_CONFLICT, "job %s has already ended", id);
    pthread_mutex_lock(&h->lock);
    int queued = h->cancel_count < HTTP_CANCEL_QUEUE;
    if (queued)
        snprintf(h->cancel[h->cancel_count++], sizeof(h->cancel[0]), "%s", id);
    pthread_mutex_unlock(&h->lock);
    if (!queued)
        return send_error(h, c, MHD_HTTP_SERVICE_UNAVAILABLE, "too many cancels at once");
    uv_async_send(&h->wake);
    json_t *o = json_pack("{s:s, s:s}", "job", id, "cancel", "requested");
    struct http_blob *b = http_blob_take(json_dumps(o, JSON_COMPACT));
    json_decref(o);
    return b ? send_blob(c, MHD_HTTP_ACCEPTED, b, "application/json") : MHD_NO;
}

static int valid_id(const char *s, size_t n)
{
    if (n == 0 || n >= 40)
        return 0;
    for (size_t i = 0; i < n; i++)
        if (!(s[i] == '-' || s[i] == '_' || (s[i] >= '0' && s[i] <= '9') ||
              (s[i] >= 'a' && s[i] <= 'z') || (s[i] >= 'A' && s[i] <= 'Z')))
            return 0;
    return 1;
}

/* /api/v1/jobs/ID[/image.png|/events|/cancel] */
static enum MHD_Result route_job(struct mf_http *h, struct MHD_Connection *c, const char *rest,
                                 int get)
{
    const char *slash = strchr(rest, '/');
    size_t n = slash ? (size_t)(slash - rest) : strlen(rest);
    if (!valid_id(rest, n))
        return send_error(h, c, MHD_HTTP_BAD_REQUEST,
                          "a job id is 1 to 39 letters, digits, '-' or '_'");
    char id[40], path[4200] = "";
    memcpy(id, rest, n);
    id[n] = '\0';
    const char *what = slash ? slash + 1 : "";
    if (strcmp(what, "cancel") == 0)
        return get ? send_error(h, c, MHD_HTTP_METHOD_NOT_ALLOWED, "cancel takes POST")
                   : post_cancel(h, c, id);
    if (!get)
        return send_error(h, c, MHD_HTTP_METHOD_NOT_ALLOWED, "%s takes GET",
                          what[0] ? what : "a job");
    if (strcmp(what, "") == 0 || strcmp(what, "image.png") == 0) {
        int png = what[0] != '\0';
        struct http_blob *b = job_blob(h, id, png, path, sizeof(path));
        if (b == NULL && png && path[0])
            b = read_png(path);
        int ended;
        if (b == NULL)
            return job_known(h, id, &ended)
                       ? send_error(h, c, MHD_HTTP_NOT_FOUND, "job %s has no image yet", id)
                       : send_error(h, c, MHD_HTTP_NOT_FOUND, "no job '%s'", id);
        return send_blob(c, MHD_HTTP_OK, b, png ? "image/png" : "application/json");
    }
    if (strcmp(what, "events") == 0) {
        int ended;
        if (!job_known(h, id, &ended))
            return send_error(h, c, MHD_HTTP_NOT_FOUND, "no job '%s'", id);
        return (enum MHD_Result)http_events_send(h, c, id);
    }
    return send_error(h, c, MHD_HTTP_NOT_FOUND,
                      "no route %s under a job: its JSON, image.png, events or cancel", what);
}

static enum MHD_Result send_snapshot_part(struct mf_http *h, struct MHD_Connection *c,
                                          struct http_blob *const *part, const char *type)
{
    pthread_mutex_lock(&h->lock);
    struct http_blob *b = http_blob_ref(*part);
    pthread_mutex_unlock(&h->lock);
    if (b == NULL)
        return send_error(h, c, MHD_HTTP_SERVICE_UNAVAILABLE, "starting: no snapshot yet");
    return send_blob(c, MHD_HTTP_OK, b, type);
}

static enum MHD_Result on_request(void *cls, struct MHD_Connection *c, const char *url,
                                  const char *method, const char *version, const char *upload,
                                  size_t *upload_size, void **con_cls)
{
    (void)version;
    (void)upload;
    struct mf_http *h = cls;
    /* No route takes a body: one is refused before it is read. Otherwise
     * the answer waits for the library's second call, so that the
     * connection can be kept alive. */
    static int headers_seen;
    if (*con_cls == NULL) {
        const char *len = MHD_lookup_connection_value(c, MHD_HEADER_KIND, "Content-Length");
        if (MHD_lookup_connection_value(c, MHD_HEADER_KIND, "Transfer-Encoding") ||
            (len && strtoull(len, NULL, 10) > 0))
            return send_error(h, c, MHD_HTTP_CONTENT_TOO_LARGE, "no request takes a body");
        *con_cls = &headers_seen;
        return MHD_YES;
    }
    if (*upload_size != 0)
        return MHD_NO; /* a body that its headers did not announce */
    atomic_fetch_add(&h->co->counters.http_requests, 1);
    int get = strcmp(method, "GET") == 0 || strcmp(method, "HEAD") == 0;
    int post = strcmp(method, "POST") == 0;
    if (!get && !post)
        return send_error(h, c, MHD_HTTP_METHOD_NOT_ALLOWED, "method %s: GET or POST", method);
    /* The dashboard's files hold no data: they load without the token
     * and ask for it when the API answers 401. */
    const struct http_web_file *f = get ? http_web_find(url) : NULL;
    if (f) {
        struct MHD_Response *r =
            MHD_create_response_from_buffer(f->len, (void *)f->data, MHD_RESPMEM_PERSISTENT);
        if (r == NULL)
            return MHD_NO;
        MHD_add_response_header(r, "Content-Type", f->type);
        MHD_add_response_header(r, "Content-Security-Policy",
                                "default-src 'self'; img-src 'self' blob:");
        enum MHD_Result rc = MHD_queue_response(c, MHD_HTTP_OK, r);
        MHD_destroy_response(r);
        return rc;
    }
    if (!authorized(h, c)) {
        atomic_fetch_add(&h->co->counters.http_auth_failures, 1);
        return send_error(h, c, MHD_HTTP_UNAUTHORIZED,
                          "this coordinator needs 'Authorization: Bearer <client token>'");
    }
    if (strncmp(url, "/api/v1/jobs/", 13) == 0)
        return route_job(h, c, url + 13, get);
    struct http_blob *const *part = strcmp(url, "/api/v1/jobs") == 0      ? &h->snap.jobs
                                    : strcmp(url, "/api/v1/workers") == 0 ? &h->snap.workers
                                    : strcmp(url, "/metrics") == 0        ? &h->snap.metrics
                                                                          : NULL;
    if (part == NULL)
        return send_error(h, c, MHD_HTTP_NOT_FOUND,
                          "no route %s (see /api/v1/jobs, /api/v1/workers, /metrics)", url);
    if (!get)
        return send_error(h, c, MHD_HTTP_METHOD_NOT_ALLOWED, "%s takes GET", url);
    return send_snapshot_part(h, c, part,
                              part == &h->snap.metrics ? "text/plain; version=0.0.4; charset=utf-8"
                                                       : "application/json");
}

static void publish(struct mf_http *h)
{
    struct http_snapshot next, old;
    if (http_snapshot_build(h, &next) < 0)
        mf_log_warn("coordinator: the HTTP snapshot is partial (no memory)");
    pthread_mutex_lock(&h->lock);
    old = h->snap;
    next.generation = old.generation + 1;
    h->snap = next;
    pthread_cond_broadcast(&h->published);
    pthread_mutex_unlock(&h->lock);
    http_snapshot_clear(&old);
}

static void on_http_timer(uv_timer_t *t)
{
    struct mf_http *h = t->data;
    double now = mf_clock_now();
    http_metrics_lag(h->co, h->timer_due, now);
    h->timer_due = now + HTTP_TICK_MS / 1000.0;
    if (now >= h->next_publish) {
        publish(h);
        /* Never more than ~5 % of the loop's time. */
        h->next_publish = now + fmax(HTTP_PUBLISH, 20.0 * (mf_clock_now() - now));
    }
}

static void on_http_wake(uv_async_t *a)
{
    struct mf_http *h = a->data;
    char ids[HTTP_CANCEL_QUEUE][40];
    pthread_mutex_lock(&h->lock);
    int n = h->cancel_count;
    memcpy(ids, h->cancel, sizeof(ids[0]) * (size_t)n);
    h->cancel_count = 0;
    pthread_mutex_unlock(&h->lock);
    for (int i = 0; i < n; i++) {
        struct job *j = query_find_job(h->co, ids[i]);
        if (j && j->state < JOB_DONE) {
            mf_log_info("coordinator: job %s cancelled over HTTP", j->id);
            query_cancel_job(j);
        }
    }
    if (n)
        publish(h);
}

static void write_port_file(const char *path, int port)
{
    char tmp[4200];
    snprintf(tmp, sizeof(tmp), "%s.tmp", path);
    FILE *f = fopen(tmp, "w");
    if (f == NULL || fprintf(f, "%d\n", port) < 0 || fclose(f) != 0 || rename(tmp, path) != 0)
        mf_log_warn("coordinator: cannot write the HTTP port file %s", path);
}

/* A PEM file's text (malloc'd), or NULL with a reason in why. */
static char *read_pem(const char *path, const char *what, char *why, size_t why_len)
{
    FILE *f = fopen(path, "rb");
    char *text = NULL;
    long n = -1;
    if (f && fseek(f, 0, SEEK_END) == 0 && (n = ftell(f)) > 0 && n < (1L << 20) &&
        fseek(f, 0, SEEK_SET) == 0 && (text = calloc(1, (size_t)n + 1)) != NULL &&
        fread(text, 1, (size_t)n, f) != (size_t)n) {
        free(text);
        text = NULL;
    }
    if (f)
        fclose(f);
    if (text == NULL || strstr(text, "-----BEGIN") == NULL) {
        snprintf(why, why_len, "%s %s: cannot read a PEM file of under 1 MiB", what, path);
        free(text);
        return NULL;
    }
    return text;
}

/* --http-cert and --http-key: both or neither. */
static int load_tls(struct mf_http *h, const struct mf_coord_options *o, char *why, size_t why_len)
{
    if (!o->http_cert != !o->http_key) {
        snprintf(why, why_len, "--http-cert and --http-key go together");
        return MF_EINVAL;
    }
    if (!o->http_cert)
        return 0;
    if ((h->tls_cert = read_pem(o->http_cert, "--http-cert", why, why_len)) == NULL ||
        (h->tls_key = read_pem(o->http_key, "--http-key", why, why_len)) == NULL)
        return MF_EINVAL;
    return 0;
}

static void http_free(struct mf_http *h)
{
    http_snapshot_clear(&h->snap);
    http_cache_clear(h);
    pthread_cond_destroy(&h->published);
    pthread_mutex_destroy(&h->lock);
    free(h->tls_cert);
    free(h->tls_key);
    free(h);
}

int http_start(struct mf_coord *co, char *why, size_t why_len)
{
    struct sockaddr_storage addr;
    int rc = mf_net_resolve(co->opt.http, &addr, why, why_len);
    if (rc < 0)
        return rc;
    int loopback = mf_net_is_loopback((struct sockaddr *)&addr);
    /* Off loopback the bearer token must not cross the network in clear:
     * HTTPS and a token, or loopback behind a TLS proxy. */
    if (!loopback && (co->client_token[0] == '\0' || co->opt.http_cert == NULL)) {
        snprintf(why, why_len,
                 "--http %s (not loopback) needs a client token (--token-file) and HTTPS "
                 "(--http-cert and --http-key); or serve loopback behind a TLS proxy",
                 co->opt.http);
        return MF_EINVAL;
    }
    struct mf_http *h = calloc(1, sizeof(*h));
    if (h == NULL)
        return MF_ENOMEM;
    h->co = co;
    snprintf(h->token, sizeof(h->token), "%s", co->client_token);
    pthread_mutex_init(&h->lock, NULL);
    pthread_cond_init(&h->published, NULL);
    if ((rc = load_tls(h, &co->opt, why, why_len)) < 0) {
        http_free(h);
        return rc;
    }
    unsigned flags = MHD_USE_THREAD_PER_CONNECTION | MHD_USE_INTERNAL_POLLING_THREAD |
                     MHD_USE_POLL | MHD_USE_ERROR_LOG | MHD_USE_ITC;
    if (addr.ss_family == AF_INET6)
        flags |= MHD_USE_IPv6;
    struct MHD_OptionItem tls[3] = {{MHD_OPTION_END, 0, NULL}};
    if (h->tls_cert) {
        flags |= MHD_USE_TLS;
        tls[0] = (struct MHD_OptionItem){MHD_OPTION_HTTPS_MEM_CERT, 0, h->tls_cert};
        tls[1] = (struct MHD_OptionItem){MHD_OPTION_HTTPS_MEM_KEY, 0, h->tls_key};
        tls[2] = (struct MHD_OptionItem){MHD_OPTION_END, 0, NULL};
    }
    h->mhd = MHD_start_daemon(
        flags, 0, NULL, NULL, on_request, h, MHD_OPTION_ARRAY, tls, MHD_OPTION_SOCK_ADDR,
        (struct sockaddr *)&addr, MHD_OPTION_CONNECTION_LIMIT, (unsigned)HTTP_CONNECTIONS,
        MHD_OPTION_PER_IP_CONNECTION_LIMIT, (unsigned)HTTP_PER_IP, MHD_OPTION_CONNECTION_TIMEOUT,
        (unsigned)HTTP_TIMEOUT, MHD_OPTION_CONNECTION_MEMORY_LIMIT, (size_t)HTTP_MEMORY,
        MHD_OPTION_END);
    if (h->mhd == NULL) {
        snprintf(why, why_len, "cannot serve HTTP%s on %s: %s", h->tls_cert ? "S" : "",
                 co->opt.http, h->tls_cert ? "is the key the certificate's?" : strerror(errno));
        http_free(h);
        return MF_EIO;
    }
    const union MHD_DaemonInfo *info = MHD_get_daemon_info(h->mhd, MHD_DAEMON_INFO_BIND_PORT);
    h->port = info ? info->port : 0;
    uv_async_init(&co->loop, &h->wake, on_http_wake);
    h->wake.data = h;
    uv_timer_init(&co->loop, &h->timer);
    h->timer.data = h;
    h->timer_due = mf_clock_now() + HTTP_TICK_MS / 1000.0;
    uv_timer_start(&h->timer, on_http_timer, HTTP_TICK_MS, HTTP_TICK_MS);
    co->http = h;
    publish(h);
    if (co->opt.http_port_file)
        write_port_file(co->opt.http_port_file, h->port);
    mf_log_info("coordinator: dashboard and API on http%s://%s (port %d)%s", h->tls_cert ? "s" : "",
                co->opt.http, h->port, h->token[0] ? ", bearer token required" : "");
    return 0;
}

static void on_http_closed(uv_handle_t *handle)
{
    struct mf_http *h = handle->data;
    /* Two handles close, in an order libuv does not promise: the last
     * one's callback frees. */
    if (--h->open_handles == 0)
        http_free(h);
}

void http_stop(struct mf_coord *co)
{
    struct mf_http *h = co->http;
    if (h == NULL)
        return;
    pthread_mutex_lock(&h->lock);
    h->stopping = 1;
    pthread_cond_broadcast(&h->published);
    pthread_mutex_unlock(&h->lock);
    MHD_stop_daemon(h->mhd); /* joins every connection's thread */
    co->http = NULL;
    h->open_handles = 2;
    uv_close((uv_handle_t *)&h->timer, on_http_closed);
    uv_close((uv_handle_t *)&h->wake, on_http_closed);
}
