#include "client.h"

#include <errno.h>
#include <netinet/in.h>
#include <netinet/tcp.h>
#include <poll.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/socket.h>
#include <unistd.h>

#include "base/clock.h"
#include "base/error.h"
#include "net/auth.h"
#include "net/blob.h"
#include "net/conn.h"
#include "net/handshake.h"
#include "net/tls.h"

#define WIRE(name) METROFARM__V1__ENVELOPE__BODY_##name

struct mf_client_frame {
    mf_envelope_t *env;
    struct mf_client_frame *next;
};

static int queue_frame(void *user, mf_envelope_t *env)
{
    struct mf_client *c = user;
    struct mf_client_frame *f = malloc(sizeof(*f));
    if (f == NULL) {
        mf_frame_free(env);
        return MF_ENOMEM;
    }
    f->env = env;
    f->next = NULL;
    if (c->tail)
        c->tail->next = f;
    else
        c->head = f;
    c->tail = f;
    return 0;
}

static int send_all(int fd, const uint8_t *buf, size_t len)
{
    size_t off = 0;
    while (off < len) {
        ssize_t n = send(fd, buf + off, len - off, MSG_NOSIGNAL);
        if (n < 0 && errno == EINTR)
            continue;
        if (n <= 0)
            return MF_EIO;
        off += (size_t)n;
    }
    return 0;
}

/* Sends the ciphertext the TLS session has for the coordinator. */
static int flush_tls(struct mf_client *c)
{
    uint8_t *buf;
    size_t len;
    int rc = mf_tls_take_out(c->tls, &buf, &len);
    if (rc == 0 && len > 0)
        rc = send_all(c->fd, buf, len);
    free(buf);
    return rc;
}

int mf_client_use_tls(struct mf_client *c, struct mf_tls_ctx *ctx)
{
    c->tls_ctx = ctx;
    int rc = mf_tls_create(&c->tls, ctx);
    return rc < 0 ? rc : flush_tls(c);
}

int mf_client_send(struct mf_client *c, const mf_envelope_t *env)
{
    uint8_t *buf;
    size_t len;
    int rc = mf_frame_pack(env, c->limit, &buf, &len);
    if (rc < 0)
        return rc;
    if (c->tls == NULL) {
        rc = send_all(c->fd, buf, len);
    } else if ((rc = mf_tls_write(c->tls, buf, len)) == 0) {
        rc = flush_tls(c);
    }
    free(buf);
    return rc;
}

/* Bytes from the socket: frames, or TLS records holding them. */
static int feed(struct mf_client *c, const uint8_t *buf, size_t n, char *why, size_t why_len)
{
    if (c->tls == NULL)
        return mf_frame_reader_feed(&c->reader, buf, n, queue_frame, c, why, why_len);
    int rc = mf_tls_feed_frames(c->tls, buf, n, &c->reader, queue_frame, c, why, why_len);
    /* Also after a failure: OpenSSL's alert tells the peer why. */
    if (flush_tls(c) < 0 && rc >= 0) {
        snprintf(why, why_len, "cannot send to the coordinator");
        return MF_EIO;
    }
    if (rc == 1) {
        snprintf(why, why_len, "the coordinator ended the TLS session");
        return MF_EIO;
    }
    return rc;
}

int mf_client_recv(struct mf_client *c, double timeout, mf_envelope_t **out, char *why,
                   size_t why_len)
{
    double end = mf_clock_now() + timeout;
    int polled = 0; /* a zero timeout still looks at the socket once */
    while (c->head == NULL) {
        double left = end - mf_clock_now();
        if (left <= 0 && polled)
            return 1;
        struct pollfd p = {c->fd, POLLIN, 0};
        int r = poll(&p, 1, left > 0 ? (int)(left * 1000.0) + 1 : 0);
        polled = 1;
        if (r < 0 && errno == EINTR)
            continue;
        if (r == 0)
            continue;
        uint8_t buf[1 << 16];
        ssize_t n = recv(c->fd, buf, sizeof(buf), 0);
        if (n < 0 && errno == EINTR)
            continue;
        if (n <= 0) {
            snprintf(why, why_len, "the coordinator closed the connection%s",
                     c->tls && !mf_tls_established(c->tls) ? " during the TLS handshake" : "");
            return MF_EIO;
        }
        int rc = feed(c, buf, (size_t)n, why, why_len);
        if (rc < 0)
            return rc;
    }
    struct mf_client_frame *f = c->head;
    c->head = f->next;
    if (c->head == NULL)
        c->tail = NULL;
    *out = f->env;
    free(f);
    return 0;
}

