#define _XOPEN_SOURCE 700
#include "farm_cmd.h"

#include <errno.h>
#include <fcntl.h>
#include <ftw.h>
#include <jansson.h>
#include <math.h>
#include <pthread.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/ioctl.h>
#include <unistd.h>

#include "base/error.h"
#include "base/log.h"
#include "base/path.h"
#include "client.h"
#include "coord.h"
#include "net/auth.h"
#include "render/runner.h"
#include "render/scene_file.h"
#include "render_cmd.h"
#include "worker.h"

#define WIRE(name) METROFARM__V1__ENVELOPE__BODY_##name

struct farm_args {
    const char *coordinator;
    const char *token_file;
    char token[MF_TOKEN_MAX];
    int json;
    double timeout;
};

static void farm_usage(FILE *f)
{
    fprintf(f, "usage: metrofarm COMMAND [options]   (--coordinator HOST:PORT or "
               "$METROFARM_COORDINATOR)\n"
               "  submit SCENE [--algo mmlt|pssmlt] [--time S] [--target-rel-error E]\n"
               "         [--mutations-per-pixel N] [--resolution WxH] [--seed N] [--groups G]\n"
               "         [--chains M] [--max-depth N] [--pool-size N] [--name NAME] [--keep-all]\n"
               "         [--wait] [-o out.exr]\n"
               "  status [JOB] [--json]\n"
               "  watch JOB [--json]\n"
               "  cancel JOB\n"
               "  fetch JOB -o out.exr      (also writes out.png and out.json)\n"
               "  workers [--json]\n"
               "common: --coordinator HOST:PORT, --token-file F (or $METROFARM_TOKEN_FILE),\n"
               "        --json, -h, --help\n"
               "exit: 0 ok, 1 failure, 2 usage, 3 scene rejected, 4 no light, 5 no coordinator,\n"
               "      6 job failed or cancelled, 7 no such job\n");
}

static int connect_farm(struct farm_args *fa, struct mf_client *c)
{
    char why[600];
    if (fa->token_file && mf_auth_read_token(fa->token_file, fa->token, why, sizeof(why)) < 0) {
        fprintf(stderr, "metrofarm: %s\n", why);
        return -1;
    }
    if (mf_client_connect(c, fa->coordinator, fa->token_file ? fa->token : NULL, fa->timeout, why,
                          sizeof(why)) < 0) {
        fprintf(stderr, "metrofarm: %s\n", why);
        mf_client_close(c);
        return -1;
    }
    return 0;
}

/* Waits for the reply to request; Error replies are printed. Returns the
 * frame (caller frees) or NULL. */
static mf_envelope_t *await_reply(struct mf_client *c, uint64_t request, double timeout,
                                  int *not_found)
{
    char why[600];
    for (;;) {
        mf_envelope_t *in = NULL;
        int rc = mf_client_recv(c, timeout, &in, why, sizeof(why));
        if (rc != 0) {
            fprintf(stderr, "metrofarm: %s\n", rc == 1 ? "no reply from the coordinator" : why);
            return NULL;
        }
        if (in->body_case == WIRE(ERROR)) {
            fprintf(stderr, "metrofarm: %s\n", in->error->message ? in->error->message : "?");
            if (not_found)
                *not_found = in->error->message && strncmp(in->error->message, "no job", 6) == 0;
            mf_frame_free(in);
            return NULL;
        }
        uint64_t r = 0;
        switch (in->body_case) {
        case WIRE(SUBMITTED):
            r = in->submitted->request;
            break;
        case WIRE(JOB_STATUS):
            r = in->job_status->request;
            break;
        case WIRE(CANCELLED):
            r = in->cancelled->request;
            break;
        case WIRE(WORKER_LIST):
            r = in->worker_list->request;
            break;
        default:
            break;
        }
        if (r == request)
            return in;
        mf_frame_free(in);
    }
}

/* ---- submit ------------------------------------------------------------ */

/* 1 when a path has a ".." component anywhere. */
static int has_dotdot(const char *path)
{
    size_t n = strlen(path);
    return strcmp(path, "..") == 0 || strncmp(path, "../", 3) == 0 || strstr(path, "/../") ||
           (n >= 3 && strcmp(path + n - 3, "/..") == 0);
}

/* The path of file relative to dir, if it lies inside dir ("a/../../x"
 * does not). */
static int relative_to(const char *dir, const char *file, char *out, size_t n)
{
    size_t dl = strlen(dir);
    if (strcmp(dir, ".") == 0 && file[0] != '/') {
        snprintf(out, n, "%s", strncmp(file, "./", 2) == 0 ? file + 2 : file);
        return has_dotdot(out) ? -1 : 0;
    }
    if (strncmp(file, dir, dl) != 0 || file[dl] != '/')
        return -1;
    snprintf(out, n, "%s", file + dl + 1);
    return has_dotdot(out) ? -1 : 0;
}

