#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "base/heap.h"
#include "farm_cmd.h"
#include "net/frame.h"
#include "render_cmd.h"

static void usage(FILE *f)
{
    fprintf(f, "usage: metrofarm render SCENE [--algo pt|bdpt|pssmlt|mmlt] [-o out.exr] [options]\n"
               "       metrofarm submit|status|watch|cancel|fetch|workers ... (metrofarm "
               "submit --help)\n"
               "       metrofarm compare IMAGE.exr REFERENCE.exr [--mask-above L] [--ring R]\n"
               "       metrofarm render --help\n"
               "       metrofarm --version\n"
               "       metrofarm --help\n"
               "Farm commands take --coordinator HOST:PORT, --token-file F, --tls and --json\n"
               "before or after the command.\n"
               "environment: $METROFARM_COORDINATOR, $METROFARM_TOKEN_FILE\n");
}

/* Global flags may come before the command, as git, docker and kubectl
 * take them: they are moved after it, where every farm command reads its
 * flags. Returns the new argument count. */
static int hoist_globals(int argc, char **argv, char **out)
{
    int n = 0, i = 1;
    char *globals[8];
    int g = 0;
    while (i < argc && argv[i][0] == '-' && g < 6) {
        int with_value =
            strcmp(argv[i], "--coordinator") == 0 || strcmp(argv[i], "--token-file") == 0;
        if (!with_value && strcmp(argv[i], "--json") != 0 && strcmp(argv[i], "--tls") != 0)
            break;
        globals[g++] = argv[i++];
        if (with_value && i < argc)
            globals[g++] = argv[i++];
    }
    out[n++] = argv[0];
    if (i < argc)
        out[n++] = argv[i++];
    for (int k = 0; k < g; k++)
        out[n++] = globals[k];
    while (i < argc)
        out[n++] = argv[i++];
    out[n] = NULL;
    return n;
}

static int run(int argc, char **argv)
{
    if (argc < 2) {
        usage(stderr);
        return MF_EXIT_USAGE;
    }
    if (strcmp(argv[1], "--version") == 0 || strcmp(argv[1], "version") == 0) {
        printf("%s (protocol %u.%u)\n", MF_BUILD_ID, MF_PROTO_MAJOR, MF_PROTO_MINOR);
        return MF_EXIT_OK;
    }
    if (strcmp(argv[1], "compare") == 0)
        return mf_compare_cmd_main(argc - 1, argv + 1);
    if (strcmp(argv[1], "render") == 0)
        return mf_render_cmd_main(argc - 1, argv + 1);
    static const char *farm[] = {"submit", "status", "watch", "cancel", "fetch", "workers"};
    for (size_t i = 0; i < sizeof(farm) / sizeof(farm[0]); i++)
        if (strcmp(argv[1], farm[i]) == 0)
            return mf_farm_cmd_main(argc - 1, argv + 1);
    if (strcmp(argv[1], "--help") == 0 || strcmp(argv[1], "-h") == 0) {
        usage(stdout);
        return MF_EXIT_OK;
    }
    fprintf(stderr, "metrofarm: unknown command '%s'\n", argv[1]);
    usage(stderr);
    return MF_EXIT_USAGE;
}

int main(int argc, char **argv)
{
    mf_heap_tune();
    char **args = calloc((size_t)argc + 1, sizeof(char *));
    if (args == NULL)
        return MF_EXIT_FAILURE;
    int code = run(hoist_globals(argc, argv, args), args);
    free(args);
    return code;
}
