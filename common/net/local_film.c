#include "net/local_film.h"

#include <pthread.h>
#include <stdatomic.h>
#include <stdlib.h>
#include <string.h>

#include "base/error.h"

struct entry {
    struct entry *next;
    uint64_t token, session;
    const void *owner;
    float *rgb;
    size_t floats;
};

static pthread_mutex_t lock = PTHREAD_MUTEX_INITIALIZER;
static struct entry *entries;
static uint64_t last_token;

/* The key, as the hex text mf_auth_mac takes; drawn on first use. */
static char key[2 * MF_NONCE_BYTES + 1];
static int key_rc = MF_EIO;
static pthread_once_t key_once = PTHREAD_ONCE_INIT;

static void draw_key(void)
{
    uint8_t raw[MF_NONCE_BYTES];
    if (mf_auth_nonce(raw) < 0)
        return;
    static const char hex[] = "0123456789abcdef";
    for (int i = 0; i < MF_NONCE_BYTES; i++) {
        key[2 * i] = hex[raw[i] >> 4];
        key[2 * i + 1] = hex[raw[i] & 15];
    }
    key[2 * MF_NONCE_BYTES] = '\0';
    key_rc = 0;
}

/* What a MAC covers: its side's label (no other MAC of the protocol
 * starts so), then the nonce. */
static const char *const labels[] = {"metrofarm/v1 same process worker",
                                     "metrofarm/v1 same process coordinator"};
#define LABEL_MAX 40
_Static_assert(sizeof("metrofarm/v1 same process coordinator") <= LABEL_MAX,
               "a label longer than its buffer");

static size_t label_nonce(enum mf_local_side side, const uint8_t nonce[MF_NONCE_BYTES],
                          uint8_t *out)
{
    size_t n = strlen(labels[side]);
    memcpy(out, labels[side], n);
    memcpy(out + n, nonce, MF_NONCE_BYTES);
    return n + MF_NONCE_BYTES;
}

int mf_local_film_prove(enum mf_local_side side, const uint8_t nonce[MF_NONCE_BYTES],
                        uint8_t mac[MF_MAC_BYTES])
{
    pthread_once(&key_once, draw_key);
    if (key_rc < 0)
        return key_rc;
    uint8_t msg[LABEL_MAX + MF_NONCE_BYTES];
    mf_auth_mac(key, msg, label_nonce(side, nonce, msg), mac);
    return 0;
}

int mf_local_film_check(enum mf_local_side side, const uint8_t nonce[MF_NONCE_BYTES],
                        const uint8_t *mac, size_t mac_len)
{
    pthread_once(&key_once, draw_key);
    if (key_rc < 0 || mac == NULL)
        return 0;
    uint8_t msg[LABEL_MAX + MF_NONCE_BYTES];
    return mf_auth_check(key, msg, label_nonce(side, nonce, msg), mac, mac_len);
}

uint64_t mf_local_film_next_session(void)
{
    static atomic_uint_fast64_t last_session;
    return atomic_fetch_add(&last_session, 1) + 1;
}

uint64_t mf_local_film_put(const void *owner, uint64_t session, float *rgb, size_t floats)
{
    struct entry *e = malloc(sizeof(*e));
    if (e == NULL)
        return 0;
    pthread_mutex_lock(&lock);
    uint64_t token = ++last_token;
    *e = (struct entry){entries, token, session, owner, rgb, floats};
    entries = e;
    pthread_mutex_unlock(&lock);
    return token;
}

float *mf_local_film_take(uint64_t token, uint64_t session, size_t *floats)
{
    float *rgb = NULL;
    pthread_mutex_lock(&lock);
    for (struct entry **pe = &entries; *pe; pe = &(*pe)->next)
        if ((*pe)->token == token) {
            struct entry *e = *pe;
            if (e->session != session)
                break;
            *pe = e->next;
            rgb = e->rgb;
            *floats = e->floats;
            free(e);
            break;
        }
    pthread_mutex_unlock(&lock);
    return rgb;
}

size_t mf_local_film_bytes(const void *owner)
{
    size_t bytes = 0;
    pthread_mutex_lock(&lock);
    for (const struct entry *e = entries; e; e = e->next)
        if (e->owner == owner)
            bytes += e->floats * sizeof(float);
    pthread_mutex_unlock(&lock);
    return bytes;
}

void mf_local_film_drop(const void *owner)
{
    pthread_mutex_lock(&lock);
    for (struct entry **pe = &entries; *pe;) {
        struct entry *e = *pe;
        if (e->owner == owner) {
            *pe = e->next;
            free(e->rgb);
            free(e);
        } else {
            pe = &e->next;
        }
    }
    pthread_mutex_unlock(&lock);
}
