#define _XOPEN_SOURCE 700
#include "base/path.h"

#include <errno.h>
#include <ftw.h>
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

void mf_path_with_ext(const char *path, const char *ext, char *out, size_t out_size)
{
    snprintf(out, out_size, "%s", path);
    char *dot = strrchr(out, '.'), *slash = strrchr(out, '/');
    if (dot && (!slash || dot > slash))
        *dot = '\0';
    size_t len = strlen(out);
    snprintf(out + len, out_size - len, "%s", ext);
}

static int remove_entry(const char *path, const struct stat *st, int flag, struct FTW *ftw)
{
    (void)st;
    (void)flag;
    (void)ftw;
    /* Something else removing the same tree at once is no failure. */
    return remove(path) == 0 || errno == ENOENT ? 0 : -1;
}

int mf_path_remove_tree(const char *path)
{
    struct stat st;
    if (lstat(path, &st) != 0)
        return errno == ENOENT ? 0 : MF_EIO;
    return nftw(path, remove_entry, 16, FTW_DEPTH | FTW_PHYS) == 0 ? 0 : MF_EIO;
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

/* "." and ".." resolved by name, repeated and trailing '/' dropped; MF_EINVAL
 * when ".." would climb above the path's start. */
static int normalize(const char *in, char *out, size_t n)
{
    size_t len = 0;
    int absolute = in[0] == '/';
    if (absolute && n > 1)
        out[len++] = '/';
    for (const char *s = in; *s;) {
        while (*s == '/')
            s++;
        const char *e = s;
        while (*e && *e != '/')
            e++;
        size_t k = (size_t)(e - s);
        if (k == 0 || (k == 1 && s[0] == '.')) {
            /* nothing */
        } else if (k == 2 && s[0] == '.' && s[1] == '.') {
            if (len <= (size_t)absolute)
                return MF_EINVAL;
            while (len > (size_t)absolute && out[len - 1] != '/')
                len--;
            if (len > (size_t)absolute)
                len--; /* the '/' before the dropped component */
        } else {
            if (len + k + 2 > n)
                return MF_EINVAL;
            if (len > (size_t)absolute)
                out[len++] = '/';
            memcpy(out + len, s, k);
            len += k;
        }
        s = e;
    }
    if (len >= n)
        return MF_EINVAL;
    out[len] = '\0';
    return 0;
}

int mf_path_resolve_inside(const char *base_dir, const char *ref, const char *root, char *out,
                           size_t out_size)
{
    if (root == NULL) {
        if (ref[0] == '/' || base_dir == NULL || base_dir[0] == '\0')
            snprintf(out, out_size, "%s", ref);
        else
            snprintf(out, out_size, "%s/%s", base_dir, ref);
        return 0;
    }
    if (ref[0] == '/' || ref[0] == '\0' || base_dir == NULL)
        return MF_EINVAL;
    char joined[8400], top[4200];
    snprintf(joined, sizeof(joined), "%s/%s", base_dir, ref);
    if (normalize(joined, out, out_size) < 0 || normalize(root, top, sizeof(top)) < 0)
        return MF_EINVAL;
    size_t k = strlen(top);
    return strncmp(out, top, k) == 0 && out[k] == '/' && out[k + 1] != '\0' ? 0 : MF_EINVAL;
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
