/* Film deltas merged off the loop. A delta is admitted on the loop
 * (mf_sched_admit: lease, epoch, sequence, holder, mutation bound), so
 * exactly-once stays where it was; its tiles are then decompressed and
 * added to its group's film on the thread pool, and its mutations and
 * counters are committed back on the loop (mf_sched_commit), where the
 * apply log records it. A group's film has one writer at a time: each
 * group has a queue, and only its head is on the pool. Whatever reads
 * the films on the loop (the statistics, a checkpoint's copy, the final
 * image) waits until none of the job's merges is on the pool: it holds
 * the job's queues (merge_quiet) and runs from the last merge's
 * completion. Items still queued then are admitted but neither in the
 * films nor in the counts, so what is read is consistent; the apply log
 * lists exactly the committed ones before a checkpoint's snapshot line.
 *
 * Memory: the bytes of the items that wait (compressed tiles, a dense
 * delta's floats) are counted in co->merge_bytes; above MERGE_HIGH_BYTES
 * the workers' sockets are no longer read (the frames already read are
 * still handled) until it is below MERGE_LOW_BYTES, so a flood of deltas
 * waits in the workers and the kernel, not here. The decoded floats exist
 * only while an item is on the pool: at most one film's worth per pool
 * thread. */
#include "coord_int.h"

#include <stdlib.h>
#include <string.h>

#include "base/array.h"
#include "base/clock.h"
#include "base/log.h"

#define MERGE_HIGH_BYTES ((size_t)256 << 20)
#define MERGE_LOW_BYTES ((size_t)128 << 20)

struct merge_item *merge_item_new(struct job *j, int group, const struct peer *p)
{
    struct merge_item *m = calloc(1, sizeof(*m));
    if (m == NULL)
        return NULL;
    m->job = j;
    m->group = group;
    m->worker_id = p->worker_id;
    snprintf(m->worker_name, sizeof(m->worker_name), "%s", p->name);
    m->work.data = m;
    return m;
}

void merge_item_free(struct merge_item *m)
{
    if (m == NULL)
        return;
    free(m->bytes);
    free(m->index);
    free(m->start);
    free(m->rgb);
    free(m->patches);
    free(m);
}

int merge_busy(const struct job *j)
{
    return j->merge.in_flight > 0 || j->merge.waiting > 0;
}

/* While the workers are not read, their heartbeats are not either: no
 * lease expires then (lease.c), and each gets a whole timeout again once
 * they are read, so a busy coordinator takes no lease from a worker for
 * its own silence. */
static void set_paused(struct mf_coord *co, int paused)
{
    co->merge_paused = paused;
    for (struct peer *p = co->peers; p; p = p->next)
        if (p->role == METROFARM__V1__ROLE__ROLE_WORKER && p->state == PEER_READY)
            mf_conn_pause(p->conn, paused);
    if (paused)
        return;
    double renew_by = mf_clock_now() + co->opt.lease_timeout;
    for (size_t i = 0; i < co->job_count; i++) {
        struct mf_sched_job *sj = &co->jobs[i]->sj;
        for (size_t k = 0; co->jobs[i]->state == JOB_RUNNING && k < sj->lease_count; k++)
            if (sj->lease[k].worker >= 0 && sj->lease[k].renew_by < renew_by)
                sj->lease[k].renew_by = renew_by;
    }
}

/* Decodes every tile into one buffer, each tile a patch: the film is
 * added to only once all decoded. */
