/* `metrofarm render`: one scene, one process, all cores. */
#ifndef MF_CLI_RENDER_CMD_H
#define MF_CLI_RENDER_CMD_H

/* Exit codes of the metrofarm command. */
enum {
    MF_EXIT_OK = 0,
    MF_EXIT_FAILURE = 1,  /* the render or an output file failed */
    MF_EXIT_USAGE = 2,    /* bad flags */
    MF_EXIT_SCENE = 3,    /* the scene could not be loaded */
    MF_EXIT_NO_LIGHT = 4, /* MCMC: no light reaches the camera (a black image is written) */
};

/* argv[0] is "render". Returns an exit code. */
int mf_render_cmd_main(int argc, char **argv);

/* metrofarm compare: error metrics of an image against a reference. */
int mf_compare_cmd_main(int argc, char **argv);

#endif
