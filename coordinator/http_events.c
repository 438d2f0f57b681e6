/* Server-Sent Events for one job (GET /api/v1/jobs/ID/events, http.h):
 * the stream's reader runs on its connection's thread and waits on the
 * published snapshot's generation, so it sees nothing but snapshots. */
#include "http.h"

#include <errno.h>
#include <microhttpd.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#define HTTP_SSE_KEEPALIVE 5 /* seconds an event stream waits before a comment */

/* Server-Sent Events: the job's JSON as an event each time the loop
 * publishes, a comment every HTTP_SSE_KEEPALIVE seconds otherwise, and
 * the end of the stream once the job has ended (after its last state). */
struct sse {
    struct mf_http *h;
    char id[40];
    uint64_t generation;
    int ended;
    char *pending;
    size_t len, sent;
};

static void sse_next(struct sse *s)
{
    struct mf_http *h = s->h;
    struct timespec until;
    clock_gettime(CLOCK_REALTIME, &until);
    until.tv_sec += HTTP_SSE_KEEPALIVE;
    pthread_mutex_lock(&h->lock);
    int rc = 0;
    while (!h->stopping && h->snap.generation == s->generation && rc != ETIMEDOUT)
        rc = pthread_cond_timedwait(&h->published, &h->lock, &until);
    const char *json = NULL;
    if (h->stopping) {
        s->ended = 1;
    } else if (h->snap.generation != s->generation) {
        s->generation = h->snap.generation;
        s->ended = 1; /* unless the job is still there */
        for (size_t i = 0; i < h->snap.job_count; i++)
            if (strcmp(h->snap.job[i].id, s->id) == 0) {
                json = h->snap.job[i].json ? h->snap.job[i].json->data : "{}";
                s->ended = h->snap.job[i].ended;
            }
    }
    free(s->pending);
    s->pending = NULL;
    s->sent = s->len = 0;
    size_t n = json ? strlen(json) + 16 : 32;
    if (!h->stopping && (s->pending = malloc(n)) != NULL)
        s->len = (size_t)snprintf(s->pending, n, json ? "data: %s\n\n" : ": waiting\n\n", json);
    pthread_mutex_unlock(&h->lock);
}

static ssize_t on_sse_read(void *cls, uint64_t pos, char *buf, size_t max)
{
    (void)pos;
    struct sse *s = cls;
    if (s->sent == s->len) {
        if (s->ended)
            return MHD_CONTENT_READER_END_OF_STREAM;
        sse_next(s);
        if (s->pending == NULL)
            return MHD_CONTENT_READER_END_OF_STREAM;
    }
    size_t n = s->len - s->sent < max ? s->len - s->sent : max;
    memcpy(buf, s->pending + s->sent, n);
    s->sent += n;
    return (ssize_t)n;
}

static void on_sse_free(void *cls)
{
    struct sse *s = cls;
    free(s->pending);
    free(s);
}

int http_events_send(struct mf_http *h, struct MHD_Connection *c, const char *id)
{
    struct sse *s = calloc(1, sizeof(*s));
    if (s == NULL)
        return MHD_NO;
    s->h = h;
    snprintf(s->id, sizeof(s->id), "%s", id);
    struct MHD_Response *r =
        MHD_create_response_from_callback(MHD_SIZE_UNKNOWN, 64 * 1024, on_sse_read, s, on_sse_free);
    if (r == NULL) {
        free(s);
        return MHD_NO;
    }
    MHD_add_response_header(r, "Content-Type", "text/event-stream");
    MHD_add_response_header(r, "Cache-Control", "no-store");
    enum MHD_Result rc = MHD_queue_response(c, MHD_HTTP_OK, r);
    MHD_destroy_response(r);
    return rc;
}