static int decode_tiles(struct merge_item *m)
{
    struct mf_delta_decoder dec;
    size_t most = (size_t)m->grid.tile * (size_t)m->grid.tile * 3;
    int rc = mf_delta_codec_decoder_init(&dec, m->grid.width, m->grid.height, m->grid.tile,
                                         m->codec, m->why, sizeof(m->why));
    if (rc == 0 && m->tile_count > 0) {
        m->rgb = malloc(m->tile_count * most * sizeof(float));
        m->patches = calloc(m->tile_count, sizeof(*m->patches));
        if (m->rgb == NULL || m->patches == NULL)
            rc = -1;
    }
    size_t at = 0;
    for (size_t i = 0; rc == 0 && i < m->tile_count; i++) {
        size_t end = i + 1 < m->tile_count ? m->start[i + 1] : m->byte_count;
        struct mf_delta_rect r;
        rc = mf_delta_codec_decode_tile(&dec, m->index[i], m->bytes + m->start[i],
                                        end - m->start[i], m->rgb + at, &r, m->why, sizeof(m->why));
        m->patches[i] = (struct mf_delta_patch){r.x, r.y, r.w, r.h, m->rgb + at};
        at += (size_t)r.w * (size_t)r.h * 3;
    }
    mf_delta_codec_decoder_close(&dec);
    return rc;
}

/* On the thread pool: the only code that writes this group's film now. */
static void on_merge_work(uv_work_t *w)
{
    struct merge_item *m = w->data;
    struct mf_film *film = &m->job->sj.film[m->group];
    if (m->floats == 0) {
        static const struct mf_delta_patch none;
        if (decode_tiles(m) < 0) {
            m->rc = MF_MERGE_MALFORMED;
            return;
        }
        m->d.patches = m->tile_count ? m->patches : &none;
        m->d.patch_count = m->tile_count;
    } else {
        m->d.rgb = m->rgb;
        m->d.floats = m->floats;
    }
    m->rc = mf_sched_add_film(film, &m->d);
    if (m->rc != MF_MERGE_APPLIED)
        snprintf(m->why, sizeof(m->why), "malformed film");
}

static void on_merge_done(uv_work_t *w, int status);

static void dispatch(struct job *j, int g)
{
    struct merge_state *s = &j->merge;
    struct merge_item *m = s->head[g];
    if (m == NULL || s->busy[g] || s->hold)
        return;
    s->head[g] = m->next;
    if (s->head[g] == NULL)
        s->tail[g] = NULL;
    s->waiting--;
    m->next = NULL;
    if (uv_queue_work(&j->co->loop, &m->work, on_merge_work, on_merge_done) < 0) {
        /* Only with a bad loop: merged here instead, on the loop. */
        on_merge_work(&m->work);
        s->in_flight++;
        s->busy[g] = 1;
        on_merge_done(&m->work, 0);
        return;
    }
    s->in_flight++;
    s->busy[g] = 1;
}

static void credit(struct job *j, const struct merge_item *m)
{
    struct peer *w = server_find_worker(j->co, m->worker_id);
    if (w)
        w->window_mutations += m->d.mutations;
    for (size_t i = 0; i < j->worker_count; i++)
        if (j->workers[i].worker_id == m->worker_id) {
            j->workers[i].mutations += m->d.mutations;
            return;
        }
    if (mf_array_reserve((void **)&j->workers, &j->worker_cap, j->worker_count + 1,
                         sizeof(*j->workers)) < 0)
        return;
    struct job_worker *jw = &j->workers[j->worker_count++];
    jw->worker_id = m->worker_id;
    snprintf(jw->name, sizeof(jw->name), "%s", m->worker_name);
    jw->mutations = m->d.mutations;
}

static void commit(struct job *j, struct merge_item *m)
{
    if (m->rc == MF_MERGE_APPLIED) {
        mf_sched_commit(&j->sj, m->group, &m->d);
        credit(j, m);
        checkpoint_note(j->co, "apply %s %llu %llu %llu %llu\n", j->id,
                        (unsigned long long)m->d.lease, (unsigned long long)m->d.epoch,
                        (unsigned long long)m->d.sequence, (unsigned long long)m->d.mutations);
    } else {
        j->sj.counts.malformed++;
        mf_log_warn("coordinator: job %s: delta of lease %llu from %s not applied: %s", j->id,
                    (unsigned long long)m->d.lease, m->worker_name, m->why);
    }
    double latency = mf_clock_now() - m->d.now;
    j->merge.merged++;
    j->merge.latency_sum += latency;
    if (latency > j->merge.latency_max)
        j->merge.latency_max = latency;
}

