#include "retention.h"

#include <dirent.h>
#include <stdio.h>
#include <string.h>
#include <sys/stat.h>

#include "net/blob.h"

int mf_retention_sweep_blobs(const char *blob_dir, double cutoff,
                             int (*in_use)(void *user, const char *name), void *user)
{
    DIR *d = opendir(blob_dir);
    if (d == NULL)
        return 0;
    int removed = 0;
    struct dirent *de;
    while ((de = readdir(d)) != NULL) {
        int blob = mf_blob_is_name(de->d_name);
        if (!blob && strncmp(de->d_name, MF_BLOB_PART_PREFIX, strlen(MF_BLOB_PART_PREFIX)) != 0)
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
