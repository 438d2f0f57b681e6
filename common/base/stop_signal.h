/* What a daemon does with signals: SIGINT and SIGTERM call on_stop (which
 * must be async-signal-safe; the daemons only uv_async_send), and SIGPIPE
 * is ignored so that a peer closing a socket is an error on that socket,
 * not the end of the process. */
#ifndef MF_BASE_STOP_SIGNAL_H
#define MF_BASE_STOP_SIGNAL_H

void mf_stop_signal_install(void (*on_stop)(int sig));

#endif
