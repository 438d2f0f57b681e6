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

static int safe_byte(char ch)
{
    return (ch >= 'a' && ch <= 'z') || (ch >= 'A' && ch <= 'Z') || (ch >= '0' && ch <= '9') ||
           strchr(" +,-.=@_", ch) != NULL;
}

int mf_path_is_safe_relative(const char *path)
{
    if (path == NULL || path[0] == '\0' || strlen(path) > MF_PATH_REL_MAX)
        return 0;
    const char *s = path;
    for (;;) {
        size_t n = 0;
        while (s[n] != '\0' && s[n] != '/') {
            if (!safe_byte(s[n]))
                return 0;
            n++;
        }
        if (n == 0 || n > MF_PATH_COMPONENT_MAX || (n == 1 && s[0] == '.') ||
            (n == 2 && s[0] == '.' && s[1] == '.'))
            return 0; /* also a leading '/' (absolute), "//" and a trailing '/' */
        if (s[n] == '\0')
            return 1;
        s += n + 1;
    }
}

int mf_path_is_safe_id(const char *id)
{
    if (id == NULL)
        return 0;
    size_t n = 0;
    for (; id[n] != '\0'; n++)
        if (n >= MF_PATH_ID_MAX || !(safe_byte(id[n]) && strchr(" +,.=@", id[n]) == NULL))
            return 0;
    return n > 0;
}
