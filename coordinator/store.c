#include "store.h"

#include <sqlite3.h>
#include <stdio.h>
#include <string.h>

#include "base/error.h"
#include "base/log.h"

static const char *schema = "CREATE TABLE IF NOT EXISTS jobs ("
                            " id TEXT PRIMARY KEY, name TEXT, state TEXT, message TEXT,"
                            " scene TEXT, algo TEXT, created REAL, finished REAL,"
                            " width INTEGER, height INTEGER);";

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
    if (sqlite3_exec(s->db, schema, NULL, NULL, &err) != SQLITE_OK) {
        snprintf(why, why_len, "job store %s: %s", path, err ? err : "?");
        sqlite3_free(err);
        mf_store_close(s);
        return MF_EIO;
    }
    sqlite3_busy_timeout(s->db, 2000);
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

int mf_store_delete(struct mf_store *s, const char *id)
{
    if (s->db == NULL)
        return 0;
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
