/* File path helpers. */
#ifndef MF_BASE_PATH_H
#define MF_BASE_PATH_H

#include <stddef.h>

/* The folder part of path ("." when it has none), into out. */
void mf_path_dirname(const char *path, char *out, size_t out_size);

/* Creates path and its missing parents (mode 0755). Returns 0 or MF_EIO. */
int mf_path_mkdirs(const char *path);

/* 1 when path is relative, not empty, at most 1000 bytes, and has no empty,
 * "." or ".." component: safe to place under another folder. */
int mf_path_is_safe_relative(const char *path);

#endif
