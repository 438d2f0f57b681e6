#include "net/tls.h"

#include <openssl/core_names.h>
#include <openssl/crypto.h>
#include <openssl/err.h>
#include <openssl/kdf.h>
#include <openssl/ssl.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "base/error.h"
#include "net/conn.h"

#define PSK_SALT "metrofarm/v1 tls psk"
/* SHA-256 suites only: the PSK's session names TLS_AES_128_GCM_SHA256,
 * and a PSK is usable only with a suite of the same hash. */
#define SUITES "TLS_AES_128_GCM_SHA256:TLS_CHACHA20_POLY1305_SHA256"

static const unsigned char aes128gcm_sha256[2] = {0x13, 0x01};

struct mf_tls_ctx {
    SSL_CTX *ssl;
    int server;
    char identity[16];                    /* a client's */
    uint8_t psk[MF_TLS_PSK_BYTES];        /* a client's */
    uint8_t client_psk[MF_TLS_PSK_BYTES]; /* the coordinator's, by identity */
    uint8_t worker_psk[MF_TLS_PSK_BYTES];
    int has_client; /* the coordinator has a client token */
};

struct mf_tls {
    SSL *ssl;
    BIO *rbio, *wbio; /* network side: what we read, what we are to write */
    struct mf_tls_ctx *ctx;
    int established, dead;
    const char *identity; /* the coordinator's: which key the peer used */
    uint8_t *held;        /* plaintext written before the handshake was done */
    size_t held_len, held_cap;
    uint8_t *out; /* ciphertext taken from wbio, not yet taken by the caller */
    size_t out_len, out_cap;
};

/* What a TLS 1.3 record adds to at most 16 KiB of plaintext: a 5-byte
 * header, the content type and a 16-byte tag (with room to spare). */
#define RECORD_PLAIN 16384u
#define RECORD_OVERHEAD 64u

int mf_tls_derive_psk(const char *token, const char *role, uint8_t psk[MF_TLS_PSK_BYTES])
{
    if (token == NULL || token[0] == '\0')
        return MF_EINVAL;
    EVP_KDF *kdf = EVP_KDF_fetch(NULL, OSSL_KDF_NAME_HKDF, NULL);
    EVP_KDF_CTX *k = kdf ? EVP_KDF_CTX_new(kdf) : NULL;
    EVP_KDF_free(kdf);
    if (k == NULL)
        return MF_ETLS;
    OSSL_PARAM params[] = {
        OSSL_PARAM_construct_utf8_string(OSSL_KDF_PARAM_DIGEST, "SHA256", 0),
        OSSL_PARAM_construct_octet_string(OSSL_KDF_PARAM_KEY, (void *)token, strlen(token)),
        OSSL_PARAM_construct_octet_string(OSSL_KDF_PARAM_SALT, PSK_SALT, strlen(PSK_SALT)),
        OSSL_PARAM_construct_octet_string(OSSL_KDF_PARAM_INFO, (void *)role, strlen(role)),
        OSSL_PARAM_construct_end(),
    };
    int ok = EVP_KDF_derive(k, psk, MF_TLS_PSK_BYTES, params);
    EVP_KDF_CTX_free(k);
    return ok == 1 ? 0 : MF_ETLS;
}

/* A session that carries an external PSK for TLS 1.3: the key as its
 * master key, and the suite whose hash the PSK is used with. */
static SSL_SESSION *psk_session(SSL *ssl, const uint8_t psk[MF_TLS_PSK_BYTES])
{
    const SSL_CIPHER *cipher = SSL_CIPHER_find(ssl, aes128gcm_sha256);
    SSL_SESSION *s = cipher ? SSL_SESSION_new() : NULL;
    if (s == NULL)
        return NULL;
    if (!SSL_SESSION_set1_master_key(s, psk, MF_TLS_PSK_BYTES) ||
        !SSL_SESSION_set_cipher(s, cipher) ||
        !SSL_SESSION_set_protocol_version(s, TLS1_3_VERSION)) {
        SSL_SESSION_free(s);
        return NULL;
    }
    return s;
}

/* The client's offer: identity = its role. After a HelloRetryRequest md
 * names the chosen suite's hash; every suite we allow is SHA-256. */
static int on_psk_use(SSL *ssl, const EVP_MD *md, const unsigned char **id, size_t *idlen,
                      SSL_SESSION **sess)
{
    struct mf_tls_ctx *ctx = SSL_CTX_get_app_data(SSL_get_SSL_CTX(ssl));
    *sess = NULL;
    *id = NULL;
    *idlen = 0;
    if (md != NULL && EVP_MD_get_type(md) != NID_sha256)
        return 1;
    if ((*sess = psk_session(ssl, ctx->psk)) == NULL)
        return 0;
    *id = (const unsigned char *)ctx->identity;
    *idlen = strlen(ctx->identity);
    return 1;
}