int mf_farm_submit(struct mf_client *c, const char *scene_path, Metrofarm__V1__JobOptions *o,
                   const char *name, char *job, size_t job_n)
{
    char err[1024];
    struct mf_scene *scene;
    if (mf_scene_file_load(&scene, scene_path, err, sizeof(err)) < 0) {
        fprintf(stderr, "metrofarm submit: %s\n", err);
        return MF_EXIT_SCENE;
    }
    char dir[4096];
    mf_path_dirname(scene_path, dir, sizeof(dir));
    size_t nf = scene->file_count + 1;
    Metrofarm__V1__FileRef *refs = calloc(nf, sizeof(*refs));
    Metrofarm__V1__FileRef **refp = calloc(nf, sizeof(*refp));
    char(*rel)[1024] = calloc(nf, sizeof(*rel));
    uint8_t(*sha)[32] = calloc(nf, sizeof(*sha));
    int code = refs && refp && rel && sha ? MF_EXIT_OK : MF_EXIT_FAILURE;
    for (size_t i = 0; code == MF_EXIT_OK && i < nf; i++) {
        const char *path = i == 0 ? scene_path : scene->files[i - 1];
        if (relative_to(dir, path, rel[i], sizeof(rel[i])) < 0) {
            fprintf(stderr,
                    "metrofarm submit: %s is outside the scene's folder %s; only files "
                    "under it are uploaded\n",
                    path, dir);
            code = MF_EXIT_SCENE;
            break;
        }
        metrofarm__v1__file_ref__init(&refs[i]);
        if (mf_client_upload(c, path, sha[i], &refs[i].size) < 0) {
            fprintf(stderr, "metrofarm submit: cannot upload %s\n", path);
            code = MF_EXIT_FAILURE;
            break;
        }
        refs[i].path = rel[i];
        refs[i].sha256.data = sha[i];
        refs[i].sha256.len = 32;
        refp[i] = &refs[i];
    }
    mf_scene_destroy(scene);
    if (code == MF_EXIT_OK) {
        Metrofarm__V1__Submit s = METROFARM__V1__SUBMIT__INIT;
        s.request = ++c->next_request;
        s.name = (char *)(name ? name : rel[0]);
        s.scene = rel[0];
        s.n_files = nf;
        s.files = refp;
        s.options = o;
        mf_envelope_t env = METROFARM__V1__ENVELOPE__INIT;
        env.body_case = WIRE(SUBMIT);
        env.submit = &s;
        mf_envelope_t *in = NULL;
        if (mf_client_send(c, &env) < 0 || (in = await_reply(c, s.request, 120.0, NULL)) == NULL)
            code = MF_EXIT_SCENE;
        else
            snprintf(job, job_n, "%s", in->submitted->job);
        mf_frame_free(in);
    }
    free(refs);
    free(refp);
    free(rel);
    free(sha);
    return code;
}

/* ---- status and watch ---------------------------------------------------- */

static json_t *status_json(const Metrofarm__V1__JobStatus *s)
{
    json_t *groups = json_array(), *workers = json_array();
    for (size_t i = 0; i < s->n_groups; i++)
        json_array_append_new(groups,
                              json_pack("{s:i, s:I, s:f, s:f}", "group", (int)s->groups[i]->group,
                                        "mutations", (json_int_t)s->groups[i]->mutations, "mean",
                                        s->groups[i]->mean, "rel_rms", s->groups[i]->rel_rms));
    for (size_t i = 0; i < s->n_workers; i++)
        json_array_append_new(workers,
                              json_pack("{s:s, s:f, s:i}", "name", s->workers[i]->name,
                                        "mutations_per_second", s->workers[i]->mutations_per_second,
                                        "leases", (int)s->workers[i]->leases));
    return json_pack("{s:s, s:s, s:s, s:s, s:f, s:f, s:I, s:f, s:f, s:f, s:f, s:f, s:f, s:s, "
                     "s:I, s:I, s:o, s:o}",
                     "job", s->job, "name", s->name, "state", s->state, "message", s->message,
                     "seconds", s->seconds, "progress", s->progress, "mutations",
                     (json_int_t)s->mutations, "mutations_per_second", s->mutations_per_second,
                     "est_relmse", s->est_relmse, "rel_error", s->rel_error, "b", s->b, "b_se",
                     s->b_se, "max_rhat", s->max_rhat, "stop", s->stop, "leases_reissued",
                     (json_int_t)s->leases_reissued, "stale_deltas", (json_int_t)s->stale_deltas,
                     "groups", groups, "workers", workers);
}

static void print_json_line(json_t *o)
{
    char *t = json_dumps(o, JSON_COMPACT | JSON_REAL_PRECISION(8));
    if (t)
        printf("%s\n", t);
    free(t);
    json_decref(o);
    fflush(stdout);
}