int mf_client_connect(struct mf_client *c, const char *host_port, const char *token, double timeout,
                      char *why, size_t why_len)
{
    return mf_client_connect_as(c, host_port, token, METROFARM__V1__ROLE__ROLE_CLIENT, "metrofarm",
                                0, timeout, why, why_len);
}

static int connect_as(struct mf_client *c, const char *host_port, const char *token, int role,
                      const char *name, unsigned cores, int force_tls, double timeout, char *why,
                      size_t why_len)
{
    memset(c, 0, sizeof(*c));
    c->fd = -1;
    c->limit = MF_FRAME_DEFAULT_LIMIT;
    mf_frame_reader_init(&c->reader, c->limit);
    struct sockaddr_storage addr;
    int rc = mf_net_resolve(host_port, &addr, why, why_len);
    if (rc < 0)
        return rc;
    /* TLS or not, decided (and a missing token refused) before connecting. */
    const char *identity = role == METROFARM__V1__ROLE__ROLE_WORKER ? "worker" : "client";
    if ((rc = mf_tls_ctx_for_coordinator(&c->tls_ctx, (struct sockaddr *)&addr, force_tls, token,
                                         identity, why, why_len)) < 0)
        return rc;
    c->owns_ctx = 1;
    c->fd = socket(addr.ss_family, SOCK_STREAM | SOCK_CLOEXEC, 0);
    socklen_t alen =
        addr.ss_family == AF_INET ? sizeof(struct sockaddr_in) : sizeof(struct sockaddr_in6);
    if (c->fd < 0 || connect(c->fd, (struct sockaddr *)&addr, alen) != 0) {
        snprintf(why, why_len, "cannot connect to the coordinator at %s: %s", host_port,
                 strerror(errno));
        return MF_EIO;
    }
    int one = 1;
    setsockopt(c->fd, IPPROTO_TCP, TCP_NODELAY, &one, sizeof(one));
    if (c->tls_ctx && (rc = mf_client_use_tls(c, c->tls_ctx)) < 0) {
        snprintf(why, why_len, "cannot start TLS with the coordinator at %s", host_port);
        return rc;
    }
    struct mf_handshake hs;
    if (mf_handshake_start(&hs, token, role, name, cores) < 0) {
        snprintf(why, why_len, "no random bytes for the handshake");
        return MF_EIO;
    }
    /* Hello, then the Auth that answers the Challenge; done at a Welcome
     * that proves the coordinator knows the token. */
    for (;;) {
        if (mf_client_send(c, &hs.out) < 0) {
            snprintf(why, why_len, "cannot send to the coordinator at %s", host_port);
            return MF_EIO;
        }
        mf_envelope_t *in = NULL;
        rc = mf_client_recv(c, timeout, &in, why, why_len);
        if (rc == 1) {
            snprintf(why, why_len, "no answer from the coordinator at %s within %.0f s", host_port,
                     timeout);
            return MF_EIO;
        }
        if (rc < 0)
            return rc;
        rc = mf_handshake_step(&hs, in, why, why_len);
        mf_frame_free(in);
        if (rc != 0)
            return rc < 0 ? rc : 0;
    }
}

int mf_client_connect_as(struct mf_client *c, const char *host_port, const char *token, int role,
                         const char *name, unsigned cores, double timeout, char *why,
                         size_t why_len)
{
    int rc = connect_as(c, host_port, token, role, name, cores, 0, timeout, why, why_len);
    if (rc < 0)
        mf_client_close(c); /* the socket and what was read of a refusal */
    return rc;
}

int mf_client_connect_tls(struct mf_client *c, const char *host_port, const char *token,
                          int force_tls, double timeout, char *why, size_t why_len)
{
    int rc = connect_as(c, host_port, token, METROFARM__V1__ROLE__ROLE_CLIENT, "metrofarm", 0,
                        force_tls, timeout, why, why_len);
    if (rc < 0)
        mf_client_close(c);
    return rc;
}

