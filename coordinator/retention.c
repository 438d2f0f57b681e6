#define _XOPEN_SOURCE 700
#include "retention.h"

#include <dirent.h>
#include <errno.h>
#include <ftw.h>
#include <stdio.h>
#include <string.h>
#include <sys/stat.h>

#include "base/error.h"

static int remove_entry(const char *path, const struct stat *st, int flag, struct FTW *ftw)
{
    (void)st;
    (void)flag;
    (void)ftw;
    return remove(path) == 0 || errno == ENOENT ? 0 : -1;
}

int mf_retention_remove_tree(const char *path)
{
    struct stat st;
    if (lstat(path, &st) != 0)
        return errno == ENOENT ? 0 : MF_EIO;
    return nftw(path, remove_entry, 16, FTW_DEPTH | FTW_PHYS) == 0 ? 0 : MF_EIO;
}

static int is_blob_name(const char *name)
{
    size_t n = strspn(name, "0123456789abcdef");
    return n == 64 && name[n] == '\0';
}

int mf_retention_sweep_blobs(const char *blob_dir, double cutoff,
                             int (*in_use)(void *user, const char *name), void *user)
{
    DIR *d = opendir(blob_dir);
    if (d == NULL)
        return 0;
    int removed = 0;
    struct dirent *de;
    while ((de = readdir(d)) != NULL) {
        int blob = is_blob_name(de->d_name);
        if (!blob && strncmp(de->d_name, ".part-", 6) != 0)
            continue;
        char path[4400];
        snprintf(path, sizeof(path), "%s/%s", blob_dir, de->d_name);
        struct stat st;
        if (lstat(path, &st) != 0 || !S_ISREG(st.st_mode) || (double)st.st_mtime >= cutoff)
            continue;
        if (blob && in_use(user, de->d_name))
            continue;
        removed += remove(path) == 0;
    }
    closedir(d);
    return removed;
}
