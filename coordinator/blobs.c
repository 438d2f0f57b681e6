/* The blob store: scene files by SHA-256 in the data folder's blobs/.
 * An upload is received by common/net/blob.c (its own temporary file,
 * renamed into place only when the bytes on disk have the stated hash); a job's copy of a blob
 * is a hard link or a fresh file, never an existing name opened for
 * writing. Workers fetch only the blobs their leases name. */
#include "coord_int.h"

#include <errno.h>
#include <fcntl.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <unistd.h>

#include "admission.h"
#include "base/error.h"
#include "base/path.h"
#include "net/blob.h"

void blobs_on_chunk(struct peer *p, const Metrofarm__V1__BlobChunk *b)
{
    struct mf_coord *co = p->co;
    if (b->sha256.len != MF_SHA256_BYTES) {
        server_request_error(p, b->request, "blob chunk without a SHA-256");
        return;
    }
    if (b->data.len > MF_CHUNK_BYTES) {
        server_request_error(p, b->request, "blob chunk of %zu bytes is over the 1 MiB chunk limit",
                             b->data.len);
        return;
    }
    if (mf_blob_is_open(&p->up) &&
        (memcmp(p->up.want, b->sha256.data, MF_SHA256_BYTES) != 0 || b->offset != p->up.got))
        mf_blob_close(&p->up); /* a new blob before the last one finished */
    if (!mf_blob_is_open(&p->up)) {
        if (b->offset != 0) {
            server_request_error(p, b->request, "blob chunk at offset %llu without its start",
                                 (unsigned long long)b->offset);
            return;
        }
        if (mf_blob_have(co->blob_dir, b->sha256.data, b->size) && b->data.len == b->size)
            return;
        char final[MF_BLOB_PATH_MAX];
        mf_blob_path(co->blob_dir, b->sha256.data, final, sizeof(final));
        if (mf_blob_init(&p->up, final, b->sha256.data, b->size, 0600) < 0) {
            server_request_error(p, b->request, "cannot store the blob: %s", strerror(errno));
            return;
        }
    }
    uint64_t size = p->up.size;
    int rc = mf_blob_write(&p->up, b->offset, b->data.data, b->data.len);
    if (rc == MF_EPROTO)
        server_request_error(p, b->request, "blob longer than its stated size %llu",
                             (unsigned long long)size);
    else if (rc == MF_EIO)
        server_request_error(p, b->request, "cannot write the blob: %s", strerror(errno));
    else if (rc == MF_EINVAL)
        server_request_error(p, b->request, "blob does not match its SHA-256: not stored");
}

static int copy_bytes(FILE *in, FILE *out)
{
    char buf[1 << 16];
    size_t n;
    while ((n = fread(buf, 1, sizeof(buf), in)) > 0)
        if (fwrite(buf, 1, n, out) != n)
            return MF_EIO;
    return ferror(in) ? MF_EIO : 0;
}

/* A job's copy of a blob: a hard link when the file system allows one,
 * else a copy written to a fresh temporary file (mkstemp: never an
 * existing name) and renamed into place. Neither ever opens an existing
 * name for writing, which, were it a hard link to a blob, would truncate
 * the blob of every job that shares it. */
int blobs_copy_file(const char *from, const char *to)
{
    if (link(from, to) == 0)
        return 0;
    char dir[4200], tmp[4300];
    mf_path_dirname(to, dir, sizeof(dir));
    snprintf(tmp, sizeof(tmp), "%s/" MF_BLOB_PART_PREFIX "XXXXXX", dir);
    int fd = mkstemp(tmp);
    if (fd < 0)
        return MF_EIO;
    FILE *in = fopen(from, "rb"), *out = fdopen(fd, "wb");
    int rc = in && out ? copy_bytes(in, out) : MF_EIO;
    if (in)
        fclose(in);
    if (out ? fclose(out) != 0 : close(fd) != 0)
        rc = MF_EIO;
    if (rc == 0 && rename(tmp, to) != 0)
        rc = MF_EIO;
    if (rc < 0)
        remove(tmp);
    return rc;
}

/* A worker fetches only the files of jobs in which it holds a lease. */
static int worker_may_fetch(const struct peer *p, const uint8_t *sha)
{
    const struct mf_coord *co = p->co;
    for (size_t i = 0; i < co->job_count; i++) {
        const struct job *j = co->jobs[i];
        int holds = 0;
        for (size_t k = 0; j->state == JOB_RUNNING && k < j->sj.lease_count && !holds; k++)
            holds = j->sj.lease[k].worker == p->worker_id;
        for (size_t f = 0; holds && f < j->file_count; f++)
            if (memcmp(j->file_sha[f], sha, MF_SHA256_BYTES) == 0)
                return 1;
    }
    return 0;
}

void blobs_on_request(struct peer *p, const Metrofarm__V1__BlobRequest *b)
{
    char path[4200];
    if (b->sha256.len != MF_SHA256_BYTES) {
        server_request_error(p, b->request, "blob request without a SHA-256");
        return;
    }
    if (!worker_may_fetch(p, b->sha256.data)) {
        server_request_error(p, b->request, "no lease of this worker names that blob");
        return;
    }
    mf_blob_path(p->co->blob_dir, b->sha256.data, path, sizeof(path));
    int rc = server_send_file(p, path, b->request);
    if (rc == UV_EBUSY)
        server_request_error(p, b->request, "%d blobs are already being sent on this connection",
                             MF_ADMISSION_MAX_SENDS);
    else if (rc < 0)
        server_request_error(p, b->request, "no such blob");
}

/* A blob that a job not yet finished names stays. */
int blobs_in_use(void *user, const char *name)
{
    struct mf_coord *co = user;
    for (size_t i = 0; i < co->job_count; i++) {
        const struct job *j = co->jobs[i];
        for (size_t f = 0; j->state < JOB_DONE && f < j->file_count; f++) {
            char hex[65];
            mf_sha256_hex(j->file_sha[f], hex);
            if (strcmp(hex, name) == 0)
                return 1;
        }
    }
    return 0;
}
