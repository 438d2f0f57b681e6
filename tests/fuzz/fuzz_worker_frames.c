/* The worker's handling of what a coordinator sends, with no socket: each
 * input gets a fresh worker (its loop, its cache in a fresh folder, one
 * render thread) whose session is on a detached connection
 * (mf_session_attach_detached), fed the input's frames one at a time
 * through the connection's frame reader and the session's on_frame. The
 * first byte's bit 0 picks the session's state: 0 its Hello sent, the
 * handshake waiting for a Challenge; 1 the handshake done with a 1.3
 * coordinator (Lease, LeaseEnd, FetchBegin, Blob, Error are handled).
 * Between frames the loop runs without waiting, then waits only for work
 * queued on the thread pool (a job's scene load), and every write counts
 * as done. The executor thread is not started: leases that get their
 * scene wait to be rendered, so no input depends on how threads
 * interleave. Reconnecting is off (its timer is stopped after each frame:
 * there is no coordinator to reach). Then the worker is destroyed: all
 * must be freed (LeakSanitizer). */
#include <stdint.h>
#include <stdlib.h>

#include "harness.h"
#include "internal.h"
#include "session.h"

#define TARGET "fuzz_worker_frames"

static void settle(struct mf_worker *w)
{
    for (int round = 0; round < 256; round++) {
        int pending = w->conn && w->conn->queued > 0 && !w->conn->closing;
        if (pending)
            mf_conn_detached_written(w->conn);
        uv_run(&w->loop, UV_RUN_NOWAIT);
        while (w->loop.active_reqs.count > 0)
            uv_run(&w->loop, UV_RUN_ONCE);
        uv_timer_stop(&w->retry);
        if (!pending)
            break;
    }
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size);

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    if (size < 1)
        return 0;
    char dir[300], why[300];
    fuzz_fresh_dir(TARGET, dir, sizeof(dir));
    struct mf_worker_options opt;
    mf_worker_options_init(&opt);
    opt.coordinator = "127.0.0.1:1"; /* resolved, never connected to */
    opt.cache_dir = dir;
    opt.name = "fuzz";
    opt.threads = 1;
    opt.frame_limit = 1u << 20;
    struct mf_worker *w;
    if (mf_worker_create(&w, &opt, why, sizeof(why)) < 0) {
        fprintf(stderr, TARGET ": %s\n", why);
        abort();
    }
    uv_timer_stop(&w->heartbeat);
    if (mf_session_attach_detached(w, data[0] & 1) < 0)
        abort();
    settle(w);
    struct mf_conn *c = w->conn;
    size_t off = 1;
    for (int n = 0; off < size && n < FUZZ_MAX_FRAMES && w->conn == c && c; n++) {
        size_t take = fuzz_next_frame(data, size, off);
        mf_conn_feed(c, data + off, take);
        off += take;
        settle(w);
    }
    mf_worker_destroy(w);
    mf_path_remove_tree(dir);
    return 0;
}