static int is_identity(const unsigned char *id, size_t len, const char *name)
{
    return len == strlen(name) && memcmp(id, name, len) == 0;
}

/* The coordinator's key for the identity in the ClientHello. An unknown
 * identity gets no key, and without a certificate the handshake fails. */
static int on_psk_find(SSL *ssl, const unsigned char *id, size_t idlen, SSL_SESSION **sess)
{
    struct mf_tls_ctx *ctx = SSL_CTX_get_app_data(SSL_get_SSL_CTX(ssl));
    struct mf_tls *t = SSL_get_app_data(ssl);
    const uint8_t *psk = NULL;
    *sess = NULL;
    if (is_identity(id, idlen, "client") && ctx->has_client) {
        psk = ctx->client_psk;
        t->identity = "client";
    } else if (is_identity(id, idlen, "worker")) {
        psk = ctx->worker_psk;
        t->identity = "worker";
    }
    if (psk == NULL)
        return 1;
    return (*sess = psk_session(ssl, psk)) != NULL;
}

static int ctx_new(struct mf_tls_ctx **out, int server, char *why, size_t why_len)
{
    struct mf_tls_ctx *ctx = calloc(1, sizeof(*ctx));
    if (ctx == NULL)
        return MF_ENOMEM;
    ctx->server = server;
    ctx->ssl = SSL_CTX_new(server ? TLS_server_method() : TLS_client_method());
    if (ctx->ssl == NULL || !SSL_CTX_set_min_proto_version(ctx->ssl, TLS1_3_VERSION) ||
        !SSL_CTX_set_max_proto_version(ctx->ssl, TLS1_3_VERSION) ||
        !SSL_CTX_set_ciphersuites(ctx->ssl, SUITES)) {
        snprintf(why, why_len, "cannot set up TLS 1.3: %s",
                 ERR_reason_error_string(ERR_get_error()));
        SSL_CTX_free(ctx->ssl);
        free(ctx);
        return MF_ETLS;
    }
    SSL_CTX_set_app_data(ctx->ssl, ctx);
    /* No tickets and no cache: every connection proves the token afresh. */
    SSL_CTX_set_options(ctx->ssl, SSL_OP_NO_TICKET);
    SSL_CTX_clear_options(ctx->ssl, SSL_OP_ENABLE_MIDDLEBOX_COMPAT);
    SSL_CTX_set_session_cache_mode(ctx->ssl, SSL_SESS_CACHE_OFF);
    if (server) {
        SSL_CTX_set_num_tickets(ctx->ssl, 0);
        SSL_CTX_set_psk_find_session_callback(ctx->ssl, on_psk_find);
    } else {
        /* No trusted certificates: a server that offers one instead of
         * using the PSK fails verification. */
        SSL_CTX_set_verify(ctx->ssl, SSL_VERIFY_PEER, NULL);
        SSL_CTX_set_psk_use_session_callback(ctx->ssl, on_psk_use);
    }
    *out = ctx;
    return 0;
}

int mf_tls_ctx_create_server(struct mf_tls_ctx **out, const char *client_token,
                             const char *worker_token, char *why, size_t why_len)
{
    if (client_token == NULL)
        client_token = "";
    if (worker_token == NULL || worker_token[0] == '\0')
        worker_token = client_token;
    if (worker_token[0] == '\0') {
        snprintf(why, why_len, "TLS needs a token");
        return MF_EINVAL;
    }
    struct mf_tls_ctx *ctx;
    int rc = ctx_new(&ctx, 1, why, why_len);
    if (rc < 0)
        return rc;
    ctx->has_client = client_token[0] != '\0';
    if ((ctx->has_client && mf_tls_derive_psk(client_token, "client", ctx->client_psk) < 0) ||
        mf_tls_derive_psk(worker_token, "worker", ctx->worker_psk) < 0) {
        snprintf(why, why_len, "cannot derive the TLS keys from the tokens");
        mf_tls_ctx_destroy(ctx);
        return MF_ETLS;
    }
    *out = ctx;
    return 0;
}

int mf_tls_ctx_create_client(struct mf_tls_ctx **out, const char *token, const char *role,
                             char *why, size_t why_len)
{
    if (token == NULL || token[0] == '\0') {
        snprintf(why, why_len, "TLS needs a token (--token-file)");
        return MF_EINVAL;
    }
    if (strcmp(role, "client") != 0 && strcmp(role, "worker") != 0) {
        snprintf(why, why_len, "no TLS identity for role '%s'", role);
        return MF_EINVAL;
    }
    struct mf_tls_ctx *ctx;
    int rc = ctx_new(&ctx, 0, why, why_len);
    if (rc < 0)
        return rc;
    snprintf(ctx->identity, sizeof(ctx->identity), "%s", role);
    if (mf_tls_derive_psk(token, role, ctx->psk) < 0) {
        snprintf(why, why_len, "cannot derive the TLS key from the token");
        mf_tls_ctx_destroy(ctx);
        return MF_ETLS;
    }
    *out = ctx;
    return 0;
}

