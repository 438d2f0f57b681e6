#include "base/array.h"

#include <stdint.h>
#include <stdlib.h>

#include "base/error.h"

int mf_array_reserve(void **items, size_t *cap, size_t need, size_t elem_size)
{
    if (need <= *cap)
        return 0;
    size_t n = *cap ? *cap : 16;
    while (n < need) {
        if (n > SIZE_MAX / 2)
            return MF_ENOMEM;
        n *= 2;
    }
    if (elem_size != 0 && n > SIZE_MAX / elem_size)
        return MF_ENOMEM;
    void *p = realloc(*items, n * elem_size);
    if (p == NULL)
        return MF_ENOMEM;
    *items = p;
    *cap = n;
    return 0;
}