/* Nothing of j on the pool: the readers that waited run, then the queues
 * go on, and an end that waited for everything runs once nothing is left. */
static void on_idle(struct job *j)
{
    struct merge_state *s = &j->merge;
    if (s->hold) {
        s->hold = 0;
        unsigned wants = s->wants;
        s->wants &= MERGE_WANT_END;
        if ((wants & MERGE_WANT_STATS) && j->state == JOB_RUNNING)
            finish_stats_now(j);
        if ((wants & MERGE_WANT_CHECKPOINT) && j->state == JOB_RUNNING)
            checkpoint_start(j);
    }
    for (int g = 0; g < j->sj.groups && g < MERGE_MAX_GROUPS && !s->hold; g++)
        dispatch(j, g);
    if (!merge_busy(j) && (s->wants & MERGE_WANT_END)) {
        s->wants &= ~(unsigned)MERGE_WANT_END;
        finish_end_now(j);
    }
}

static void on_merge_done(uv_work_t *w, int status)
{
    struct merge_item *m = w->data;
    struct job *j = m->job;
    struct mf_coord *co = j->co;
    struct merge_state *s = &j->merge;
    int g = m->group;
    if (status < 0) {
        m->rc = MF_MERGE_MALFORMED;
        snprintf(m->why, sizeof(m->why), "cancelled");
    }
    commit(j, m);
    s->in_flight--;
    s->busy[g] = 0;
    co->merge_bytes -= m->held;
    merge_item_free(m);
    if (s->in_flight == 0)
        on_idle(j);
    else
        dispatch(j, g);
    if (co->merge_paused && co->merge_bytes < MERGE_LOW_BYTES)
        set_paused(co, 0);
}

void merge_submit(struct merge_item *m)
{
    struct job *j = m->job;
    struct mf_coord *co = j->co;
    struct merge_state *s = &j->merge;
    int g = m->group;
    m->held = sizeof(*m) + m->byte_count + m->floats * sizeof(float) +
              m->tile_count * (sizeof(*m->index) + sizeof(*m->start));
    co->merge_bytes += m->held;
    if (s->tail[g])
        s->tail[g]->next = m;
    else
        s->head[g] = m;
    s->tail[g] = m;
    s->waiting++;
    dispatch(j, g);
    if (!co->merge_paused && co->merge_bytes > MERGE_HIGH_BYTES) {
        mf_log(MF_LOG_DEBUG, "coordinator: %zu MiB of deltas waiting to merge: not reading workers",
               co->merge_bytes >> 20);
        set_paused(co, 1);
    }
}

void merge_hold_begin(struct job *j)
{
    j->merge.in_flight++;
    j->merge.hold = 1;
}

void merge_hold_end(struct job *j)
{
    if (--j->merge.in_flight == 0)
        on_idle(j);
}

int merge_quiet(struct job *j, enum merge_want want)
{
    struct merge_state *s = &j->merge;
    if (s->in_flight == 0)
        return 1;
    s->hold = 1;
    s->wants |= (unsigned)want;
    return 0;
}

int merge_drained(struct job *j)
{
    if (!merge_busy(j))
        return 1;
    j->merge.wants |= MERGE_WANT_END;
    return 0;
}

void merge_unapplied_marks(const struct job *j, struct mf_store_lease_mark *marks, size_t n)
{
    const struct merge_state *s = &j->merge;
    for (int g = 0; g < MERGE_MAX_GROUPS && s->waiting > 0; g++)
        for (const struct merge_item *m = s->head[g]; m; m = m->next)
            for (size_t i = 0; i < n; i++)
                if (marks[i].lease == m->d.lease && marks[i].epoch == m->d.epoch &&
                    marks[i].sequence >= m->d.sequence)
                    marks[i].sequence = m->d.sequence - 1;
}
