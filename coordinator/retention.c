#include "retention.h"

#include <dirent.h>
#include <stdio.h>
#include <string.h>
#include <sys/stat.h>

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
