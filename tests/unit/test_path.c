/* The names a daemon takes from the network before it builds a path from
 * them (issue 11, C1): relative, no "." or ".." component, no empty one,
 * bounded, of a small character set. */
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include <cmocka.h>

#include "base/path.h"

static void test_path_safe_relative_accepts_scene_files(void **state)
{
    (void)state;
    const char *ok[] = {"scene.json",
                        "meshes/bunny.ply",
                        "a/b/c/d.exr",
                        "wood floor.png",
                        "tex/albedo-2_v1.0+x@2,y=3.png",
                        ".hidden",
                        "a/..b",
                        "...",
                        NULL};
    for (int i = 0; ok[i]; i++)
        if (!mf_path_is_safe_relative(ok[i]))
            fail_msg("'%s' was refused", ok[i]);
}

static void test_path_safe_relative_refuses_escapes(void **state)
{
    (void)state;
    const char *bad[] = {"",      "/etc/passwd", "../x",   "a/../../x", "a/..", "..",
                         ".",     "./a",         "a/./b",  "a//b",      "a/",   "/",
                         "a\\b",  "a\nb",        "a:b",    "a*b",       "~/x",  "$HOME",
                         "a\x7f", "\xc3\xa9",    "a/\t/b", NULL};
    for (int i = 0; bad[i]; i++)
        if (mf_path_is_safe_relative(bad[i]))
            fail_msg("'%s' was accepted", bad[i]);
    assert_false(mf_path_is_safe_relative(NULL));
    char longest[MF_PATH_REL_MAX + 2];
    memset(longest, 'a', sizeof(longest));
    for (size_t i = 200; i < sizeof(longest); i += 201)
        longest[i] = '/';
    longest[MF_PATH_REL_MAX] = '\0';
    assert_true(mf_path_is_safe_relative(longest));
    longest[MF_PATH_REL_MAX] = 'a';
    longest[MF_PATH_REL_MAX + 1] = '\0';
    assert_false(mf_path_is_safe_relative(longest));
    char component[MF_PATH_COMPONENT_MAX + 2];
    memset(component, 'c', sizeof(component));
    component[MF_PATH_COMPONENT_MAX] = '\0';
    assert_true(mf_path_is_safe_relative(component));
    component[MF_PATH_COMPONENT_MAX] = 'c';
    component[MF_PATH_COMPONENT_MAX + 1] = '\0';
    assert_false(mf_path_is_safe_relative(component));
}

static void test_path_safe_id_is_one_plain_name(void **state)
{
    (void)state;
    assert_true(mf_path_is_safe_id("6b20f584-2996e9"));
    assert_true(mf_path_is_safe_id("job_1"));
    const char *bad[] = {"", "..", ".", "a/b", "../../x", "a b", "a.b", "j\n6", NULL};
    for (int i = 0; bad[i]; i++)
        if (mf_path_is_safe_id(bad[i]))
            fail_msg("'%s' was accepted", bad[i]);
    assert_false(mf_path_is_safe_id(NULL));
    char id[MF_PATH_ID_MAX + 2];
    memset(id, 'x', sizeof(id));
    id[MF_PATH_ID_MAX] = '\0';
    assert_true(mf_path_is_safe_id(id));
    id[MF_PATH_ID_MAX] = 'x';
    id[MF_PATH_ID_MAX + 1] = '\0';
    assert_false(mf_path_is_safe_id(id));
}

/* Issue 11, M1: a scene inside a job's folder names only files inside it. */
static void test_path_resolve_inside_stays_in_its_root(void **state)
{
    (void)state;
    char out[4096];
    const char *root = "/d/jobs/j/scene", *base = "/d/jobs/j/scene/a";
    assert_int_equal(mf_path_resolve_inside(base, "m.ply", root, out, sizeof(out)), 0);
    assert_string_equal(out, "/d/jobs/j/scene/a/m.ply");
    assert_int_equal(mf_path_resolve_inside(base, "../t/./x.png", root, out, sizeof(out)), 0);
    assert_string_equal(out, "/d/jobs/j/scene/t/x.png");
    assert_int_equal(mf_path_resolve_inside("d/s", "x//y.ply", "d/s", out, sizeof(out)), 0);
    assert_string_equal(out, "d/s/x/y.ply");
    static const char *const bad[] = {"/etc/passwd",
                                      "../../x.ply",
                                      "../../scene2/x.ply",
                                      "..",
                                      "../..",
                                      "",
                                      "../../../../../../../../etc/passwd"};
    for (size_t i = 0; i < sizeof(bad) / sizeof(bad[0]); i++)
        assert_true(mf_path_resolve_inside(base, bad[i], root, out, sizeof(out)) < 0);
    /* Without a root: the old rule (absolute as it is, else below base). */
    assert_int_equal(mf_path_resolve_inside(base, "/etc/x", NULL, out, sizeof(out)), 0);
    assert_string_equal(out, "/etc/x");
}

static void test_path_with_ext_replaces_only_the_last_components_extension(void **state)
{
    (void)state;
    char out[64];
    mf_path_with_ext("out.exr", ".png", out, sizeof(out));
    assert_string_equal(out, "out.png");
    mf_path_with_ext("a.b/render", ".json", out, sizeof(out));
    assert_string_equal(out, "a.b/render.json");
    mf_path_with_ext("dir/x.tar.exr", ".png", out, sizeof(out));
    assert_string_equal(out, "dir/x.tar.png");
    mf_path_with_ext("long-name.exr", ".json", out, 8);
    assert_string_equal(out, "long-na");
}

static void test_path_remove_tree_follows_no_link(void **state)
{
    (void)state;
    char root[256], path[400];
    const char *tmp = getenv("TMPDIR");
    snprintf(root, sizeof(root), "%s/test-path-XXXXXX", tmp && tmp[0] ? tmp : "/tmp");
    assert_non_null(mkdtemp(root));
    snprintf(path, sizeof(path), "%s/keep", root);
    FILE *f = fopen(path, "w");
    assert_non_null(f);
    fclose(f);
    snprintf(path, sizeof(path), "%s/tree/a/b", root);
    assert_int_equal(mf_path_mkdirs(path), 0);
    snprintf(path, sizeof(path), "%s/tree/a/b/file", root);
    f = fopen(path, "w");
    assert_non_null(f);
    fclose(f);
    char link_to[400], link_at[400];
    snprintf(link_to, sizeof(link_to), "%s/keep", root);
    snprintf(link_at, sizeof(link_at), "%s/tree/link", root);
    assert_int_equal(symlink(link_to, link_at), 0);
    snprintf(path, sizeof(path), "%s/tree", root);
    assert_int_equal(mf_path_remove_tree(path), 0);
    assert_int_equal(access(path, F_OK), -1);
    assert_int_equal(access(link_to, F_OK), 0);
    assert_int_equal(mf_path_remove_tree(path), 0); /* not there: no failure */
    assert_int_equal(mf_path_remove_tree(root), 0);
    assert_int_equal(access(root, F_OK), -1);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_path_safe_relative_accepts_scene_files),
        cmocka_unit_test(test_path_safe_relative_refuses_escapes),
        cmocka_unit_test(test_path_safe_id_is_one_plain_name),
        cmocka_unit_test(test_path_resolve_inside_stays_in_its_root),
        cmocka_unit_test(test_path_with_ext_replaces_only_the_last_components_extension),
        cmocka_unit_test(test_path_remove_tree_follows_no_link),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
