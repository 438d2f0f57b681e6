/* Chains' states handed back with their leases (protocol 1.4): checked on
 * receipt, kept per chain with the job, and carried by the chains' next
 * lease, so that they continue where their last holder left them instead
 * of restarting from their pool samples (design section 7). A state that
 * does not pass its checks is refused with one logged line per delta and
 * its chain restarts from its pool sample; the connection stays. */
#include "coord_int.h"

#include <stdlib.h>
#include <string.h>

#include "base/error.h"
#include "base/log.h"

/* Whether chain id is one of lease l's: in its group and its slice. */
static int in_lease(const struct mf_sched_job *sj, const struct mf_lease *l, uint64_t id)
{
    if (id >= (uint64_t)sj->chains || id % (uint64_t)sj->groups != (uint64_t)l->group)
        return 0;
    uint64_t at = id / (uint64_t)sj->groups;
    return at >= (uint64_t)l->first && at < (uint64_t)l->first + (uint64_t)l->count;
}

/* One state: 0 kept, or MF_EPROTO / MF_ENOMEM with why. seen marks the
 * lease's chains already handed back in this delta. */
static int take_one(struct job *j, const struct mf_lease *l, const Metrofarm__V1__ChainState *m,
                    uint8_t *seen, char *why, size_t n)
{
    struct mf_chain_state view;
    if (mf_wire_chain_state_from_msg(&view, m, why, n) < 0)
        return MF_EPROTO;
    if (!in_lease(&j->sj, l, view.id)) {
        snprintf(why, n, "chain %llu is not one of the lease's", (unsigned long long)view.id);
        return MF_EPROTO;
    }
    size_t at = (size_t)(view.id / (uint64_t)j->sj.groups) - (size_t)l->first;
    if (seen[at]) {
        snprintf(why, n, "chain %llu is handed back twice", (unsigned long long)view.id);
        return MF_EPROTO;
    }
    seen[at] = 1;
    struct handback *h = &j->handback[view.id];
    struct mf_chain_state copy;
    if (mf_chain_state_copy(&copy, &view) < 0) {
        snprintf(why, n, "out of memory");
        return MF_ENOMEM;
    }
    mf_chain_state_close(&h->s);
    h->s = copy;
    h->present = 1;
    h->issued = 0;
    return 0;
}

void handback_take(struct peer *p, struct job *j, const struct mf_lease *l,
                   const Metrofarm__V1__FilmDelta *d)
{
    if (d->n_chains == 0)
        return;
    if (j->handback == NULL)
        j->handback = calloc((size_t)j->sj.chains, sizeof(*j->handback));
    uint8_t *seen = calloc((size_t)l->count, 1);
    if (j->handback == NULL || seen == NULL) {
        free(seen);
        mf_log_error("coordinator: job %s: out of memory for %zu handed-back chain states; "
                     "their chains restart from their pool samples",
                     j->id, d->n_chains);
        j->sj.counts.handbacks_refused += d->n_chains;
        return;
    }
    size_t refused = 0;
    char why[200], first[300] = "";
    for (size_t i = 0; i < d->n_chains; i++) {
        if (take_one(j, l, d->chains[i], seen, why, sizeof(why)) == 0) {
            j->sj.counts.chains_handed_back++;
            continue;
        }
        if (refused++ == 0)
            snprintf(first, sizeof(first), "state %zu: %s", i + 1, why);
    }
    free(seen);
    j->sj.counts.handbacks_refused += refused;
    if (refused > 0)
        mf_log_warn("coordinator: job %s: refused %zu of the %zu chain states worker %s handed "
                    "back with lease %llu (%s); those chains restart from their pool samples",
                    j->id, refused, d->n_chains, p->name, (unsigned long long)l->id, first);
}

void handback_seed(struct job *j, int k, Metrofarm__V1__ChainSeed *seed,
                   Metrofarm__V1__ChainState *msg, Metrofarm__V1__PssStream *streams,
                   Metrofarm__V1__PssStream **ptrs)
{
    if (j->handback == NULL || k < 0 || k >= j->sj.chains || !j->handback[k].present)
        return;
    struct handback *h = &j->handback[k];
    mf_wire_chain_state_to_msg(msg, streams, ptrs, &h->s);
    seed->state = msg;
    /* Its own random numbers continue once; a second issue of the same
     * state (its holder was lost) goes on from it with fresh ones. */
    seed->continue_rng = !h->issued;
    h->issued = 1;
}

void handback_free(struct job *j)
{
    if (j->handback)
        for (int k = 0; k < j->sj.chains; k++)
            mf_chain_state_close(&j->handback[k].s);
    free(j->handback);
    j->handback = NULL;
}
