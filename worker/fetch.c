/* Owns w->fetches and w->next_request: the worker's blob requests, each
 * received through net/blob.h, and keeping the cache under
 * --cache-max-mib. */
#include "fetch.h"

#include <errno.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "base/error.h"
#include "base/log.h"
#include "cache.h"
#include "net/blob.h"
#include "session.h"
#include "wjob.h"
#include "wlease.h"

struct fetch {
    uint64_t request;
    uint8_t sha[MF_SHA256_BYTES];
    struct mf_blob blob; /* open from its FetchBegin to its last chunk */
    int begun;
    struct fetch *next;
};

int mf_fetch_have(const struct mf_worker *w, const Metrofarm__V1__FileRef *f)
{
    /* A hit marks the blob used, for --cache-max-mib. */
    return f->sha256.len == MF_SHA256_BYTES && mf_blob_have(w->blob_dir, f->sha256.data, f->size);
}

static int fetching(const struct mf_worker *w, const uint8_t *sha)
{
    for (const struct fetch *f = w->fetches; f; f = f->next)
        if (memcmp(f->sha, sha, MF_SHA256_BYTES) == 0)
            return 1;
    return 0;
}

static size_t in_flight(const struct mf_worker *w)
{
    size_t n = 0;
    for (const struct fetch *f = w->fetches; f; f = f->next)
        n++;
    return n;
}

/* At most MF_BLOB_MAX_SENDS requests are in flight, as many as the
 * coordinator sends at once (it refuses the rest); the others follow as
 * fetches complete (request_more). */
void mf_fetch_request_missing(struct mf_worker *w, const Metrofarm__V1__RenderSetup *rs,
                              size_t from)
{
    size_t n = in_flight(w);
    for (size_t i = from; i < rs->n_files && n < MF_BLOB_MAX_SENDS; i++) {
        const Metrofarm__V1__FileRef *f = rs->files[i];
        if (mf_fetch_have(w, f) || fetching(w, f->sha256.data))
            continue;
        struct fetch *fe = calloc(1, sizeof(*fe));
        if (fe == NULL)
            continue;
        n++;
        fe->request = ++w->next_request;
        memcpy(fe->sha, f->sha256.data, MF_SHA256_BYTES);
        fe->next = w->fetches;
        w->fetches = fe;
        Metrofarm__V1__BlobRequest br = METROFARM__V1__BLOB_REQUEST__INIT;
        br.sha256 = f->sha256;
        br.request = fe->request;
        mf_envelope_t e = METROFARM__V1__ENVELOPE__INIT;
        e.body_case = WIRE(BLOB_REQUEST);
        e.blob_request = &br;
        mf_session_send(w, &e);
    }
}

static struct fetch *find_fetch(struct mf_worker *w, uint64_t request)
{
    for (struct fetch *f = w->fetches; f; f = f->next)
        if (f->request == request)
            return f;
    return NULL;
}

static void drop_fetch(struct mf_worker *w, struct fetch *fe)
{
    for (struct fetch **pf = &w->fetches; *pf; pf = &(*pf)->next)
        if (*pf == fe) {
            *pf = fe->next;
            break;
        }
    mf_blob_close(&fe->blob);
    free(fe);
}

void mf_fetch_on_error(struct mf_worker *w, uint64_t request)
{
    struct fetch *fe = request ? find_fetch(w, request) : NULL;
    if (fe)
        drop_fetch(w, fe);
}

void mf_fetch_drop_all(struct mf_worker *w)
{
    while (w->fetches)
        drop_fetch(w, w->fetches);
}

void mf_fetch_on_begin(struct mf_worker *w, const Metrofarm__V1__FetchBegin *b)
{
    struct fetch *fe = find_fetch(w, b->request);
    if (fe == NULL || fe->begun)
        return;
    char final[MF_BLOB_PATH_MAX];
    mf_blob_path(w->blob_dir, fe->sha, final, sizeof(final));
    fe->begun = 1;
    if (mf_blob_init(&fe->blob, final, fe->sha, b->size, 0666) < 0) {
        mf_log_error("worker: cannot write into %s: %s", w->blob_dir, strerror(errno));
        drop_fetch(w, fe);
    }
}

/* A blob that a lease waiting here names stays in the cache. */
static int blob_wanted(void *user, const char *name)
{
    const struct mf_worker *w = user;
    for (const struct pending *p = w->pending; p; p = p->next)
        for (size_t i = 0; i < p->lease->setup->n_files; i++) {
            char hex[65];
            mf_sha256_hex(p->lease->setup->files[i]->sha256.data, hex);
            if (strcmp(hex, name) == 0)
                return 1;
        }
    return 0;
}

/* A job folder stays while its job is loaded or a lease waits for it. */
static int job_wanted(void *user, const char *job)
{
    struct mf_worker *w = user;
    for (const struct pending *p = w->pending; p; p = p->next)
        if (strcmp(p->lease->setup->job, job) == 0)
            return 1;
    pthread_mutex_lock(&w->lock);
    int loaded = mf_wjob_find(w, job) != NULL;
    pthread_mutex_unlock(&w->lock);
    return loaded;
}

/* --cache-max-mib: the folders of jobs no longer here go (their hard links
 * hold bytes), then the least recently used blobs. A loaded job's scene is
 * in memory; a reload links its files again. */
static void trim_cache(struct mf_worker *w)
{
    if (w->opt.cache_max == 0)
        return;
    char dir[4200];
    snprintf(dir, sizeof(dir), "%s/jobs", w->cache);
    mf_cache_sweep_jobs(dir, job_wanted, w);
    snprintf(dir, sizeof(dir), "%s/blobs", w->cache);
    int n = mf_cache_trim(dir, w->opt.cache_max, blob_wanted, w);
    if (n > 0)
        mf_log_info("worker: removed %d cached scene files (over %llu MiB)", n,
                    (unsigned long long)(w->opt.cache_max >> 20));
}

static void request_more(struct mf_worker *w)
{
    for (const struct pending *p = w->pending; p; p = p->next)
        mf_fetch_request_missing(w, p->lease->setup, p->present);
}

void mf_fetch_on_chunk(struct mf_worker *w, const Metrofarm__V1__BlobChunk *b)
{
    struct fetch *fe = find_fetch(w, b->request);
    if (fe == NULL || !fe->begun)
        return;
    uint64_t at = fe->blob.got;
    int rc = mf_blob_write(&fe->blob, b->offset, b->data.data, b->data.len);
    if (rc == 0)
        return;
    if (rc < 0 && rc != MF_EINVAL) {
        mf_log_error("worker: scene file transfer broke at offset %llu", (unsigned long long)at);
        drop_fetch(w, fe);
        return;
    }
    if (rc == MF_EINVAL)
        mf_log_error("worker: fetched scene file does not match its SHA-256");
    drop_fetch(w, fe);
    trim_cache(w);
    /* A slot is free: the files the waiting leases still miss. Only after
     * a good blob, so that a failure cannot turn into a loop of requests
     * for a blob the coordinator cannot send; a failed blob is asked for
     * again at the next completion, and when every request in flight
     * fails, the rest wait for the lease's next offer. */
    if (rc > 0)
        request_more(w);
    mf_wlease_try_pending(w);
}
