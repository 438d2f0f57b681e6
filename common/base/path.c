#include "base/path.h"

#include <errno.h>
#include <stdio.h>
#include <string.h>
#include <sys/stat.h>

#include "base/error.h"

void mf_path_dirname(const char *path, char *out, size_t out_size)
{
    const char *slash = strrchr(path, '/');
    if (slash == NULL)
        snprintf(out, out_size, ".");
    else if (slash == path)
        snprintf(out, out_size, "/");
    else
        snprintf(out, out_size, "%.*s", (int)(slash - path), path);
}

int mf_path_mkdirs(const char *path)
{
    char tmp[4200];
    if (strlen(path) >= sizeof(tmp))
        return MF_EIO;
    snprintf(tmp, sizeof(tmp), "%s", path);
    for (char *s = tmp + 1; *s; s++)
        if (*s == '/') {
            *s = '\0';
            if (mkdir(tmp, 0755) != 0 && errno != EEXIST)
                return MF_EIO;
            *s = '/';
        }
    return mkdir(tmp, 0755) != 0 && errno != EEXIST ? MF_EIO : 0;
}

int mf_path_is_safe_relative(const char *path)
{
    if (path == NULL || path[0] == '\0' || path[0] == '/' || strlen(path) > 1000)
        return 0;
    const char *s = path;
    while (*s) {
        const char *e = strchr(s, '/');
        size_t n = e ? (size_t)(e - s) : strlen(s);
        if (n == 0 || (n == 2 && s[0] == '.' && s[1] == '.') || (n == 1 && s[0] == '.'))
            return 0;
        s += n + (e ? 1 : 0);
    }
    return 1;
}
