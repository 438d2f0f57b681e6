/* The job store's checkpoint and restart rows (coordinator/store.c) and
 * the atomic record write (coordinator/record.c): what is recorded comes
 * back exactly, a newer checkpoint replaces the older one and its lease
 * marks, a deleted job leaves no rows, the store survives a reopen, and
 * an atomic write leaves no temporary file. (A checkpoint whose lease
 * marks were not replaced would fail: the marks are keyed by job and lease.)
 * prep.rec keeps the separate pass's per-pixel variance, and one of the
 * layout before it still loads. */
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cmocka.h>

#include "coord_int.h"
#include "record.h"
#include "store.h"

static char dir[64], db[128];

static int setup(void **state)
{
    (void)state;
    snprintf(dir, sizeof(dir), "/tmp/mf-store-XXXXXX");
    assert_non_null(mkdtemp(dir));
    snprintf(db, sizeof(db), "%s/jobs.sqlite", dir);
    return 0;
}

static int teardown(void **state)
{
    (void)state;
    char cmd[128];
    snprintf(cmd, sizeof(cmd), "rm -rf %s", dir);
    return system(cmd) == 0 ? 0 : -1;
}

static void checkpoint_rows_round_trip_and_replace(void **state)
{
    (void)state;
    struct mf_store s;
    char why[300];
    assert_int_equal(mf_store_open(&s, db, why, sizeof(why)), 0);
    struct mf_store_checkpoint c = {1, 1000, 2.5, 1.7e9, 400.0, 0}, got;
    struct mf_store_lease_mark m[2] = {{5, 1, 3}, {6, 2, 7}};
    assert_int_equal(mf_store_checkpoint_get(&s, "j1", &got), 0);
    assert_int_equal(mf_store_checkpoint_put(&s, "j1", &c, m, 2), 0);
    c = (struct mf_store_checkpoint){2, 2500, 5.0, 1.7e9 + 2.5, 600.0, 1};
    assert_int_equal(mf_store_checkpoint_put(&s, "j1", &c, m, 1), 0);
    assert_int_equal(mf_store_restarts_put(&s, "j1", 2, 1234.5), 0);
    mf_store_close(&s);
    /* Reopened: the newer checkpoint, exactly. */
    assert_int_equal(mf_store_open(&s, db, why, sizeof(why)), 0);
    assert_int_equal(mf_store_checkpoint_get(&s, "j1", &got), 1);
    assert_true(got.serial == 2 && got.mutations == 2500 && got.elapsed == 5.0 &&
                got.wall == 1.7e9 + 2.5 && got.rate == 600.0 && got.clean == 1);
    int restarts;
    double lost;
    assert_int_equal(mf_store_restarts_get(&s, "j1", &restarts, &lost), 0);
    assert_int_equal(restarts, 2);
    assert_true(lost == 1234.5);
    assert_int_equal(mf_store_checkpoint_get(&s, "j2", &got), 0);
    /* Retention removes every row of the job. */
    assert_int_equal(mf_store_delete(&s, "j1"), 0);
    assert_int_equal(mf_store_checkpoint_get(&s, "j1", &got), 0);
    assert_int_equal(mf_store_restarts_get(&s, "j1", &restarts, &lost), 0);
    assert_int_equal(restarts, 0);
    mf_store_close(&s);
}

static void atomic_write_leaves_the_whole_file_only(void **state)
{
    (void)state;
    char path[160], tmp[170];
    snprintf(path, sizeof(path), "%s/films.ckpt", dir);
    snprintf(tmp, sizeof(tmp), "%s.tmp", path);
    const char a[] = "head", b[] = "films";
    struct record_part parts[2] = {{a, 4}, {b, 5}};
    assert_int_equal(record_write_atomic(path, parts, 2), 0);
    struct stat st;
    assert_int_equal(stat(path, &st), 0);
    assert_int_equal(st.st_size, 9);
    assert_int_not_equal(stat(tmp, &st), 0);
    FILE *f = fopen(path, "rb");
    assert_non_null(f);
    struct record_in r = {f, 0};
    char got[10] = "";
    record_get(&r, got, 9);
    assert_false(r.failed);
    assert_memory_equal(got, "headfilms", 9);
    record_get(&r, got, 1); /* past the end: fails, reads zeros */
    assert_true(r.failed && got[0] == 0);
    fclose(f);
    /* A folder that does not exist: an error, no file. */
    snprintf(path, sizeof(path), "%s/missing/films.ckpt", dir);
    assert_int_not_equal(record_write_atomic(path, parts, 2), 0);
}

