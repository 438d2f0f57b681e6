#include "base/array.h"

#include <stdint.h>
#include <stdlib.h>
#include <string.h>
#include <sys/mman.h>

#include "base/error.h"

/* The doubling capacity (from 16) that holds need elements of elem_size
 * bytes: 0 with *n set, or MF_ENOMEM when its bytes would overflow. */
static int grown(size_t cap, size_t need, size_t elem_size, size_t *n)
{
    *n = cap ? cap : 16;
    while (*n < need) {
        if (*n > SIZE_MAX / 2)
            return MF_ENOMEM;
        *n *= 2;
    }
    return elem_size != 0 && *n > SIZE_MAX / elem_size ? MF_ENOMEM : 0;
}

int mf_array_reserve(void **items, size_t *cap, size_t need, size_t elem_size)
{
    size_t n;
    if (need <= *cap)
        return 0;
    if (grown(*cap, need, elem_size, &n) < 0)
        return MF_ENOMEM;
    void *p = realloc(*items, n * elem_size);
    if (p == NULL)
        return MF_ENOMEM;
    *items = p;
    *cap = n;
    return 0;
}

void *mf_alloc_lines(size_t n)
{
    size_t bytes = n > 0 ? n : 1;
    if (bytes > SIZE_MAX - MF_CACHE_LINE)
        return NULL;
    bytes = (bytes + MF_CACHE_LINE - 1) / MF_CACHE_LINE * MF_CACHE_LINE;
    void *p = aligned_alloc(MF_CACHE_LINE, bytes);
    if (p)
        memset(p, 0, bytes);
    return p;
}

#define HUGE_PAGE ((size_t)2 << 20)

void *mf_alloc_film(size_t n)
{
    size_t bytes = n > 0 ? n : 1;
    if (bytes > SIZE_MAX - HUGE_PAGE)
        return NULL;
    if (bytes < 2 * HUGE_PAGE) {
        bytes = (bytes + MF_CACHE_LINE - 1) / MF_CACHE_LINE * MF_CACHE_LINE;
        return aligned_alloc(MF_CACHE_LINE, bytes);
    }
    bytes = (bytes + HUGE_PAGE - 1) / HUGE_PAGE * HUGE_PAGE;
    void *p = aligned_alloc(HUGE_PAGE, bytes);
    /* Only advice: without huge pages the block works as any other. */
#ifdef MADV_HUGEPAGE
    if (p)
        (void)madvise(p, bytes, MADV_HUGEPAGE);
#endif
    return p;
}

int mf_array_reserve_lines(void **items, size_t *cap, size_t need, size_t elem_size)
{
    size_t n;
    if (need <= *cap)
        return 0;
    if (grown(*cap, need, elem_size, &n) < 0)
        return MF_ENOMEM;
    void *p = mf_alloc_lines(n * elem_size);
    if (p == NULL)
        return MF_ENOMEM;
    if (*items)
        memcpy(p, *items, *cap * elem_size);
    free(*items);
    *items = p;
    *cap = n;
    return 0;
}