int mf_tls_ctx_for_coordinator(struct mf_tls_ctx **out, const struct sockaddr *coordinator,
                               int force, const char *token, const char *role, char *why,
                               size_t why_len)
{
    *out = NULL;
    if (!force && mf_net_is_loopback(coordinator))
        return 0;
    if (token == NULL || token[0] == '\0') {
        snprintf(why, why_len,
                 "TLS (used off loopback, and with --tls) needs a token: pass --token-file FILE");
        return MF_EINVAL;
    }
    return mf_tls_ctx_create_client(out, token, role, why, why_len);
}

int mf_tls_ctx_is_server(const struct mf_tls_ctx *ctx)
{
    return ctx->server;
}

void mf_tls_ctx_destroy(struct mf_tls_ctx *ctx)
{
    if (ctx == NULL)
        return;
    SSL_CTX_free(ctx->ssl);
    OPENSSL_cleanse(ctx, sizeof(*ctx));
    free(ctx);
}

int mf_tls_create(struct mf_tls **out, struct mf_tls_ctx *ctx)
{
    struct mf_tls *t = calloc(1, sizeof(*t));
    if (t == NULL)
        return MF_ENOMEM;
    t->ctx = ctx;
    t->ssl = SSL_new(ctx->ssl);
    t->rbio = BIO_new(BIO_s_mem());
    t->wbio = BIO_new(BIO_s_mem());
    if (t->ssl == NULL || t->rbio == NULL || t->wbio == NULL) {
        BIO_free(t->rbio);
        BIO_free(t->wbio);
        SSL_free(t->ssl);
        free(t);
        return MF_ENOMEM;
    }
    /* An empty memory BIO means "no bytes yet", not end of file. */
    BIO_set_mem_eof_return(t->rbio, -1);
    SSL_set_bio(t->ssl, t->rbio, t->wbio); /* the SSL owns both now */
    SSL_set_app_data(t->ssl, t);
    if (ctx->server) {
        SSL_set_accept_state(t->ssl);
    } else {
        SSL_set_connect_state(t->ssl);
        ERR_clear_error();
        int r = SSL_do_handshake(t->ssl); /* the ClientHello, into wbio */
        if (r <= 0 && SSL_get_error(t->ssl, r) != SSL_ERROR_WANT_READ) {
            mf_tls_destroy(t);
            return MF_ETLS;
        }
    }
    *out = t;
    return 0;
}

void mf_tls_destroy(struct mf_tls *t)
{
    if (t == NULL)
        return;
    SSL_free(t->ssl);
    free(t->held);
    free(t->out);
    free(t);
}

/* OpenSSL's reason for the failure, as one line. */
static int failure(struct mf_tls *t, int ssl_error, char *why, size_t why_len)
{
    unsigned long e = ERR_get_error();
    const char *r = e ? ERR_reason_error_string(e) : NULL;
    const char *stage = t->established ? "TLS" : "TLS handshake";
    t->dead = 1;
    if (r)
        snprintf(why, why_len, "%s: %s", stage, r);
    else
        snprintf(why, why_len, "%s: failed (OpenSSL error %d)", stage, ssl_error);
    ERR_clear_error();
    return MF_ETLS;
}

static int reserve_out(struct mf_tls *t, size_t more)
{
    if (t->out_len + more <= t->out_cap)
        return 0;
    size_t cap = t->out_cap ? 2 * t->out_cap : 65536;
    while (cap < t->out_len + more)
        cap *= 2;
    uint8_t *p = realloc(t->out, cap);
    if (p == NULL)
        return MF_ENOMEM;
    t->out = p;
    t->out_cap = cap;
    return 0;
}

/* Moves the ciphertext OpenSSL wrote to wbio into out. Taken a record at
 * a time, the memory BIO stays one record long, and out, reserved for the
 * whole write at once, is the one copy of the ciphertext. */
static int drain_wbio(struct mf_tls *t)
{
    size_t n;
    while ((n = BIO_ctrl_pending(t->wbio)) > 0) {
        if (reserve_out(t, n) < 0)
            return MF_ENOMEM;
        int got = BIO_read(t->wbio, t->out + t->out_len, (int)n);
        if (got <= 0)
            break;
        t->out_len += (size_t)got;
    }
    return 0;
}