static int terminal_state(const char *state)
{
    return strcmp(state, "done") == 0 || strcmp(state, "failed") == 0 ||
           strcmp(state, "cancelled") == 0;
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

static void print_status_row(const Metrofarm__V1__JobStatus *s)
{
    char done[16], secs[16], rate[16], err[16], rhat[16];
    int failed = strcmp(s->state, "failed") == 0;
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

/* Draws one status block; returns the number of lines written. */
static int draw_status(const Metrofarm__V1__JobStatus *s, int with_groups)
{
    int cols = terminal_columns(), lines = 0;
    /* The bar takes what the line's other fields leave, 10 to 40 wide. */
    int width = cols ? cols - 62 - (int)strlen(s->job) : 40;
    width = width < 10 ? 10 : (width > 40 ? 40 : width);
    char bar[41];
    int failed = strcmp(s->state, "failed") == 0;
    int filled = (int)(width * fmin(fmax(s->progress, 0.0), 1.0));
    for (int i = 0; i < width; i++)
        bar[i] = i < filled && !failed ? '#' : '.';
    bar[width] = '\0';
    double remaining = s->progress > 0.01 ? s->seconds * (1.0 / s->progress - 1.0) : -1.0;
    char left[48] = "";
    if (remaining >= 0 && !terminal_state(s->state))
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
    if (s->mutations > 0 && isfinite(s->rel_error))
        snprintf(err, sizeof(err), "%.4g (relMSE %.3g)", s->rel_error, s->est_relmse);
    line(cols, "  %.4g mutations (%.3g/s)  est. rel. error %s  b* %.6g +- %.2g  max R-hat %s",
         (double)s->mutations, s->mutations_per_second, err, s->b, s->b_se, rhat);
    lines++;
    line(cols, "  leases re-issued %llu, stale deltas rejected %llu; %s",
         (unsigned long long)s->leases_reissued, (unsigned long long)s->stale_deltas, s->message);
    lines++;
    for (size_t i = 0; i < s->n_workers; i++, lines++)
        line(cols, "  worker %-24s %10.3g mutations/s  %u leases", s->workers[i]->name,
             s->workers[i]->mutations_per_second, s->workers[i]->leases);
    if (with_groups && s->n_groups > 0) {
        line(cols, "  group  mutations        mean   rel. RMS vs merged");
        lines++;
        for (size_t i = 0; i < s->n_groups; i++, lines++)
            line(cols, "  %5u  %9.3g  %10.5g   %.4f", s->groups[i]->group,
                 (double)s->groups[i]->mutations, s->groups[i]->mean, s->groups[i]->rel_rms);
    }
    fflush(stdout);
    return lines;
}

/* How a watch shows the job: not at all, its last status, redrawn in place
 * on a terminal, or one JSON line per update. */
enum watch_mode { WATCH_QUIET, WATCH_SUMMARY, WATCH_LIVE, WATCH_JSON };

static enum watch_mode watch_mode_for(int json, int quiet)
{
    if (json)
        return WATCH_JSON;
    return !quiet && isatty(STDOUT_FILENO) ? WATCH_LIVE : WATCH_SUMMARY;
}

/* Follows a job until it ends; *final_state gets its last state. */
static int watch_job(struct mf_client *c, const char *job, enum watch_mode mode, char *final_state,
                     size_t n, int *not_found)
{
    Metrofarm__V1__Watch w = METROFARM__V1__WATCH__INIT;
    w.request = ++c->next_request;
    w.job = (char *)job;
    mf_envelope_t env = METROFARM__V1__ENVELOPE__INIT;
    env.body_case = WIRE(WATCH);
    env.watch = &w;
    if (mf_client_send(c, &env) < 0)
        return -1;
    mf_envelope_t *first = await_reply(c, w.request, 30.0, not_found);
    if (first == NULL)
        return -1;
    int drawn = 0;
    mf_envelope_t *in = first;
    char why[600];
    for (;;) {
        if (in->body_case == WIRE(JOB_STATUS) && in->job_status->n_jobs == 1) {
            const Metrofarm__V1__JobStatus *s = in->job_status->jobs[0];
            if (mode == WATCH_JSON) {
                print_json_line(status_json(s));
            } else if (mode == WATCH_LIVE) {
                if (drawn)
                    printf("\033[%dA\033[J", drawn);
                drawn = draw_status(s, 1);
            }
            if (terminal_state(s->state)) {
                snprintf(final_state, n, "%s", s->state);
                if (mode == WATCH_SUMMARY)
                    draw_status(s, 0);
                mf_frame_free(in);
                return 0;
            }
        }
        mf_frame_free(in);
        in = NULL;
        int rc = mf_client_recv(c, 60.0, &in, why, sizeof(why));
        if (rc == 1) {
            /* A queued job has no news for as long as it waits: ask how it
             * is (its answer goes through this loop), however long that
             * takes. A coordinator that is gone fails the send or the
             * next receive. */
            Metrofarm__V1__JobQuery q = METROFARM__V1__JOB_QUERY__INIT;
            q.request = ++c->next_request;
            q.job = (char *)job;
            mf_envelope_t qe = METROFARM__V1__ENVELOPE__INIT;
            qe.body_case = WIRE(JOB_QUERY);
            qe.job_query = &q;
            if (mf_client_send(c, &qe) < 0) {
                fprintf(stderr, "metrofarm watch: the coordinator is gone\n");
                return -1;
            }
            rc = mf_client_recv(c, 60.0, &in, why, sizeof(why));
        }
        if (rc != 0) {
            fprintf(stderr, "metrofarm watch: %s\n",
                    rc == 1 ? "the coordinator does not answer" : why);
            return -1;
        }
    }
}

static void sibling(const char *path, const char *ext, char *out, size_t n)
{
    snprintf(out, n, "%s", path);
    char *dot = strrchr(out, '.'), *slash = strrchr(out, '/');
    if (dot && (!slash || dot > slash))
        *dot = '\0';
    strncat(out, ext, n - strlen(out) - 1);
}

static int fetch_one(struct mf_client *c, const char *job, const char *what, const char *path)
{
    Metrofarm__V1__Fetch f = METROFARM__V1__FETCH__INIT;
    f.request = ++c->next_request;
    f.job = (char *)job;
    f.what = (char *)what;
    mf_envelope_t env = METROFARM__V1__ENVELOPE__INIT;
    env.body_case = WIRE(FETCH);
    env.fetch = &f;
    char why[600];
    if (mf_client_send(c, &env) < 0 ||
        mf_client_receive_file(c, f.request, path, 60.0, why, sizeof(why)) < 0) {
        fprintf(stderr, "metrofarm fetch: %s: %s\n", path, why);
        return -1;
    }
    return 0;
}

int mf_farm_wait(struct mf_client *c, const char *job, char *final_state, size_t n)
{
    return watch_job(c, job, WATCH_QUIET, final_state, n, NULL);
}

int mf_farm_fetch(struct mf_client *c, const char *job, const char *out, const char *png)
{
    char p[4200], j[4200];
    if (png)
        snprintf(p, sizeof(p), "%s", png);
    else
        sibling(out, ".png", p, sizeof(p));
    sibling(out, ".json", j, sizeof(j));
    if (fetch_one(c, job, "exr", out) < 0 || fetch_one(c, job, "png", p) < 0 ||
        fetch_one(c, job, "report", j) < 0)
        return -1;
    printf("wrote %s, %s and %s\n", out, p, j);
    return 0;
}

/* ---- the commands --------------------------------------------------------- */

static int parse_resolution(const char *v, uint32_t *w, uint32_t *h)
{
    unsigned a, b;
    char extra;
    if (sscanf(v, "%ux%u%c", &a, &b, &extra) != 2 || a == 0 || b == 0 || a > 16384 || b > 16384)
        return -1;
    *w = a;
    *h = b;
    return 0;
}

static int cmd_submit(struct farm_args *fa, int argc, char **argv)
{
    const char *scene = NULL, *out = NULL, *name = NULL;
    int wait = 0;
    Metrofarm__V1__JobOptions o = METROFARM__V1__JOB_OPTIONS__INIT;
    /* The better of the two at equal time (docs/BENCHMARKS.md), as render. */
    o.algo = "mmlt";
    o.p_large = -1;
    o.max_depth = -1;
    for (int i = 0; i < argc; i++) {
        const char *a = argv[i], *v = i + 1 < argc ? argv[i + 1] : NULL;
        if (strcmp(a, "--wait") == 0) {
            wait = 1;
            continue;
        }
        if (strcmp(a, "--keep-all") == 0) {
            o.keep_all = 1;
            continue;
        }
        if (a[0] != '-') {
            if (scene) {
                fprintf(stderr, "metrofarm submit: one scene at a time ('%s')\n", a);
                return MF_EXIT_USAGE;
            }
            scene = a;
            continue;
        }
        if (v == NULL) {
            fprintf(stderr, "metrofarm submit: %s needs a value (or is unknown)\n", a);
            return MF_EXIT_USAGE;
        }
        i++;
        char *end = NULL;
        if (strcmp(a, "--algo") == 0) {
            if (strcmp(v, "pssmlt") != 0 && strcmp(v, "mmlt") != 0) {
                fprintf(stderr, "metrofarm submit: --algo %s: the farm renders pssmlt or mmlt\n",
                        v);
                return MF_EXIT_USAGE;
            }
            o.algo = (char *)v;
        } else if (strcmp(a, "--time") == 0) {
            o.time_budget = strtod(v, &end);
        } else if (strcmp(a, "--target-rel-error") == 0) {
            o.target_rel_error = strtod(v, &end);
        } else if (strcmp(a, "--mutations-per-pixel") == 0) {
            o.mutations_per_pixel = strtod(v, &end);
        } else if (strcmp(a, "--seed") == 0) {
            o.seed = strtoull(v, &end, 10);
        } else if (strcmp(a, "--groups") == 0) {
            o.groups = (uint32_t)strtoul(v, &end, 10);
        } else if (strcmp(a, "--chains") == 0) {
            o.chains = (uint32_t)strtoul(v, &end, 10);
        } else if (strcmp(a, "--max-depth") == 0) {
            o.max_depth = (int32_t)strtol(v, &end, 10);
        } else if (strcmp(a, "--pool-size") == 0) {
            o.pool_size = strtoull(v, &end, 10);
        } else if (strcmp(a, "--resolution") == 0) {
            if (parse_resolution(v, &o.width, &o.height) < 0) {
                fprintf(stderr, "metrofarm submit: --resolution %s: expected WxH\n", v);
                return MF_EXIT_USAGE;
            }
        } else if (strcmp(a, "--name") == 0) {
            name = v;
        } else if (strcmp(a, "-o") == 0 || strcmp(a, "--output") == 0) {
            out = v;
        } else {
            fprintf(stderr, "metrofarm submit: unknown option %s\n", a);
            return MF_EXIT_USAGE;
        }
        if (end && *end != '\0') {
            fprintf(stderr, "metrofarm submit: %s %s: not a number\n", a, v);
            return MF_EXIT_USAGE;
        }
    }
    if (scene == NULL ||
        !(o.time_budget > 0 || o.target_rel_error > 0 || o.mutations_per_pixel > 0)) {
        fprintf(stderr, "metrofarm submit: needs SCENE and one of --time, --target-rel-error, "
                        "--mutations-per-pixel\n");
        return MF_EXIT_USAGE;
    }
    if (out && !wait) {
        fprintf(stderr, "metrofarm submit: -o needs --wait (or use 'metrofarm fetch')\n");
        return MF_EXIT_USAGE;
    }
    struct mf_client c;
    if (connect_farm(fa, &c) < 0)
        return MF_EXIT_UNREACHABLE;
    char job[64];
    int code = mf_farm_submit(&c, scene, &o, name, job, sizeof(job));
    if (code == MF_EXIT_OK) {
        printf("%s\n", job);
        fflush(stdout);
    }
    if (code == MF_EXIT_OK && wait) {
        char state[32] = "";
        if (watch_job(&c, job, watch_mode_for(fa->json, 0), state, sizeof(state), NULL) < 0)
            code = MF_EXIT_FAILURE;
        else if (strcmp(state, "done") != 0)
            code = MF_EXIT_JOB_FAILED;
        else if (out && mf_farm_fetch(&c, job, out, NULL) < 0)
            code = MF_EXIT_FAILURE;
    }
    mf_client_close(&c);
    return code;
}

static int cmd_status(struct farm_args *fa, const char *job)
{
    struct mf_client c;
    if (connect_farm(fa, &c) < 0)
        return MF_EXIT_UNREACHABLE;
    Metrofarm__V1__JobQuery q = METROFARM__V1__JOB_QUERY__INIT;
    q.request = ++c.next_request;
    q.job = (char *)(job ? job : "");
    mf_envelope_t env = METROFARM__V1__ENVELOPE__INIT;
    env.body_case = WIRE(JOB_QUERY);
    env.job_query = &q;
    int not_found = 0;
    mf_envelope_t *in =
        mf_client_send(&c, &env) == 0 ? await_reply(&c, q.request, 30.0, &not_found) : NULL;
    int code = in ? MF_EXIT_OK : (not_found ? MF_EXIT_NOT_FOUND : MF_EXIT_FAILURE);
    if (in) {
        const Metrofarm__V1__JobStatusList *l = in->job_status;
        if (!fa->json && job == NULL)
            printf("%-18s %-10s %6s %9s %11s %10s %8s  %s\n", "JOB", "STATE", "DONE", "SECONDS",
                   "MUTATIONS/S", "REL.ERROR", "R-HAT", "NAME");
        for (size_t i = 0; i < l->n_jobs; i++) {
            const Metrofarm__V1__JobStatus *s = l->jobs[i];
            if (fa->json)
                print_json_line(status_json(s));
            else if (job)
                draw_status(s, 1);
            else
                print_status_row(s);
        }
    }
    mf_frame_free(in);
    mf_client_close(&c);
    return code;
}

static int cmd_simple(struct farm_args *fa, const char *what, const char *job, const char *out)
{
    struct mf_client c;
    if (connect_farm(fa, &c) < 0)
        return MF_EXIT_UNREACHABLE;
    int code = MF_EXIT_OK, not_found = 0;
    if (strcmp(what, "watch") == 0) {
        char state[32] = "";
        if (watch_job(&c, job, watch_mode_for(fa->json, 0), state, sizeof(state), &not_found) < 0)
            code = not_found ? MF_EXIT_NOT_FOUND : MF_EXIT_FAILURE;
        else if (strcmp(state, "done") != 0)
            code = MF_EXIT_JOB_FAILED;
    } else if (strcmp(what, "cancel") == 0) {
        Metrofarm__V1__Cancel m = METROFARM__V1__CANCEL__INIT;
        m.request = ++c.next_request;
        m.job = (char *)job;
        mf_envelope_t env = METROFARM__V1__ENVELOPE__INIT;
        env.body_case = WIRE(CANCEL);
        env.cancel = &m;
        mf_envelope_t *in =
            mf_client_send(&c, &env) == 0 ? await_reply(&c, m.request, 30.0, &not_found) : NULL;
        if (in)
            printf("cancelled %s\n", job);
        else
            code = not_found ? MF_EXIT_NOT_FOUND : MF_EXIT_FAILURE;
        mf_frame_free(in);
    } else if (strcmp(what, "fetch") == 0) {
        if (mf_farm_fetch(&c, job, out, NULL) < 0)
            code = MF_EXIT_FAILURE;
    } else {
        Metrofarm__V1__WorkersQuery m = METROFARM__V1__WORKERS_QUERY__INIT;
        m.request = ++c.next_request;
        mf_envelope_t env = METROFARM__V1__ENVELOPE__INIT;
        env.body_case = WIRE(WORKERS_QUERY);
        env.workers_query = &m;
        mf_envelope_t *in =
            mf_client_send(&c, &env) == 0 ? await_reply(&c, m.request, 30.0, NULL) : NULL;
        if (in == NULL)
            code = MF_EXIT_FAILURE;
        else if (!fa->json)
            printf("%-28s %-22s %5s %6s %13s %9s\n", "WORKER", "ADDRESS", "CORES", "LEASES",
                   "MUTATIONS/S", "SECONDS");
        for (size_t i = 0; in && i < in->worker_list->n_workers; i++) {
            const Metrofarm__V1__WorkerInfo *wi = in->worker_list->workers[i];
            if (fa->json)
                print_json_line(json_pack("{s:s, s:s, s:i, s:i, s:f, s:f, s:s}", "name", wi->name,
                                          "address", wi->address, "cores", (int)wi->cores, "leases",
                                          (int)wi->leases, "mutations_per_second",
                                          wi->mutations_per_second, "connected_seconds",
                                          wi->connected_seconds, "build", wi->build));
            else
                printf("%-28s %-22s %5u %6u %13.3g %9.0f\n", wi->name, wi->address, wi->cores,
                       wi->leases, wi->mutations_per_second, wi->connected_seconds);
        }
        if (in && !fa->json)
            printf("coordinator refused so far: %llu bad frames, %llu failed "
                   "authentications, %llu connections over the cap, %llu bad requests\n",
                   (unsigned long long)in->worker_list->bad_frames,
                   (unsigned long long)in->worker_list->auth_failures,
                   (unsigned long long)in->worker_list->refused_connections,
                   (unsigned long long)in->worker_list->bad_requests);
        else if (in)
            print_json_line(json_pack(
                "{s:I, s:I, s:I, s:I}", "bad_frames", (json_int_t)in->worker_list->bad_frames,
                "auth_failures", (json_int_t)in->worker_list->auth_failures, "refused_connections",
                (json_int_t)in->worker_list->refused_connections, "bad_requests",
                (json_int_t)in->worker_list->bad_requests));
        mf_frame_free(in);
    }
    mf_client_close(&c);
    return code;
}

int mf_farm_cmd_main(int argc, char **argv)
{
    struct farm_args fa = {0};
    fa.timeout = 30.0;
    fa.coordinator = getenv("METROFARM_COORDINATOR");
    fa.token_file = getenv("METROFARM_TOKEN_FILE");
    if (fa.coordinator == NULL || fa.coordinator[0] == '\0')
        fa.coordinator = "127.0.0.1:7878";
    if (fa.token_file && fa.token_file[0] == '\0')
        fa.token_file = NULL;
    const char *cmd = argv[0];
    /* Common flags anywhere; the rest goes to the command. */
    char **rest = calloc((size_t)argc + 1, sizeof(char *));
    int nrest = 0;
    if (rest == NULL)
        return MF_EXIT_FAILURE;
    for (int i = 1; i < argc; i++) {
        if (strcmp(argv[i], "--coordinator") == 0 && i + 1 < argc)
            fa.coordinator = argv[++i];
        else if (strcmp(argv[i], "--token-file") == 0 && i + 1 < argc)
            fa.token_file = argv[++i];
        else if (strcmp(argv[i], "--json") == 0)
            fa.json = 1;
        else if (strcmp(argv[i], "--help") == 0 || strcmp(argv[i], "-h") == 0) {
            farm_usage(stdout);
            free(rest);
            return MF_EXIT_OK;
        } else
            rest[nrest++] = argv[i];
    }
    int code;
    const char *job = nrest > 0 && rest[0][0] != '-' ? rest[0] : NULL;
    if (strcmp(cmd, "submit") == 0) {
        code = cmd_submit(&fa, nrest, rest);
    } else if (strcmp(cmd, "status") == 0) {
        code = nrest > (job ? 1 : 0) ? MF_EXIT_USAGE : cmd_status(&fa, job);
    } else if (strcmp(cmd, "workers") == 0) {
        code = nrest ? MF_EXIT_USAGE : cmd_simple(&fa, "workers", NULL, NULL);
    } else if (strcmp(cmd, "watch") == 0 || strcmp(cmd, "cancel") == 0) {
        code = job && nrest == 1 ? cmd_simple(&fa, cmd, job, NULL) : MF_EXIT_USAGE;
    } else if (strcmp(cmd, "fetch") == 0) {
        const char *out = NULL;
        for (int i = 1; i + 1 < nrest; i++)
            if (strcmp(rest[i], "-o") == 0 || strcmp(rest[i], "--output") == 0)
                out = rest[i + 1];
        code = job && out && nrest == 3 ? cmd_simple(&fa, "fetch", job, out) : MF_EXIT_USAGE;
    } else {
        fprintf(stderr, "metrofarm: unknown command '%s'\n", cmd);
        code = MF_EXIT_USAGE;
    }
    if (code == MF_EXIT_USAGE)
        farm_usage(stderr);
    free(rest);
    return code;
}

/* ---- the embedded farm ------------------------------------------------------ */

static double jnum(json_t *o, const char *a, const char *b)
{
    json_t *v = json_object_get(o, a);
    if (b)
        v = json_object_get(v, b);
    return json_is_number(v) ? json_number_value(v) : 0.0;
}

/* The same summary the in-process engine prints, from the job's report. */
static void print_summary(json_t *r)
{
    const char *algo = json_string_value(json_object_get(r, "algorithm"));
    double b = jnum(r, "pool", "b"), se = jnum(r, "pool", "b_se");
    printf("%s: pool %.0f samples, b* = %.6g +- %.2g (%.2f %%), weight ESS %.0f, largest share "
           "%.2g, zero %.1f %%\n",
           algo ? algo : "?", jnum(r, "pool", "samples"), b, se, b > 0 ? 100.0 * se / b : 0.0,
           jnum(r, "pool", "weight_ess"), jnum(r, "pool", "max_share"),
           100.0 * jnum(r, "pool", "zero_fraction"));
    printf("%.0f chains in %.0f groups: %.4g mutations, %.3g mutations/s, acceptance small %.2f "
           "large %.2f\n",
           jnum(r, "chains", NULL),
           (double)json_array_size(
               json_object_get(json_object_get(r, "groups"), "tile_rel_rms_per_group")),
           jnum(r, "mutations", NULL), jnum(r, "mutations_per_second", NULL),
           jnum(r, "acceptance", "small"), jnum(r, "acceptance", "large"));
    char rhat[48] = "n/a (fewer than 4 batches)";
    if (json_is_number(json_object_get(json_object_get(r, "convergence"), "max_rhat")))
        snprintf(rhat, sizeof(rhat), "%.4f", jnum(r, "convergence", "max_rhat"));
    printf("estimated relative error %.4g, max R-hat %s; non-finite dropped: %.0f proposals, "
           "%.0f splats; replay mismatches %.0f; leases re-issued %.0f\n",
           jnum(r, "est_rel_error", NULL), rhat, jnum(r, "counts", "nonfinite_proposals"),
           jnum(r, "counts", "nonfinite_splats"), jnum(r, "counts", "replay_mismatches"),
           jnum(r, "farm", "leases_reissued"));
}

static void *coord_thread(void *arg)
{
    mf_coord_run(arg);
    return NULL;
}

static void *worker_thread(void *arg)
{
    mf_worker_run(arg);
    return NULL;
}

static int remove_entry(const char *path, const struct stat *st, int flag, struct FTW *ftw)
{
    (void)st;
    (void)flag;
    (void)ftw;
    return remove(path);
}

/* 32 random bytes in hex, written to a file only this user can read. */
static int make_token(struct mf_farm_local *f, char *why, size_t why_len)
{
    uint8_t rnd[MF_NONCE_BYTES];
    snprintf(f->token_path, sizeof(f->token_path), "%s/token", f->dir);
    int fd = -1;
    if (mf_auth_nonce(rnd) == 0) {
        mf_sha256_hex(rnd, f->token);
        fd = open(f->token_path, O_WRONLY | O_CREAT | O_EXCL, 0600);
    }
    int ok = fd >= 0 && write(fd, f->token, strlen(f->token)) == (ssize_t)strlen(f->token);
    if (fd >= 0 && close(fd) != 0)
        ok = 0;
    if (!ok) {
        snprintf(why, why_len, "cannot make a token for the local farm: %s", strerror(errno));
        return MF_EIO;
    }
    return 0;
}

int mf_farm_local_start(struct mf_farm_local *f, int workers, int threads, char *why,
                        size_t why_len)
{
    memset(f, 0, sizeof(*f));
    const char *tmp = getenv("TMPDIR");
    snprintf(f->dir, sizeof(f->dir), "%s/metrofarm-XXXXXX", tmp && tmp[0] ? tmp : "/tmp");
    if (workers < 1 || workers > MF_FARM_LOCAL_MAX || mkdtemp(f->dir) == NULL) {
        snprintf(why, why_len, "cannot create a folder for the local farm: %s", strerror(errno));
        return MF_EIO;
    }
    char data[4200];
    snprintf(data, sizeof(data), "%s/coordinator", f->dir);
    int rc = make_token(f, why, why_len);
    if (rc < 0)
        return rc;
    struct mf_coord_options co;
    mf_coord_options_init(&co);
    co.listen = "127.0.0.1:0";
    co.data_dir = data;
    co.client_token = f->token_path;
    co.pool_threads = threads * workers;
    rc = mf_coord_create(&f->coord, &co, why, why_len);
    if (rc < 0)
        return rc;
    if (pthread_create(&f->coord_thread, NULL, coord_thread, f->coord) != 0) {
        mf_coord_destroy(f->coord);
        f->coord = NULL;
        snprintf(why, why_len, "cannot start the coordinator's thread");
        return MF_ENOMEM;
    }
    snprintf(f->addr, sizeof(f->addr), "127.0.0.1:%d", mf_coord_port(f->coord));
    for (int i = 0; i < workers; i++) {
        char cache[4200], name[32];
        snprintf(cache, sizeof(cache), "%s/worker-cache-%d", f->dir, i);
        snprintf(name, sizeof(name), workers == 1 ? "local" : "local-%d", i);
        struct mf_worker_options wo;
        mf_worker_options_init(&wo);
        wo.coordinator = f->addr;
        wo.threads = threads;
        wo.cache_dir = cache;
        wo.name = name;
        wo.token_file = f->token_path;
        if ((rc = mf_worker_create(&f->worker[i], &wo, why, why_len)) < 0)
            return rc;
        if (pthread_create(&f->worker_thread[i], NULL, worker_thread, f->worker[i]) != 0) {
            mf_worker_destroy(f->worker[i]);
            f->worker[i] = NULL;
            snprintf(why, why_len, "cannot start a worker's thread");
            return MF_ENOMEM;
        }
        f->workers = i + 1;
    }
    return 0;
}

void mf_farm_local_stop(struct mf_farm_local *f)
{
    for (int i = 0; i < f->workers; i++)
        mf_worker_stop(f->worker[i]);
    for (int i = 0; i < f->workers; i++) {
        pthread_join(f->worker_thread[i], NULL);
        mf_worker_destroy(f->worker[i]);
    }
    if (f->coord) {
        mf_coord_stop(f->coord);
        pthread_join(f->coord_thread, NULL);
        mf_coord_destroy(f->coord);
    }
    if (f->dir[0])
        nftw(f->dir, remove_entry, 16, FTW_DEPTH | FTW_PHYS);
    memset(f, 0, sizeof(*f));
}

int mf_farm_embedded(const char *scene, const struct mf_engine_options *e, int width, int height,
                     const char *out, const char *png, int quiet, int workers)
{
    /* The farm's own log stays out of the way of the command's output: the
     * command has already reported the scene's warnings once, naming the
     * user's file, and the embedded daemons would repeat each (twice, with
     * their internal paths). Re-issued leases show in the final summary. */
    mf_log_set_level(MF_LOG_ERROR);
    char why[600];
    struct mf_farm_local farm;
    int code = MF_EXIT_FAILURE;
    int cores = e->threads > 0 ? e->threads : mf_runner_cpu_count();
    int per = cores / workers > 0 ? cores / workers : 1;
    if (mf_farm_local_start(&farm, workers, per, why, sizeof(why)) < 0) {
        fprintf(stderr, "metrofarm render: cannot start the embedded farm: %s\n", why);
        goto done;
    }
    const char *addr = farm.addr;
    struct farm_args fa = {0};
    fa.coordinator = (char *)addr;
    fa.token_file = farm.token_path;
    fa.timeout = 30.0;
    struct mf_client c;
    if (connect_farm(&fa, &c) < 0)
        goto done;
    Metrofarm__V1__JobOptions o = METROFARM__V1__JOB_OPTIONS__INIT;
    o.algo = e->kind == MF_MLT_MMLT ? "mmlt" : "pssmlt";
    o.time_budget = e->time_budget;
    o.target_rel_error = e->target_rel_error;
    o.mutations_per_pixel = e->mutations_per_pixel;
    o.chains = (uint32_t)e->chains;
    o.groups = (uint32_t)e->groups;
    o.seed = e->seed;
    o.max_depth = e->max_depth;
    o.width = (uint32_t)width;
    o.height = (uint32_t)height;
    o.pool_size = e->pool.size;
    o.p_large = (double)e->pss.p_large;
    o.kernel = e->pss.kernel == MF_PSS_GAUSSIAN ? "gaussian" : "kelemen";
    o.chains_see_emitters = !e->separate_emitters;
    o.separate_direct = e->separate_direct;
    o.mis = e->mis == MF_MIS_BALANCE ? "balance" : "power";
    o.rhat_max = e->rhat_max;
    o.keep_all = e->keep_all;
    char job[64], state[32] = "";
    code = mf_farm_submit(&c, scene, &o, NULL, job, sizeof(job));
    if (code == MF_EXIT_OK &&
        watch_job(&c, job, watch_mode_for(0, quiet), state, sizeof(state), NULL) < 0)
        code = MF_EXIT_FAILURE;
    if (code == MF_EXIT_OK && mf_farm_fetch(&c, job, out ? out : "render.exr", png) < 0)
        code = MF_EXIT_FAILURE;
    if (code == MF_EXIT_OK && strcmp(state, "done") != 0)
        code = MF_EXIT_JOB_FAILED;
    if (code == MF_EXIT_OK) {
        /* The report tells whether light reached the camera. */
        char rep[4200];
        sibling(out ? out : "render.exr", ".json", rep, sizeof(rep));
        json_t *r = json_load_file(rep, 0, NULL);
        const char *stop = r ? json_string_value(json_object_get(r, "stop")) : NULL;
        if (stop && strcmp(stop, "no light reaches the camera") == 0) {
            printf("no light reaches the camera: the seed pool's weights are all zero; the "
                   "image holds only what the separate pass found\n");
            code = MF_EXIT_NO_LIGHT;
        } else if (r) {
            print_summary(r);
        }
        json_decref(r);
    }
    mf_client_close(&c);
done:
    mf_farm_local_stop(&farm);
    return code;
}
