#include "base/fanout.h"

#include <pthread.h>

int mf_fan_out(int n, void *(*fn)(void *), void *args, size_t stride)
{
    pthread_t tids[MF_FANOUT_MAX];
    char *base = args;
    if (n > MF_FANOUT_MAX)
        n = MF_FANOUT_MAX;
    int started = 1;
    while (started < n &&
           pthread_create(&tids[started], NULL, fn, base + (size_t)started * stride) == 0)
        started++;
    fn(base);
    for (int t = 1; t < started; t++)
        pthread_join(tids[t], NULL);
    return started;
}
