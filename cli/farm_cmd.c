/* Owns the client commands (submit, status, watch, cancel, fetch,
 * workers): their flags, their requests and how they wait for replies. */
#include "farm_cmd.h"

#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include "base/error.h"
#include "base/path.h"
#include "client.h"
#include "net/auth.h"
#include "net/wire.h"
#include "render/scene_file.h"
#include "render_cmd.h"
#include "status_view.h"

#define WIRE(name) METROFARM__V1__ENVELOPE__BODY_##name

struct farm_args {
    const char *coordinator;
    const char *token_file;
    char token[MF_TOKEN_MAX];
    int json;
    int tls; /* --tls: TLS even to a loopback coordinator */
    double timeout;
};

static void farm_usage(FILE *f)
{
    fprintf(f, "usage: metrofarm COMMAND [options]   (--coordinator HOST:PORT or "
               "$METROFARM_COORDINATOR)\n"
               "  submit SCENE [--algo mmlt|pssmlt] [--time S] [--target-rel-error E]\n"
               "         [--mutations-per-pixel N] [--resolution WxH] [--seed N] [--groups G]\n"
               "         [--chains M] [--max-depth N] [--pool-size N] [--name NAME] [--keep-all]\n"
               "         [--caustics auto|on|off] [--step-scale K] [--wait] [-o out.exr]\n"
               "  status [JOB] [--json]\n"
               "  watch JOB [--json]\n"
               "  cancel JOB\n"
               "  fetch JOB -o out.exr      (also writes out.png and out.json)\n"
               "  workers [--json]\n"
               "common: --coordinator HOST:PORT, --token-file F (or $METROFARM_TOKEN_FILE),\n"
               "        --tls (TLS on loopback too; always off loopback), --json, -h, --help\n"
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
    if (mf_client_connect_tls(c, fa->coordinator, fa->token_file ? fa->token : NULL, fa->tls,
                              fa->timeout, why, sizeof(why)) < 0) {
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
                mf_status_view_print_json(mf_status_view_json(s));
            } else if (mode == WATCH_LIVE) {
                if (drawn)
                    printf("\033[%dA\033[J", drawn);
                drawn = mf_status_view_draw(s, 1);
            }
            if (mf_wire_job_state_ended(s->state)) {
                snprintf(final_state, n, "%s", s->state);
                if (mode == WATCH_SUMMARY)
                    mf_status_view_draw(s, 0);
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

int mf_farm_watch(struct mf_client *c, const char *job, int quiet, char *final_state, size_t n)
{
    return watch_job(c, job, watch_mode_for(0, quiet), final_state, n, NULL);
}

int mf_farm_fetch(struct mf_client *c, const char *job, const char *out, const char *png)
{
    char p[4200], j[4200];
    if (png)
        snprintf(p, sizeof(p), "%s", png);
    else
        mf_path_with_ext(out, ".png", p, sizeof(p));
    mf_path_with_ext(out, ".json", j, sizeof(j));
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
    o.algo = (char *)mf_wire_kind_name(MF_MLT_MMLT);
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
            enum mf_mlt_kind kind;
            if (mf_wire_kind_parse(v, &kind) < 0) {
                fprintf(stderr, "metrofarm submit: --algo %s: the farm renders pssmlt or mmlt\n",
                        v);
                return MF_EXIT_USAGE;
            }
            o.algo = (char *)mf_wire_kind_name(kind);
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
        } else if (strcmp(a, "--step-scale") == 0) {
            o.step_scale = strtod(v, &end);
            if (!(o.step_scale >= MF_PSS_STEP_SCALE_MIN && o.step_scale <= MF_PSS_STEP_SCALE_MAX)) {
                fprintf(
                    stderr,
                    "metrofarm submit: --step-scale %s: expected a number " MF_PSS_STEP_SCALE_RANGE
                    "\n",
                    v);
                return MF_EXIT_USAGE;
            }
        } else if (strcmp(a, "--resolution") == 0) {
            if (parse_resolution(v, &o.width, &o.height) < 0) {
                fprintf(stderr, "metrofarm submit: --resolution %s: expected WxH\n", v);
                return MF_EXIT_USAGE;
            }
        } else if (strcmp(a, "--caustics") == 0) {
            enum mf_caustics c;
            if (mf_wire_caustics_parse(v, &c) < 0) {
                fprintf(stderr, "metrofarm submit: --caustics %s: expected auto, on or off\n", v);
                return MF_EXIT_USAGE;
            }
            o.caustics = (uint32_t)c;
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
        else if (!mf_wire_job_state_is(state, MF_WIRE_JOB_DONE))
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
            mf_status_view_header();
        for (size_t i = 0; i < l->n_jobs; i++) {
            const Metrofarm__V1__JobStatus *s = l->jobs[i];
            if (fa->json)
                mf_status_view_print_json(mf_status_view_json(s));
            else if (job)
                mf_status_view_draw(s, 1);
            else
                mf_status_view_row(s);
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
        else if (!mf_wire_job_state_is(state, MF_WIRE_JOB_DONE))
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
        else
            mf_status_view_workers(in->worker_list, fa->json);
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
        else if (strcmp(argv[i], "--tls") == 0)
            fa.tls = 1;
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
