/* Minimal leveled logging to stderr. Thread-safe: each message is written
 * with one fprintf call. */
#ifndef MF_BASE_LOG_H
#define MF_BASE_LOG_H

enum mf_log_level { MF_LOG_DEBUG, MF_LOG_INFO, MF_LOG_WARN, MF_LOG_ERROR };

/* Messages below this level are dropped; the default is MF_LOG_INFO. Set it
 * once at start-up, before threads start. */
void mf_log_set_level(enum mf_log_level level);

void mf_log(enum mf_log_level level, const char *fmt, ...) __attribute__((format(printf, 2, 3)));

#define mf_log_warn(...) mf_log(MF_LOG_WARN, __VA_ARGS__)
#define mf_log_error(...) mf_log(MF_LOG_ERROR, __VA_ARGS__)
#define mf_log_info(...) mf_log(MF_LOG_INFO, __VA_ARGS__)

#endif
