/* Owns the layout of what the client commands print: the status table and
 * block, the workers table, and the JSON form of each. */
#include "status_view.h"

#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/ioctl.h>
#include <unistd.h>

#include "net/wire.h"

/* A group's region deviations, null where unknown (JSON has no NaN). */
static json_t *region_z_json(const Metrofarm__V1__GroupEstimate *g)
{
    json_t *a = json_array();
    for (size_t r = 0; r < g->n_region_z; r++)
        json_array_append_new(a,
                              isfinite(g->region_z[r]) ? json_real(g->region_z[r]) : json_null());
    return a;
}

json_t *mf_status_view_json(const Metrofarm__V1__JobStatus *s)
{
    json_t *groups = json_array(), *workers = json_array();
    for (size_t i = 0; i < s->n_groups; i++)
        json_array_append_new(
            groups,
            json_pack("{s:i, s:I, s:f, s:f, s:o}", "group", (int)s->groups[i]->group, "mutations",
                      (json_int_t)s->groups[i]->mutations, "mean", s->groups[i]->mean, "rel_rms",
                      s->groups[i]->rel_rms, "region_z", region_z_json(s->groups[i])));
    for (size_t i = 0; i < s->n_workers; i++)
        json_array_append_new(workers,
                              json_pack("{s:s, s:f, s:i}", "name", s->workers[i]->name,
                                        "mutations_per_second", s->workers[i]->mutations_per_second,
                                        "leases", (int)s->workers[i]->leases));
    return json_pack("{s:s, s:s, s:s, s:s, s:f, s:f, s:I, s:f, s:f, s:f, s:f, s:f, s:f, s:s, "
                     "s:I, s:I, s:o, s:o, s:f, s:s, s:s}",
                     "job", s->job, "name", s->name, "state", s->state, "message", s->message,
                     "seconds", s->seconds, "progress", s->progress, "mutations",
                     (json_int_t)s->mutations, "mutations_per_second", s->mutations_per_second,
                     "est_relmse", s->est_relmse, "rel_error", s->rel_error, "b", s->b, "b_se",
                     s->b_se, "max_rhat", s->max_rhat, "stop", s->stop, "leases_reissued",
                     (json_int_t)s->leases_reissued, "stale_deltas", (json_int_t)s->stale_deltas,
                     "groups", groups, "workers", workers, "est_relmse_se", s->est_relmse_se,
                     "estimate_note", s->estimate_note ? s->estimate_note : "", "flags",
                     s->flags ? s->flags : "");
}

void mf_status_view_print_json(json_t *o)
{
    char *t = json_dumps(o, JSON_COMPACT | JSON_REAL_PRECISION(8));
    if (t)
        printf("%s\n", t);
    free(t);
    json_decref(o);
    fflush(stdout);
}

/* One figure of a status row, or an en dash where it is not known: a
 * failed job has no progress, a job without batches no R-hat. */
static const char *figure(char *buf, size_t n, const char *fmt, double v, int known)
{
    if (known && isfinite(v))
        snprintf(buf, n, fmt, v);
    else
        snprintf(buf, n, "%s", "\u2013");
    return buf;
}

void mf_status_view_header(void)
{
    printf("%-18s %-10s %6s %9s %11s %10s %8s  %s\n", "JOB", "STATE", "DONE", "SECONDS",
           "MUTATIONS/S", "REL.ERROR", "R-HAT", "NAME");
}

void mf_status_view_row(const Metrofarm__V1__JobStatus *s)
{
    char done[16], secs[16], rate[16], err[16], rhat[16];
    int failed = mf_wire_job_state_is(s->state, MF_WIRE_JOB_FAILED);
    printf("%-18s %-10s %6s %9s %11s %10s %8s  %s\n", s->job, s->state,
           figure(done, sizeof(done), "%.0f%%", 100.0 * s->progress, !failed),
           figure(secs, sizeof(secs), "%.1f", s->seconds, 1),
           figure(rate, sizeof(rate), "%.3g", s->mutations_per_second, s->mutations > 0),
           figure(err, sizeof(err), "%.4g", s->rel_error, s->mutations > 0 && s->rel_error > 0),
           figure(rhat, sizeof(rhat), "%.4f", s->max_rhat, s->max_rhat > 0), s->name);
}

/* The terminal's width, or 0 when stdout is not a terminal (no clipping). */
static int terminal_columns(void)
{
    struct winsize ws;
    if (!isatty(STDOUT_FILENO))
        return 0;
    if (ioctl(STDOUT_FILENO, TIOCGWINSZ, &ws) == 0 && ws.ws_col > 0)
        return ws.ws_col;
    const char *env = getenv("COLUMNS");
    return env && atoi(env) > 0 ? atoi(env) : 80;
}

/* Prints one line clipped to the terminal's width, so that a redraw in
 * place moves up exactly as many rows as it wrote. */
__attribute__((format(printf, 2, 3))) static void line(int cols, const char *fmt, ...)
{
    char buf[1024];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(buf, sizeof(buf), fmt, ap);
    va_end(ap);
    if (cols > 1 && strlen(buf) > (size_t)cols - 1)
        buf[cols - 1] = '\0';
    printf("%s\n", buf);
}

/* The region where a group's estimate is farthest from the merge, as
 * "(x, y) z +2.31" (z in units of the groups' spread there), or "-". */
static void farthest_region(const Metrofarm__V1__JobStatus *s,
                            const Metrofarm__V1__GroupEstimate *g, char *out, size_t n)
{
    int best = -1;
    for (size_t r = 0; r < g->n_region_z; r++)
        if (isfinite(g->region_z[r]) &&
            (best < 0 || fabs(g->region_z[r]) > fabs(g->region_z[best])))
            best = (int)r;
    if (best < 0 || s->region_nx == 0)
        snprintf(out, n, "-");
    else
        snprintf(out, n, "(%u, %u) z %+.2f", (unsigned)best % s->region_nx,
                 (unsigned)best / s->region_nx, g->region_z[best]);
}

