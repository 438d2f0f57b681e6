/* Owns a transfer's temporary file from its creation to its rename or
 * removal. */
#include "net/blob.h"

#include <errno.h>
#include <fcntl.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <unistd.h>

#include "base/error.h"
#include "base/path.h"

/* A new file beside final_path, named ".part-<its name>-<12 random hex
 * digits>", created with O_EXCL: never an existing file, and never shared
 * by two transfers. mode is narrowed by the umask, as for any new file. */
static int create_part(struct mf_blob *b, const char *final_path, int mode)
{
    char dir[MF_BLOB_PATH_MAX];
    mf_path_dirname(final_path, dir, sizeof(dir));
    const char *base = strrchr(final_path, '/');
    base = base ? base + 1 : final_path;
    for (int attempt = 0; attempt < 16; attempt++) {
        uint8_t r[MF_NONCE_BYTES];
        char hex[65];
        if (mf_auth_nonce(r) < 0)
            return MF_EIO;
        mf_sha256_hex(r, hex);
        snprintf(b->part, sizeof(b->part), "%s/" MF_BLOB_PART_PREFIX "%.64s-%.12s", dir, base, hex);
        int fd = open(b->part, O_WRONLY | O_CREAT | O_EXCL | O_CLOEXEC, mode);
        if (fd >= 0)
            return fd;
        if (errno != EEXIST)
            return MF_EIO;
    }
    return MF_EIO;
}

int mf_blob_init(struct mf_blob *b, const char *final_path, const uint8_t sha[MF_SHA256_BYTES],
                 uint64_t size, int mode)
{
    memset(b, 0, sizeof(*b));
    memcpy(b->want, sha, MF_SHA256_BYTES);
    b->size = size;
    snprintf(b->final, sizeof(b->final), "%s", final_path);
    int fd = create_part(b, final_path, mode);
    if (fd < 0)
        return fd;
    b->f = fdopen(fd, "wb");
    if (b->f == NULL) {
        close(fd);
        remove(b->part);
        return MF_EIO;
    }
    return 0;
}

int mf_blob_is_open(const struct mf_blob *b)
{
    return b->f != NULL;
}

void mf_blob_close(struct mf_blob *b)
{
    if (b->f) {
        fclose(b->f);
        remove(b->part);
    }
    b->f = NULL;
}

/* The last byte has come: the file is renamed into place only if the
 * bytes on disk, read back, have the stated size and hash (what was sent
 * is not what counts: what will be renamed is). */
static int finish(struct mf_blob *b)
{
    int rc = fclose(b->f) != 0 ? MF_EIO : 0;
    b->f = NULL;
    uint8_t got[MF_SHA256_BYTES];
    uint64_t size = 0;
    if (rc == 0 && mf_sha256_file(b->part, got, &size) < 0)
        rc = MF_EIO;
    if (rc == 0 && (size != b->size || memcmp(got, b->want, MF_SHA256_BYTES) != 0))
        rc = MF_EINVAL;
    if (rc == 0 && rename(b->part, b->final) != 0)
        rc = MF_EIO;
    if (rc < 0)
        remove(b->part);
    return rc < 0 ? rc : 1;
}

int mf_blob_write(struct mf_blob *b, uint64_t offset, const void *data, size_t len)
{
    if (b->f == NULL)
        return MF_EPROTO;
    int rc = 0;
    if (offset != b->got || len > b->size - b->got)
        rc = MF_EPROTO;
    else if (len > 0 && fwrite(data, 1, len, b->f) != len)
        rc = MF_EIO;
    if (rc < 0) {
        mf_blob_close(b);
        return rc;
    }
    b->got += len;
    return b->got == b->size ? finish(b) : 0;
}

void mf_blob_path(const char *dir, const uint8_t sha[MF_SHA256_BYTES], char *out, size_t n)
{
    char hex[65];
    mf_sha256_hex(sha, hex);
    snprintf(out, n, "%s/%s", dir, hex);
}

int mf_blob_have(const char *dir, const uint8_t sha[MF_SHA256_BYTES], uint64_t size)
{
    char path[MF_BLOB_PATH_MAX];
    mf_blob_path(dir, sha, path, sizeof(path));
    struct stat st;
    if (stat(path, &st) != 0 || (uint64_t)st.st_size != size)
        return 0;
    utimensat(AT_FDCWD, path, NULL, 0);
    return 1;
}

int mf_blob_is_name(const char *name)
{
    size_t n = strspn(name, "0123456789abcdef");
    return n == 2 * MF_SHA256_BYTES && name[n] == '\0';
}
