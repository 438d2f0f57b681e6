#include <stdio.h>
#include <string.h>

#include "farm_cmd.h"
#include "render_cmd.h"

static void usage(FILE *f)
{
    fprintf(f, "usage: metrofarm render SCENE [--algo pt|bdpt|pssmlt|mmlt] [-o out.exr] [options]\n"
               "       metrofarm submit|status|watch|cancel|fetch|workers ... (metrofarm "
               "submit --help)\n"
               "       metrofarm compare IMAGE.exr REFERENCE.exr [--mask-above L] [--ring R]\n"
               "       metrofarm render --help\n");
}

int main(int argc, char **argv)
{
    if (argc < 2) {
        usage(stderr);
        return MF_EXIT_USAGE;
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