void mf_client_close(struct mf_client *c)
{
    if (c->fd >= 0)
        close(c->fd);
    c->fd = -1;
    while (c->head) {
        struct mf_client_frame *f = c->head;
        c->head = f->next;
        mf_frame_free(f->env);
        free(f);
    }
    c->tail = NULL;
    mf_frame_reader_close(&c->reader);
    mf_tls_destroy(c->tls);
    c->tls = NULL;
    if (c->owns_ctx)
        mf_tls_ctx_destroy(c->tls_ctx);
    c->tls_ctx = NULL;
}

int mf_client_upload(struct mf_client *c, const char *path, uint8_t sha[32], uint64_t *size)
{
    int rc = mf_sha256_file(path, sha, size);
    if (rc < 0)
        return rc;
    FILE *f = fopen(path, "rb");
    if (f == NULL)
        return MF_EIO;
    uint8_t *buf = malloc(MF_CHUNK_BYTES);
    rc = buf ? 0 : MF_ENOMEM;
    uint64_t off = 0;
    while (rc == 0) {
        size_t n = fread(buf, 1, MF_CHUNK_BYTES, f);
        Metrofarm__V1__BlobChunk ch = METROFARM__V1__BLOB_CHUNK__INIT;
        ch.sha256.data = sha;
        ch.sha256.len = 32;
        ch.size = *size;
        ch.offset = off;
        ch.data.data = buf;
        ch.data.len = n;
        mf_envelope_t env = METROFARM__V1__ENVELOPE__INIT;
        env.body_case = WIRE(BLOB);
        env.blob = &ch;
        rc = mf_client_send(c, &env);
        off += n;
        if (n == 0 || off >= *size)
            break;
    }
    free(buf);
    fclose(f);
    return rc;
}

/* What one frame of a transfer for request does to it: 0 while more is
 * due, 1 when the file is in place, or a negative code with why. */
static int receive_step(struct mf_blob *b, int *begun, uint64_t request, const char *path,
                        const mf_envelope_t *in, char *why, size_t why_len)
{
    if (in->body_case == WIRE(ERROR) && in->error->request == request) {
        snprintf(why, why_len, "%s", in->error->message ? in->error->message : "?");
        return MF_EINVAL;
    }
    if (in->body_case == WIRE(FETCH_BEGIN) && in->fetch_begin->request == request && !*begun) {
        *begun = 1;
        if (in->fetch_begin->sha256.len != MF_SHA256_BYTES) {
            /* Nothing to check the bytes against. */
            snprintf(why, why_len, "the coordinator's transfer has no SHA-256");
            return MF_EPROTO;
        }
        if (mf_blob_init(b, path, in->fetch_begin->sha256.data, in->fetch_begin->size, 0666) < 0) {
            snprintf(why, why_len, "cannot write next to %s: %s", path, strerror(errno));
            return MF_EIO;
        }
        /* An empty file is complete at once. */
        return in->fetch_begin->size == 0 ? mf_blob_write(b, 0, NULL, 0) : 0;
    }
    if (in->body_case != WIRE(BLOB) || !*begun || in->blob->request != request)
        return 0;
    uint64_t at = b->got;
    int rc = mf_blob_write(b, in->blob->offset, in->blob->data.data, in->blob->data.len);
    if (rc == MF_EINVAL)
        snprintf(why, why_len, "the received file does not match its SHA-256");
    else if (rc < 0)
        snprintf(why, why_len, "the transfer broke at byte %llu", (unsigned long long)at);
    return rc;
}

int mf_client_receive_file(struct mf_client *c, uint64_t request, const char *path, double timeout,
                           char *why, size_t why_len)
{
    struct mf_blob b = {0};
    int rc = 0, begun = 0;
    while (rc == 0) {
        mf_envelope_t *in = NULL;
        rc = mf_client_recv(c, timeout, &in, why, why_len);
        if (rc == 1) {
            snprintf(why, why_len, "the transfer stalled for %.0f s", timeout);
            rc = MF_EIO;
        }
        if (rc < 0)
            break;
        rc = receive_step(&b, &begun, request, path, in, why, why_len);
        mf_frame_free(in);
    }
    mf_blob_close(&b);
    return rc < 0 ? rc : 0;
}
