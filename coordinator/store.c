#include "store.h"

#include <sqlite3.h>
#include <stdio.h>
#include <string.h>

#include "base/error.h"
#include "base/log.h"

static const char *schema = "CREATE TABLE IF NOT EXISTS jobs ("
                            " id TEXT PRIMARY KEY, name TEXT, state TEXT, message TEXT,"
                            " scene TEXT, algo TEXT, created REAL, finished REAL,"
                            " width INTEGER, height INTEGER);"
                            "CREATE TABLE IF NOT EXISTS checkpoints ("
                            " job TEXT PRIMARY KEY, serial INTEGER, mutations INTEGER,"
                            " elapsed REAL, wall REAL, rate REAL, clean INTEGER);"
                            "CREATE TABLE IF NOT EXISTS checkpoint_leases ("
                            " job TEXT, lease INTEGER, epoch INTEGER, sequence INTEGER,"
                            " PRIMARY KEY (job, lease));"
                            "CREATE TABLE IF NOT EXISTS restarts ("
                            " job TEXT PRIMARY KEY, count INTEGER, lost REAL);";

int mf_store_open(struct mf_store *s, const char *path, char *why, size_t why_len)
{
    memset(s, 0, sizeof(*s));
    if (sqlite3_open(path, &s->db) != SQLITE_OK) {
        snprintf(why, why_len, "cannot open job store %s: %s", path,
                 s->db ? sqlite3_errmsg(s->db) : "out of memory");
        mf_store_close(s);
        return MF_EIO;
    }
    char *err = NULL;
    /* WAL: a reader never waits for the checkpoint writer; synchronous=FULL:
     * a committed checkpoint row survives a power cut, not only kill -9. */
    sqlite3_busy_timeout(s->db, 2000);
    if (sqlite3_exec(s->db, "PRAGMA journal_mode=WAL; PRAGMA synchronous=FULL;", NULL, NULL,
                     &err) != SQLITE_OK) {
        mf_log_warn("job store %s: cannot use WAL: %s", path, err ? err : "?");
        sqlite3_free(err);
        err = NULL;
    }
    if (sqlite3_exec(s->db, schema, NULL, NULL, &err) != SQLITE_OK) {
        snprintf(why, why_len, "job store %s: %s", path, err ? err : "?");
        sqlite3_free(err);
        mf_store_close(s);
        return MF_EIO;
    }
    return 0;
}

void mf_store_close(struct mf_store *s)
{
    if (s->db)
        sqlite3_close(s->db);
    s->db = NULL;
}

int mf_store_put(struct mf_store *s, const struct mf_store_job *j)
{
    if (s->db == NULL)
        return 0;
    sqlite3_stmt *st = NULL;
    const char *sql = "INSERT OR REPLACE INTO jobs VALUES (?,?,?,?,?,?,?,?,?,?);";
    if (sqlite3_prepare_v2(s->db, sql, -1, &st, NULL) != SQLITE_OK)
        return MF_EIO;
    sqlite3_bind_text(st, 1, j->id, -1, SQLITE_TRANSIENT);
    sqlite3_bind_text(st, 2, j->name, -1, SQLITE_TRANSIENT);
    sqlite3_bind_text(st, 3, j->state, -1, SQLITE_TRANSIENT);
    sqlite3_bind_text(st, 4, j->message, -1, SQLITE_TRANSIENT);
    sqlite3_bind_text(st, 5, j->scene, -1, SQLITE_TRANSIENT);
    sqlite3_bind_text(st, 6, j->algo, -1, SQLITE_TRANSIENT);
    sqlite3_bind_double(st, 7, j->created);
    sqlite3_bind_double(st, 8, j->finished);
    sqlite3_bind_int(st, 9, j->width);
    sqlite3_bind_int(st, 10, j->height);
    int rc = sqlite3_step(st) == SQLITE_DONE ? 0 : MF_EIO;
    if (rc < 0)
        mf_log_warn("job store: cannot save job %s: %s", j->id, sqlite3_errmsg(s->db));
    sqlite3_finalize(st);
    return rc;
}

static int delete_rows(struct mf_store *s, const char *sql, const char *job);

