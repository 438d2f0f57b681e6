/* The dashboard's files, built into the binary from coordinator/web/ by
 * coordinator/web/embed.cmake (the table is generated in the build tree). */
#ifndef MF_COORD_HTTP_WEB_H
#define MF_COORD_HTTP_WEB_H

#include <stddef.h>

struct http_web_file {
    const char *path, *type;
    const unsigned char *data; /* static; len bytes */
    size_t len;
};

/* The file served at url ("/" is index.html), or NULL. */
const struct http_web_file *http_web_find(const char *url);

#endif
