/* The worker's life cycle: options, creating its state and the cache
 * folder, running the loop and the executor, and freeing what is left. */
#include "worker.h"

#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include "base/error.h"
#include "base/path.h"
#include "executor.h"
#include "fetch.h"
#include "internal.h"
#include "net/local_film.h"
#include "net/tls.h"
#include "render/runner.h"
#include "session.h"
#include "wdelta.h"
#include "wjob.h"
#include "wlease.h"

void mf_worker_options_init(struct mf_worker_options *opt)
{
    memset(opt, 0, sizeof(*opt));
    opt->coordinator = "127.0.0.1:7878";
    opt->delta_seconds = 1.0;
    opt->queue_cap = 256u << 20;
    opt->frame_limit = MF_FRAME_DEFAULT_LIMIT;
    opt->backoff_max = 10.0;
}

static void default_cache(char *out, size_t n)
{
    const char *xdg = getenv("XDG_CACHE_HOME"), *home = getenv("HOME");
    if (xdg && xdg[0])
        snprintf(out, n, "%s/metrofarm", xdg);
    else if (home && home[0])
        snprintf(out, n, "%s/.cache/metrofarm", home);
    else
        snprintf(out, n, "/tmp/metrofarm-cache-%d", (int)getuid());
}

int mf_worker_create(struct mf_worker **out, const struct mf_worker_options *opt, char *why,
                     size_t why_len)
{
    struct mf_worker *w = calloc(1, sizeof(*w));
    if (w == NULL)
        return MF_ENOMEM;
    w->opt = *opt;
    int rc = mf_net_resolve(opt->coordinator, &w->addr, why, why_len);
    if (rc == 0 && opt->token_file)
        rc = mf_auth_read_token(opt->token_file, w->token, why, why_len);
    if (rc == 0)
        rc = mf_tls_ctx_for_coordinator(&w->tls, (struct sockaddr *)&w->addr, opt->tls, w->token,
                                        "worker", why, why_len);
    if (rc < 0) {
        free(w);
        return rc;
    }
    w->threads = opt->threads > 0 ? opt->threads : mf_runner_cpu_count();
    if (opt->name)
        snprintf(w->name, sizeof(w->name), "%s", opt->name);
    else {
        char host[64] = "worker";
        gethostname(host, sizeof(host) - 1);
        snprintf(w->name, sizeof(w->name), "%s-%d", host, (int)getpid());
    }
    if (opt->cache_dir)
        snprintf(w->cache, sizeof(w->cache), "%s", opt->cache_dir);
    else
        default_cache(w->cache, sizeof(w->cache));
    snprintf(w->blob_dir, sizeof(w->blob_dir), "%s/blobs", w->cache);
    if (mf_path_mkdirs(w->blob_dir) < 0) {
        snprintf(why, why_len, "cannot create the scene cache %s", w->blob_dir);
        mf_tls_ctx_destroy(w->tls);
        free(w);
        return MF_EIO;
    }
    pthread_mutex_init(&w->lock, NULL);
    pthread_cond_init(&w->cond, NULL);
    atomic_init(&w->queued_bytes, 0);
    atomic_init(&w->tiled, 0);
    uv_loop_init(&w->loop);
    mf_session_init(w);
    *out = w;
    return 0;
}

int mf_worker_run(struct mf_worker *w)
{
    int rc = mf_executor_start(w);
    if (rc < 0)
        return rc;
    mf_session_start(w);
    uv_run(&w->loop, UV_RUN_DEFAULT);
    return w->exit_code;
}

void mf_worker_stop(struct mf_worker *w)
{
    uv_async_send(&w->stop_async);
}

void mf_worker_destroy(struct mf_worker *w)
{
    if (w == NULL)
        return;
    mf_executor_stop(w);
    mf_session_close(w);
    uv_run(&w->loop, UV_RUN_DEFAULT);
    uv_loop_close(&w->loop);
    mf_wlease_drop_all(w);
    mf_fetch_drop_all(w);
    for (struct wlease *l = w->leases; l;) {
        struct wlease *next = l->next;
        mf_wlease_destroy(l);
        l = next;
    }
    for (struct wjob *j = w->jobs; j;) {
        struct wjob *next = j->next;
        mf_wjob_destroy(j);
        j = next;
    }
    for (struct wdelta *m = w->out_head; m;) {
        struct wdelta *next = m->next;
        mf_wdelta_free(m);
        m = next;
    }
    mf_local_film_drop(w);
    pthread_mutex_destroy(&w->lock);
    pthread_cond_destroy(&w->cond);
    mf_tls_ctx_destroy(w->tls);
    free(w);
}
