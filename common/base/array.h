/* Growable arrays: the one amortized-doubling rule every module uses. */
#ifndef MF_BASE_ARRAY_H
#define MF_BASE_ARRAY_H

#include <stddef.h>

/* Grows *items (elem_size bytes each, *cap of them) so that it holds at
 * least need elements; capacity doubles from 16. On failure returns
 * MF_ENOMEM and leaves *items and *cap as they were. */
int mf_array_reserve(void **items, size_t *cap, size_t need, size_t elem_size);
/* The same for an array one thread writes while others run beside it: the
 * block starts on a cache line and ends on one (MF_CACHE_LINE), so no
 * other allocation shares a line with it. Free with free(). */
int mf_array_reserve_lines(void **items, size_t *cap, size_t need, size_t elem_size);
/* n zeroed bytes in whole cache lines of their own (NULL when out of
 * memory); free with free(). */
void *mf_alloc_lines(size_t n);
/* n bytes (not zeroed) for a film-sized buffer; free with free(). From 4
 * MiB on, the block is in whole 2-MiB pages and asks the kernel for huge
 * pages (transparent huge pages, where the kernel grants them on
 * request): a megapixel film is then 13 pages, not 6,144, to fault in,
 * zero and keep in the TLB while splats land all over it. Smaller blocks
 * start on a cache line. NULL when out of memory. */
void *mf_alloc_film(size_t n);

#define MF_CACHE_LINE 64

#endif
