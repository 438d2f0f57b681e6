/* File path helpers. */
#ifndef MF_BASE_PATH_H
#define MF_BASE_PATH_H

#include <stddef.h>

/* The folder part of path ("." when it has none), into out. */
void mf_path_dirname(const char *path, char *out, size_t out_size);

#endif
