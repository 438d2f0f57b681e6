/* Growable arrays: the one amortized-doubling rule every module uses. */
#ifndef MF_BASE_ARRAY_H
#define MF_BASE_ARRAY_H

#include <stddef.h>

/* Grows *items (elem_size bytes each, *cap of them) so that it holds at
 * least need elements; capacity doubles from 16. On failure returns
 * MF_ENOMEM and leaves *items and *cap as they were. */
int mf_array_reserve(void **items, size_t *cap, size_t need, size_t elem_size);

#endif