/* Draws one status block; returns the number of lines written. */
int mf_status_view_draw(const Metrofarm__V1__JobStatus *s, int with_groups)
{
    int cols = terminal_columns(), lines = 0;
    /* The bar takes what the line's other fields leave, 10 to 40 wide. */
    int width = cols ? cols - 62 - (int)strlen(s->job) : 40;
    width = width < 10 ? 10 : (width > 40 ? 40 : width);
    char bar[41];
    int failed = mf_wire_job_state_is(s->state, MF_WIRE_JOB_FAILED);
    int filled = (int)(width * fmin(fmax(s->progress, 0.0), 1.0));
    for (int i = 0; i < width; i++)
        bar[i] = i < filled && !failed ? '#' : '.';
    bar[width] = '\0';
    double remaining = s->progress > 0.01 ? s->seconds * (1.0 / s->progress - 1.0) : -1.0;
    char left[48] = "";
    if (remaining >= 0 && !mf_wire_job_state_ended(s->state))
        snprintf(left, sizeof(left), ", about %.0f s left", remaining);
    char pct[16] = "  -";
    if (!failed)
        snprintf(pct, sizeof(pct), "%3.0f%%", 100.0 * s->progress);
    line(cols, "job %s (%s): %s  [%s] %s  elapsed %.1f s%s", s->job, s->name, s->state, bar, pct,
         s->seconds, left);
    lines++;
    char rhat[32] = "n/a (fewer than 4 batches)", err[64] = "n/a (no chain has run)";
    if (s->max_rhat > 0)
        snprintf(rhat, sizeof(rhat), "%.4f", s->max_rhat);
    if (s->mutations > 0 && isfinite(s->rel_error) && s->est_relmse_se >= 0)
        snprintf(err, sizeof(err), "%.4g (relMSE %.3g +- %.2g)", s->rel_error, s->est_relmse,
                 s->est_relmse_se);
    else if (s->mutations > 0 && isfinite(s->rel_error))
        snprintf(err, sizeof(err), "%.4g (relMSE %.3g)", s->rel_error, s->est_relmse);
    line(cols, "  %.4g mutations (%.3g/s)  est. rel. error %s  b* %.6g +- %.2g  max R-hat %s",
         (double)s->mutations, s->mutations_per_second, err, s->b, s->b_se, rhat);
    lines++;
    if (s->mutations > 0 && s->estimate_note && s->estimate_note[0]) {
        line(cols, "  the error estimate is not yet reliable: %s", s->estimate_note);
        lines++;
    }
    if (s->flags && s->flags[0]) {
        line(cols, "  %s", s->flags);
        lines++;
    }
    line(cols, "  leases re-issued %llu, stale deltas rejected %llu; %s",
         (unsigned long long)s->leases_reissued, (unsigned long long)s->stale_deltas, s->message);
    lines++;
    for (size_t i = 0; i < s->n_workers; i++, lines++)
        line(cols, "  worker %-24s %10.3g mutations/s  %u leases", s->workers[i]->name,
             s->workers[i]->mutations_per_second, s->workers[i]->leases);
    if (with_groups && s->n_groups > 0) {
        line(cols,
             "  group  mutations  rel. RMS vs merged  farthest region from the merge "
             "(%ux%u grid)",
             s->region_nx, s->region_ny);
        lines++;
        for (size_t i = 0; i < s->n_groups; i++, lines++) {
            char far[48];
            farthest_region(s, s->groups[i], far, sizeof(far));
            line(cols, "  %5u  %9.3g  %18.4f  %s", s->groups[i]->group,
                 (double)s->groups[i]->mutations, s->groups[i]->rel_rms, far);
        }
    }
    fflush(stdout);
    return lines;
}

void mf_status_view_workers(const Metrofarm__V1__WorkerList *l, int json)
{
    if (!json)
        printf("%-28s %-22s %5s %6s %13s %9s\n", "WORKER", "ADDRESS", "CORES", "LEASES",
               "MUTATIONS/S", "SECONDS");
    for (size_t i = 0; i < l->n_workers; i++) {
        const Metrofarm__V1__WorkerInfo *wi = l->workers[i];
        if (json)
            mf_status_view_print_json(
                json_pack("{s:s, s:s, s:i, s:i, s:f, s:f, s:s}", "name", wi->name, "address",
                          wi->address, "cores", (int)wi->cores, "leases", (int)wi->leases,
                          "mutations_per_second", wi->mutations_per_second, "connected_seconds",
                          wi->connected_seconds, "build", wi->build));
        else
            printf("%-28s %-22s %5u %6u %13.3g %9.0f\n", wi->name, wi->address, wi->cores,
                   wi->leases, wi->mutations_per_second, wi->connected_seconds);
    }
    if (!json)
        printf("coordinator refused so far: %llu bad frames, %llu failed "
               "authentications, %llu connections over the cap, %llu bad requests\n",
               (unsigned long long)l->bad_frames, (unsigned long long)l->auth_failures,
               (unsigned long long)l->refused_connections, (unsigned long long)l->bad_requests);
    else
        mf_status_view_print_json(json_pack(
            "{s:I, s:I, s:I, s:I}", "bad_frames", (json_int_t)l->bad_frames, "auth_failures",
            (json_int_t)l->auth_failures, "refused_connections", (json_int_t)l->refused_connections,
            "bad_requests", (json_int_t)l->bad_requests));
}
