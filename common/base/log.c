#include "base/log.h"

#include <stdarg.h>
#include <stdio.h>

static enum mf_log_level min_level = MF_LOG_INFO;

void mf_log_set_level(enum mf_log_level level)
{
    min_level = level;
}

void mf_log(enum mf_log_level level, const char *fmt, ...)
{
    static const char *const names[] = {"debug", "info", "warning", "error"};
    if (level < min_level)
        return;
    char msg[2048];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(msg, sizeof(msg), fmt, ap);
    va_end(ap);
    fprintf(stderr, "metrofarm: %s: %s\n", names[level], msg);
}