int mf_store_delete(struct mf_store *s, const char *id)
{
    if (s->db == NULL)
        return 0;
    mf_store_checkpoint_delete(s, id);
    delete_rows(s, "DELETE FROM restarts WHERE job = ?;", id);
    sqlite3_stmt *st = NULL;
    if (sqlite3_prepare_v2(s->db, "DELETE FROM jobs WHERE id = ?;", -1, &st, NULL) != SQLITE_OK)
        return MF_EIO;
    sqlite3_bind_text(st, 1, id, -1, SQLITE_TRANSIENT);
    int rc = sqlite3_step(st) == SQLITE_DONE ? 0 : MF_EIO;
    if (rc < 0)
        mf_log_warn("job store: cannot delete job %s: %s", id, sqlite3_errmsg(s->db));
    sqlite3_finalize(st);
    return rc;
}

static const char *text(sqlite3_stmt *st, int col)
{
    const unsigned char *t = sqlite3_column_text(st, col);
    return t ? (const char *)t : "";
}

int mf_store_each(struct mf_store *s, void (*fn)(void *user, const struct mf_store_job *job),
                  void *user)
{
    if (s->db == NULL)
        return 0;
    sqlite3_stmt *st = NULL;
    if (sqlite3_prepare_v2(s->db, "SELECT * FROM jobs ORDER BY created;", -1, &st, NULL) !=
        SQLITE_OK)
        return MF_EIO;
    int rc;
    while ((rc = sqlite3_step(st)) == SQLITE_ROW) {
        struct mf_store_job j = {text(st, 0),
                                 text(st, 1),
                                 text(st, 2),
                                 text(st, 3),
                                 text(st, 4),
                                 text(st, 5),
                                 sqlite3_column_double(st, 6),
                                 sqlite3_column_double(st, 7),
                                 sqlite3_column_int(st, 8),
                                 sqlite3_column_int(st, 9)};
        fn(user, &j);
    }
    sqlite3_finalize(st);
    return rc == SQLITE_DONE ? 0 : MF_EIO;
}

static int exec_plain(struct mf_store *s, const char *sql)
{
    char *err = NULL;
    int rc = sqlite3_exec(s->db, sql, NULL, NULL, &err) == SQLITE_OK ? 0 : MF_EIO;
    if (rc < 0)
        mf_log_warn("job store: %s: %s", sql, err ? err : "?");
    sqlite3_free(err);
    return rc;
}

static sqlite3_stmt *prepare(struct mf_store *s, const char *sql)
{
    sqlite3_stmt *st = NULL;
    if (sqlite3_prepare_v2(s->db, sql, -1, &st, NULL) != SQLITE_OK) {
        mf_log_warn("job store: %s: %s", sql, sqlite3_errmsg(s->db));
        return NULL;
    }
    return st;
}

static int step_done(struct mf_store *s, sqlite3_stmt *st)
{
    int rc = sqlite3_step(st) == SQLITE_DONE ? 0 : MF_EIO;
    if (rc < 0)
        mf_log_warn("job store: %s", sqlite3_errmsg(s->db));
    sqlite3_finalize(st);
    return rc;
}

static int delete_rows(struct mf_store *s, const char *sql, const char *job)
{
    sqlite3_stmt *st = prepare(s, sql);
    if (st == NULL)
        return MF_EIO;
    sqlite3_bind_text(st, 1, job, -1, SQLITE_TRANSIENT);
    return step_done(s, st);
}

