#include "cache.h"

#include <dirent.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>

#include "base/array.h"
#include "base/path.h"
#include "net/blob.h"

struct entry {
    char name[65];
    uint64_t size;
    double used;
};

static int by_use(const void *a, const void *b)
{
    const struct entry *x = a, *y = b;
    return x->used < y->used ? -1 : x->used > y->used;
}

int mf_cache_trim(const char *blob_dir, uint64_t max_bytes,
                  int (*in_use)(void *user, const char *name), void *user)
{
    DIR *d = opendir(blob_dir);
    if (d == NULL)
        return 0;
    struct entry *e = NULL;
    size_t n = 0, cap = 0;
    uint64_t total = 0;
    struct dirent *de;
    while ((de = readdir(d)) != NULL) {
        char path[4400];
        struct stat st;
        snprintf(path, sizeof(path), "%s/%s", blob_dir, de->d_name);
        if (!mf_blob_is_name(de->d_name) || lstat(path, &st) != 0 || !S_ISREG(st.st_mode))
            continue;
        if (mf_array_reserve((void **)&e, &cap, n + 1, sizeof(*e)) < 0)
            break;
        snprintf(e[n].name, sizeof(e[n].name), "%s", de->d_name);
        e[n].size = (uint64_t)st.st_size;
        e[n].used = (double)st.st_mtim.tv_sec + 1e-9 * (double)st.st_mtim.tv_nsec;
        total += e[n].size;
        n++;
    }
    closedir(d);
    if (n > 0)
        qsort(e, n, sizeof(*e), by_use);
    int removed = 0;
    for (size_t i = 0; i < n && total > max_bytes; i++) {
        if (in_use(user, e[i].name))
            continue;
        char path[4400];
        snprintf(path, sizeof(path), "%s/%s", blob_dir, e[i].name);
        if (remove(path) == 0) {
            total -= e[i].size;
            removed++;
        }
    }
    free(e);
    return removed;
}

int mf_cache_sweep_jobs(const char *jobs_dir, int (*in_use)(void *user, const char *job),
                        void *user)
{
    DIR *d = opendir(jobs_dir);
    if (d == NULL)
        return 0;
    int removed = 0;
    struct dirent *de;
    while ((de = readdir(d)) != NULL) {
        if (de->d_name[0] == '.' || in_use(user, de->d_name))
            continue;
        char path[4400];
        snprintf(path, sizeof(path), "%s/%s", jobs_dir, de->d_name);
        removed += mf_path_remove_tree(path) == 0;
    }
    closedir(d);
    return removed;
}
