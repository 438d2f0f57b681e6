/* File path helpers. */
#ifndef MF_BASE_PATH_H
#define MF_BASE_PATH_H

#include <stddef.h>

/* The folder part of path ("." when it has none), into out. */
void mf_path_dirname(const char *path, char *out, size_t out_size);

/* path with the extension of its last component (from its last '.') replaced
 * by ext, or ext appended when it has none ("out.exr", ".png": "out.png"). */
void mf_path_with_ext(const char *path, const char *ext, char *out, size_t out_size);

/* Creates path and its missing parents (mode 0755). Returns 0 or MF_EIO. */
int mf_path_mkdirs(const char *path);

/* Removes path and, when it is a folder, everything under it, following
 * no symbolic link. A path that is not there is no failure. Returns 0 or
 * MF_EIO. */
int mf_path_remove_tree(const char *path);

#define MF_PATH_REL_MAX 1000
#define MF_PATH_COMPONENT_MAX 255
#define MF_PATH_ID_MAX 39

/* 1 when path is safe to place under another folder: relative, 1 to
 * MF_PATH_REL_MAX bytes, '/' only between components of 1 to
 * MF_PATH_COMPONENT_MAX bytes, no component "." or "..", and no byte but
 * letters, digits and " +,-.=@_". Every name a daemon takes from the
 * network to build a path passes this first (docs/security.md). */
int mf_path_is_safe_relative(const char *path);

/* The file a scene names as ref, from a scene in base_dir, into out.
 * With root NULL: ref itself when absolute, else base_dir/ref. With a
 * root (the folder holding exactly a job's submitted files): ref must be
 * relative and, with "." and ".." resolved by name (no link is
 * followed), lie inside root; else MF_EINVAL. */
int mf_path_resolve_inside(const char *base_dir, const char *ref, const char *root, char *out,
                           size_t out_size);

/* 1 when id is 1 to MF_PATH_ID_MAX letters, digits, '-' or '_': safe as
 * one folder name (a job id). */
int mf_path_is_safe_id(const char *id);

#endif
