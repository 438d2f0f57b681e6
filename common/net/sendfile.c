#include "net/sendfile.h"

#include <stdio.h>
#include <stdlib.h>

#include "base/error.h"
#include "net/auth.h"

struct mf_sendfile {
    FILE *f;
    uint8_t sha[MF_SHA256_BYTES];
    uint64_t size, off, request;
    struct mf_sendfile *next;
};

static void pop(struct mf_sendfile_queue *q)
{
    struct mf_sendfile *s = q->head;
    q->head = s->next;
    q->count--;
    fclose(s->f);
    free(s);
}

void mf_sendfile_pump(struct mf_sendfile_queue *q, struct mf_conn *c)
{
    uint8_t *buf = NULL;
    while (q->head && !c->closing && !c->failed && c->queued < 2 * MF_CHUNK_BYTES) {
        struct mf_sendfile *s = q->head;
        if (buf == NULL && (buf = malloc(MF_CHUNK_BYTES)) == NULL)
            break;
        size_t n = fread(buf, 1, MF_CHUNK_BYTES, s->f);
        Metrofarm__V1__BlobChunk ch = METROFARM__V1__BLOB_CHUNK__INIT;
        ch.sha256.data = s->sha;
        ch.sha256.len = MF_SHA256_BYTES;
        ch.size = s->size;
        ch.offset = s->off;
        ch.data.data = buf;
        ch.data.len = n;
        ch.request = s->request;
        mf_envelope_t env = METROFARM__V1__ENVELOPE__INIT;
        env.body_case = METROFARM__V1__ENVELOPE__BODY_BLOB;
        env.blob = &ch;
        s->off += n;
        mf_conn_send(c, &env);
        /* A file that shrank ends short: the receiver's hash check says so. */
        if (n == 0 || s->off >= s->size)
            pop(q);
    }
    free(buf);
}

int mf_sendfile_start(struct mf_sendfile_queue *q, struct mf_conn *c, const char *path,
                      uint64_t request)
{
    struct mf_sendfile *s = calloc(1, sizeof(*s));
    if (s == NULL)
        return MF_ENOMEM;
    s->request = request;
    if ((s->f = fopen(path, "rb")) == NULL || mf_sha256_file(path, s->sha, &s->size) < 0) {
        if (s->f)
            fclose(s->f);
        free(s);
        return MF_EIO;
    }
    Metrofarm__V1__FetchBegin fb = METROFARM__V1__FETCH_BEGIN__INIT;
    fb.request = request;
    fb.sha256.data = s->sha;
    fb.sha256.len = MF_SHA256_BYTES;
    fb.size = s->size;
    mf_envelope_t env = METROFARM__V1__ENVELOPE__INIT;
    env.body_case = METROFARM__V1__ENVELOPE__BODY_FETCH_BEGIN;
    env.fetch_begin = &fb;
    mf_conn_send(c, &env);
    struct mf_sendfile **tail = &q->head;
    while (*tail)
        tail = &(*tail)->next;
    *tail = s;
    q->count++;
    mf_sendfile_pump(q, c);
    return 0;
}

void mf_sendfile_close(struct mf_sendfile_queue *q)
{
    while (q->head)
        pop(q);
}