/* A job with a 4 x 2 prep: one pool class, two chains, the separate
 * pass's image and per-pixel variance; its records go to dir. */
static struct job *prep_job(void)
{
    struct job *j = calloc(1, sizeof(*j));
    assert_non_null(j);
    snprintf(j->dir, sizeof(j->dir), "%s", dir);
    snprintf(j->id, sizeof(j->id), "j1");
    struct mf_engine_prep *p = &j->prep;
    p->width = 4;
    p->height = 2;
    p->chains = 2;
    p->groups = 1;
    p->pool.classes = 1;
    p->pool.cls = calloc(1, sizeof(*p->pool.cls));
    p->seeds = calloc(2, sizeof(*p->seeds));
    p->direct = calloc(24, sizeof(float));
    p->direct_var = calloc(8, sizeof(float));
    assert_true(p->pool.cls && p->seeds && p->direct && p->direct_var);
    p->pool.b = 0.25;
    for (int i = 0; i < 8; i++) {
        p->direct[3 * i] = p->direct[3 * i + 1] = p->direct[3 * i + 2] = (float)i;
        p->direct_var[i] = 0.5f * (float)i;
    }
    return j;
}

static void free_job(struct job *j)
{
    mf_engine_prep_close(&j->prep);
    free(j);
}

/* prep.rec keeps the separate pass's per-pixel variance across a restart;
 * one of the layout before it (magic MFPR2, no variance at its end) still
 * loads, with the variance unknown (NULL, counted as 0); one cut inside
 * the variance does not. */
static void prep_record_keeps_the_pass_variance(void **state)
{
    (void)state;
    struct job *j = prep_job(), *k = calloc(1, sizeof(*k));
    assert_non_null(k);
    assert_int_equal(record_prep_save(j), 0);
    snprintf(k->dir, sizeof(k->dir), "%s", dir);
    char why[200];
    assert_int_equal(record_prep_load(k, why, sizeof(why)), 0);
    assert_non_null(k->prep.direct_var);
    assert_memory_equal(k->prep.direct_var, j->prep.direct_var, 8 * sizeof(float));
    assert_memory_equal(k->prep.direct, j->prep.direct, 24 * sizeof(float));
    free_job(k);

    char path[160];
    snprintf(path, sizeof(path), "%s/prep.rec", dir);
    FILE *f = fopen(path, "r+b");
    assert_non_null(f);
    assert_int_equal(fseek(f, 0, SEEK_END), 0);
    long size = ftell(f);
    const uint64_t old_magic = 0x325250464dULL; /* "MFPR2" */
    assert_int_equal(fseek(f, 0, SEEK_SET), 0);
    assert_int_equal(fwrite(&old_magic, sizeof(old_magic), 1, f), 1);
    fclose(f);
    /* The older layout ends after the image: without the flag and floats. */
    assert_int_equal(truncate(path, size - 8 - 8 * (long)sizeof(float)), 0);
    k = calloc(1, sizeof(*k));
    assert_non_null(k);
    snprintf(k->dir, sizeof(k->dir), "%s", dir);
    assert_int_equal(record_prep_load(k, why, sizeof(why)), 0);
    assert_null(k->prep.direct_var);
    assert_memory_equal(k->prep.direct, j->prep.direct, 24 * sizeof(float));
    free_job(k);

    /* The current layout cut inside the variance: refused. */
    assert_int_equal(record_prep_save(j), 0);
    assert_int_equal(truncate(path, size - 4), 0);
    k = calloc(1, sizeof(*k));
    assert_non_null(k);
    snprintf(k->dir, sizeof(k->dir), "%s", dir);
    assert_int_not_equal(record_prep_load(k, why, sizeof(why)), 0);
    free_job(k);
    free_job(j);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(checkpoint_rows_round_trip_and_replace),
        cmocka_unit_test(atomic_write_leaves_the_whole_file_only),
        cmocka_unit_test(prep_record_keeps_the_pass_variance),
    };
    return cmocka_run_group_tests(tests, setup, teardown);
}
