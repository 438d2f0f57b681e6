#include "base/stop_signal.h"

#include <signal.h>
#include <string.h>

void mf_stop_signal_install(void (*on_stop)(int sig))
{
    struct sigaction sa;
    memset(&sa, 0, sizeof(sa));
    sa.sa_handler = on_stop;
    sigaction(SIGINT, &sa, NULL);
    sigaction(SIGTERM, &sa, NULL);
    signal(SIGPIPE, SIG_IGN);
}
