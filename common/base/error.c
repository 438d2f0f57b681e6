#include "base/error.h"

#include <string.h>

const char *mf_strerror(int code)
{
    switch (code) {
    case 0:
        return "success";
#define MF_ERRNO_CASE(name, text)                                                                  \
    case MF_E##name:                                                                               \
        return text;
        MF_ERRNO_MAP(MF_ERRNO_CASE)
#undef MF_ERRNO_CASE
    default:
        break;
    }
    /* libuv's codes are negated errno values on Unix. */
    if (code < 0 && code > -4096)
        return strerror(-code);
    return "unknown error";
}