static int write_all(struct mf_tls *t, const uint8_t *data, size_t n)
{
    if (reserve_out(t, n + (n / RECORD_PLAIN + 1) * RECORD_OVERHEAD) < 0)
        return MF_ENOMEM;
    while (n > 0) {
        size_t done = 0, piece = n < RECORD_PLAIN ? n : RECORD_PLAIN;
        ERR_clear_error();
        if (SSL_write_ex(t->ssl, data, piece, &done) != 1) {
            t->dead = 1;
            return MF_ETLS;
        }
        if (drain_wbio(t) < 0)
            return MF_ENOMEM;
        data += done;
        n -= done;
    }
    return 0;
}

static int finish_handshake(struct mf_tls *t, char *why, size_t why_len)
{
    ERR_clear_error();
    int r = SSL_do_handshake(t->ssl);
    if (r <= 0) {
        int e = SSL_get_error(t->ssl, r);
        return e == SSL_ERROR_WANT_READ ? 0 : failure(t, e, why, why_len);
    }
    /* Only a handshake keyed by the PSK proves the token. */
    if (!SSL_session_reused(t->ssl)) {
        t->dead = 1;
        snprintf(why, why_len, "TLS handshake: the peer did not use the token's key");
        return MF_ETLS;
    }
    t->established = 1;
    int rc = write_all(t, t->held, t->held_len);
    free(t->held);
    t->held = NULL;
    t->held_len = t->held_cap = 0;
    return rc;
}

int mf_tls_feed(struct mf_tls *t, const uint8_t *in, size_t n, mf_tls_plain_fn plain, void *user,
                char *why, size_t why_len)
{
    if (t->dead) {
        snprintf(why, why_len, "TLS: the session has failed");
        return MF_ETLS;
    }
    if (n > 0 && BIO_write(t->rbio, in, (int)n) != (int)n)
        return MF_ENOMEM;
    int rc = 0;
    if (!t->established && ((rc = finish_handshake(t, why, why_len)) < 0 || !t->established))
        return rc;
    uint8_t buf[16384];
    for (;;) {
        size_t got = 0;
        ERR_clear_error();
        int r = SSL_read_ex(t->ssl, buf, sizeof(buf), &got);
        if (r == 1) {
            if ((rc = plain(user, buf, got)) < 0)
                return rc;
            continue;
        }
        int e = SSL_get_error(t->ssl, r);
        if (e == SSL_ERROR_WANT_READ)
            return 0;
        if (e == SSL_ERROR_ZERO_RETURN)
            return 1;
        return failure(t, e, why, why_len);
    }
}

struct frame_feed {
    struct mf_frame_reader *r;
    int (*on_frame)(void *user, mf_envelope_t *env);
    void *user;
    char *why;
    size_t why_len;
};

static int on_plain(void *user, const uint8_t *data, size_t len)
{
    struct frame_feed *f = user;
    return mf_frame_reader_feed(f->r, data, len, f->on_frame, f->user, f->why, f->why_len);
}

int mf_tls_feed_frames(struct mf_tls *t, const uint8_t *in, size_t n, struct mf_frame_reader *r,
                       int (*on_frame)(void *user, mf_envelope_t *env), void *user, char *why,
                       size_t why_len)
{
    struct frame_feed f = {r, on_frame, user, why, why_len};
    return mf_tls_feed(t, in, n, on_plain, &f, why, why_len);
}

int mf_tls_write(struct mf_tls *t, const uint8_t *data, size_t n)
{
    if (t->dead)
        return MF_ETLS;
    if (t->established)
        return write_all(t, data, n);
    if (t->held_len + n > t->held_cap) {
        size_t cap = t->held_cap ? 2 * t->held_cap : 4096;
        while (cap < t->held_len + n)
            cap *= 2;
        uint8_t *p = realloc(t->held, cap);
        if (p == NULL)
            return MF_ENOMEM;
        t->held = p;
        t->held_cap = cap;
    }
    memcpy(t->held + t->held_len, data, n);
    t->held_len += n;
    return 0;
}

int mf_tls_take_out(struct mf_tls *t, uint8_t **buf, size_t *len)
{
    *buf = NULL;
    *len = 0;
    if (drain_wbio(t) < 0)
        return MF_ENOMEM;
    if (t->out_len == 0)
        return 0;
    *buf = t->out;
    *len = t->out_len;
    t->out = NULL;
    t->out_len = t->out_cap = 0;
    return 0;
}

int mf_tls_established(const struct mf_tls *t)
{
    return t->established;
}

const char *mf_tls_identity(const struct mf_tls *t)
{
    return t->established ? t->identity : NULL;
}