int mf_store_checkpoint_put(struct mf_store *s, const char *job,
                            const struct mf_store_checkpoint *c,
                            const struct mf_store_lease_mark *marks, size_t n)
{
    if (s->db == NULL)
        return 0;
    if (exec_plain(s, "BEGIN IMMEDIATE;") < 0)
        return MF_EIO;
    int rc = delete_rows(s, "DELETE FROM checkpoint_leases WHERE job = ?;", job);
    sqlite3_stmt *st = rc == 0 ? prepare(s, "INSERT OR REPLACE INTO checkpoints VALUES "
                                            "(?,?,?,?,?,?,?);")
                               : NULL;
    if (st) {
        sqlite3_bind_text(st, 1, job, -1, SQLITE_TRANSIENT);
        sqlite3_bind_int64(st, 2, (sqlite3_int64)c->serial);
        sqlite3_bind_int64(st, 3, (sqlite3_int64)c->mutations);
        sqlite3_bind_double(st, 4, c->elapsed);
        sqlite3_bind_double(st, 5, c->wall);
        sqlite3_bind_double(st, 6, c->rate);
        sqlite3_bind_int(st, 7, c->clean);
        rc = step_done(s, st);
    } else {
        rc = MF_EIO;
    }
    for (size_t i = 0; rc == 0 && i < n; i++) {
        st = prepare(s, "INSERT INTO checkpoint_leases VALUES (?,?,?,?);");
        if (st == NULL) {
            rc = MF_EIO;
            break;
        }
        sqlite3_bind_text(st, 1, job, -1, SQLITE_TRANSIENT);
        sqlite3_bind_int64(st, 2, (sqlite3_int64)marks[i].lease);
        sqlite3_bind_int64(st, 3, (sqlite3_int64)marks[i].epoch);
        sqlite3_bind_int64(st, 4, (sqlite3_int64)marks[i].sequence);
        rc = step_done(s, st);
    }
    if (exec_plain(s, rc == 0 ? "COMMIT;" : "ROLLBACK;") < 0)
        rc = MF_EIO;
    return rc;
}

int mf_store_checkpoint_get(struct mf_store *s, const char *job, struct mf_store_checkpoint *c)
{
    memset(c, 0, sizeof(*c));
    if (s->db == NULL)
        return 0;
    sqlite3_stmt *st =
        prepare(s, "SELECT serial, mutations, elapsed, wall, rate, clean FROM checkpoints"
                   " WHERE job = ?;");
    if (st == NULL)
        return MF_EIO;
    sqlite3_bind_text(st, 1, job, -1, SQLITE_TRANSIENT);
    int rc = sqlite3_step(st);
    int found = rc == SQLITE_ROW;
    if (found) {
        c->serial = (uint64_t)sqlite3_column_int64(st, 0);
        c->mutations = (uint64_t)sqlite3_column_int64(st, 1);
        c->elapsed = sqlite3_column_double(st, 2);
        c->wall = sqlite3_column_double(st, 3);
        c->rate = sqlite3_column_double(st, 4);
        c->clean = sqlite3_column_int(st, 5);
    }
    sqlite3_finalize(st);
    return found ? 1 : rc == SQLITE_DONE ? 0 : MF_EIO;
}

int mf_store_checkpoint_delete(struct mf_store *s, const char *job)
{
    if (s->db == NULL)
        return 0;
    int rc = delete_rows(s, "DELETE FROM checkpoint_leases WHERE job = ?;", job);
    if (rc == 0)
        rc = delete_rows(s, "DELETE FROM checkpoints WHERE job = ?;", job);
    return rc;
}

int mf_store_restarts_get(struct mf_store *s, const char *job, int *restarts, double *lost)
{
    *restarts = 0;
    *lost = 0;
    if (s->db == NULL)
        return 0;
    sqlite3_stmt *st = prepare(s, "SELECT count, lost FROM restarts WHERE job = ?;");
    if (st == NULL)
        return MF_EIO;
    sqlite3_bind_text(st, 1, job, -1, SQLITE_TRANSIENT);
    if (sqlite3_step(st) == SQLITE_ROW) {
        *restarts = sqlite3_column_int(st, 0);
        *lost = sqlite3_column_double(st, 1);
    }
    sqlite3_finalize(st);
    return 0;
}

int mf_store_restarts_put(struct mf_store *s, const char *job, int restarts, double lost)
{
    if (s->db == NULL)
        return 0;
    sqlite3_stmt *st = prepare(s, "INSERT OR REPLACE INTO restarts VALUES (?,?,?);");
    if (st == NULL)
        return MF_EIO;
    sqlite3_bind_text(st, 1, job, -1, SQLITE_TRANSIENT);
    sqlite3_bind_int(st, 2, restarts);
    sqlite3_bind_double(st, 3, lost);
    return step_done(s, st);
}
