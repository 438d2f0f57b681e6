#include "net/auth.h"

#include <ctype.h>
#include <openssl/crypto.h>
#include <openssl/evp.h>
#include <openssl/hmac.h>
#include <openssl/rand.h>
#include <stdio.h>
#include <string.h>
#include <sys/stat.h>

#include "base/error.h"

int mf_auth_nonce(uint8_t nonce[MF_NONCE_BYTES])
{
    return RAND_bytes(nonce, MF_NONCE_BYTES) == 1 ? 0 : MF_EIO;
}

void mf_auth_mac(const char *token, const uint8_t *nonce, size_t nonce_len,
                 uint8_t mac[MF_MAC_BYTES])
{
    unsigned int n = MF_MAC_BYTES;
    HMAC(EVP_sha256(), token, (int)strlen(token), nonce, nonce_len, mac, &n);
}

int mf_auth_check(const char *token, const uint8_t *nonce, size_t nonce_len, const uint8_t *mac,
                  size_t mac_len)
{
    uint8_t want[MF_MAC_BYTES];
    if (mac_len != MF_MAC_BYTES)
        return 0;
    mf_auth_mac(token, nonce, nonce_len, want);
    return CRYPTO_memcmp(want, mac, MF_MAC_BYTES) == 0;
}

static const char proof_label[] = "metrofarm/v1 coordinator proof";

void mf_auth_coordinator_proof(const char *token, const uint8_t peer_nonce[MF_NONCE_BYTES],
                               const uint8_t nonce[MF_NONCE_BYTES], uint8_t mac[MF_MAC_BYTES])
{
    uint8_t msg[sizeof(proof_label) - 1 + 2 * MF_NONCE_BYTES];
    memcpy(msg, proof_label, sizeof(proof_label) - 1);
    memcpy(msg + sizeof(proof_label) - 1, peer_nonce, MF_NONCE_BYTES);
    memcpy(msg + sizeof(proof_label) - 1 + MF_NONCE_BYTES, nonce, MF_NONCE_BYTES);
    mf_auth_mac(token, msg, sizeof(msg), mac);
}

int mf_auth_check_coordinator_proof(const char *token, const uint8_t peer_nonce[MF_NONCE_BYTES],
                                    const uint8_t nonce[MF_NONCE_BYTES], const uint8_t *proof,
                                    size_t proof_len)
{
    uint8_t want[MF_MAC_BYTES];
    if (proof_len != MF_MAC_BYTES)
        return 0;
    mf_auth_coordinator_proof(token, peer_nonce, nonce, want);
    return CRYPTO_memcmp(want, proof, MF_MAC_BYTES) == 0;
}

int mf_auth_read_token(const char *path, char out[MF_TOKEN_MAX], char *why, size_t why_len)
{
    FILE *f = fopen(path, "r");
    if (f == NULL) {
        snprintf(why, why_len, "cannot open token file %s", path);
        return MF_EIO;
    }
    struct stat st;
    if (fstat(fileno(f), &st) != 0 || (st.st_mode & 077) != 0) {
        fclose(f);
        snprintf(why, why_len,
                 "token file %s must not be readable or writable by group or others "
                 "(chmod 600 %s)",
                 path, path);
        return MF_EINVAL;
    }
    char line[MF_TOKEN_MAX + 2];
    size_t n = fgets(line, sizeof(line), f) ? strlen(line) : 0;
    fclose(f);
    while (n > 0 && isspace((unsigned char)line[n - 1]))
        line[--n] = '\0';
    size_t start = 0;
    while (start < n && isspace((unsigned char)line[start]))
        start++;
    if (n - start == 0 || n - start >= MF_TOKEN_MAX) {
        snprintf(why, why_len, "token file %s: the token must be 1 to %d characters on line 1",
                 path, MF_TOKEN_MAX - 1);
        return MF_EINVAL;
    }
    memcpy(out, line + start, n - start);
    out[n - start] = '\0';
    return 0;
}

void mf_sha256(const void *data, size_t n, uint8_t out[MF_SHA256_BYTES])
{
    unsigned int len = MF_SHA256_BYTES;
    EVP_Digest(data, n, out, &len, EVP_sha256(), NULL);
}

int mf_sha256_file(const char *path, uint8_t out[MF_SHA256_BYTES], uint64_t *size)
{
    FILE *f = fopen(path, "rb");
    if (f == NULL)
        return MF_EIO;
    EVP_MD_CTX *ctx = EVP_MD_CTX_new();
    int rc = ctx && EVP_DigestInit_ex(ctx, EVP_sha256(), NULL) == 1 ? 0 : MF_ENOMEM;
    uint8_t buf[1 << 16];
    uint64_t total = 0;
    size_t n;
    while (rc == 0 && (n = fread(buf, 1, sizeof(buf), f)) > 0) {
        total += n;
        if (EVP_DigestUpdate(ctx, buf, n) != 1)
            rc = MF_EIO;
    }
    if (rc == 0 && ferror(f))
        rc = MF_EIO;
    unsigned int len = MF_SHA256_BYTES;
    if (rc == 0 && EVP_DigestFinal_ex(ctx, out, &len) != 1)
        rc = MF_EIO;
    EVP_MD_CTX_free(ctx);
    fclose(f);
    if (size)
        *size = total;
    return rc;
}

struct mf_sha256_ctx *mf_sha256_begin(void)
{
    EVP_MD_CTX *ctx = EVP_MD_CTX_new();
    if (ctx && EVP_DigestInit_ex(ctx, EVP_sha256(), NULL) != 1) {
        EVP_MD_CTX_free(ctx);
        ctx = NULL;
    }
    return (struct mf_sha256_ctx *)ctx;
}

void mf_sha256_update(struct mf_sha256_ctx *c, const void *data, size_t n)
{
    EVP_DigestUpdate((EVP_MD_CTX *)c, data, n);
}

void mf_sha256_end(struct mf_sha256_ctx *c, uint8_t out[MF_SHA256_BYTES])
{
    uint8_t tmp[MF_SHA256_BYTES];
    unsigned int len = MF_SHA256_BYTES;
    EVP_DigestFinal_ex((EVP_MD_CTX *)c, out ? out : tmp, &len);
    EVP_MD_CTX_free((EVP_MD_CTX *)c);
}

void mf_sha256_hex(const uint8_t sha[MF_SHA256_BYTES], char hex[65])
{
    static const char digits[] = "0123456789abcdef";
    for (int i = 0; i < MF_SHA256_BYTES; i++) {
        hex[2 * i] = digits[sha[i] >> 4];
        hex[2 * i + 1] = digits[sha[i] & 15];
    }
    hex[64] = '\0';
}
