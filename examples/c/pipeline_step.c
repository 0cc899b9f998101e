/* libtactile from C: the pipeline on a bundled sample pair, then the
 * controller in step form for a few ticks of a host-owned loop.
 * Usage: pipeline_step FIXTURE_DIR (raw RGB made from the bundled PNGs by
 * `make test-c`) */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "tactile.h"

enum { IMAGE = 320 * 427 * 3 };

static unsigned char *load(const char *dir, const char *name) {
    char path[1024];
    unsigned char *data = malloc(IMAGE);
    FILE *f;
    snprintf(path, sizeof path, "%s/%s", dir, name);
    f = fopen(path, "rb");
    if (!f || !data || fread(data, 1, IMAGE, f) != IMAGE) {
        fprintf(stderr, "cannot read %s\n", path);
        exit(1);
    }
    fclose(f);
    return data;
}

#define TRY(call)                                                                        \
    do {                                                                                 \
        tactile_status s_ = (call);                                                      \
        if (s_ != TACTILE_OK) {                                                          \
            fprintf(stderr, "%s: %s\n", tactile_status_name(s_), tactile_last_error());  \
            return 1;                                                                    \
        }                                                                                \
    } while (0)

int main(int argc, char **argv) {
    char model[1024];
    unsigned char *lb, *lc, *rb, *rc;
    tactile_pipeline *pipeline = NULL;
    tactile_policy *policy = NULL;
    tactile_controller *controller = NULL;
    tactile_controller_options options;
    tactile_robot robot;
    tactile_perception answer;
    tactile_robot_state state;
    tactile_command cmd;
    static float hhd[8 * 13 * 18];
    uint64_t now = 1000000000u;
    int tick, i;
    if (argc != 2) {
        fprintf(stderr, "usage: %s FIXTURE_DIR\n", argv[0]);
        return 2;
    }
    lb = load(argv[1], "pair00_left_base.rgb"), lc = load(argv[1], "pair00_left_current.rgb");
    rb = load(argv[1], "pair00_right_base.rgb"), rc = load(argv[1], "pair00_right_current.rgb");

    TRY(tactile_pipeline_new(NULL, &pipeline));
    TRY(tactile_pipeline_set_base(pipeline, TACTILE_SIDE_LEFT, lb, IMAGE));
    TRY(tactile_pipeline_set_base(pipeline, TACTILE_SIDE_RIGHT, rb, IMAGE));
    TRY(tactile_pipeline_process(pipeline, lc, rc, IMAGE, hhd, sizeof hhd / sizeof *hhd));
    printf("libtactile %s: left sol_u[0] = %.4f\n", tactile_version(), hhd[0]);
    tactile_pipeline_free(pipeline);

    snprintf(model, sizeof model, "%s/linear_hhd.onnx", argv[1]);
    TRY(tactile_policy_load(model, NULL, NULL, &policy));
    TRY(tactile_controller_options_default(&options));
    TRY(tactile_robot_from_profile("panda", &robot));
    options.robot = &robot; /* read by tactile_controller_new only */
    TRY(tactile_controller_new(&options, policy, &controller)); /* owns the policy now */
    TRY(tactile_controller_tare(controller, lb, rb, IMAGE));
    TRY(tactile_controller_feed(controller, lc, rc, IMAGE, now, &answer));
    printf("policy: v_tool = (%+.4f, %+.4f, %+.4f) m/s\n", answer.velocity[0], answer.velocity[1], answer.velocity[2]);
    memset(&state, 0, sizeof state);
    state.position[0] = 0.45, state.position[2] = 0.35;
    for (tick = 0; tick < 5; tick++, now += 10000000u) {
        TRY(tactile_controller_step(controller, &state, now, &cmd));
        printf("tick %d: kind %u, delta (%+.6f, %+.6f, %+.6f) m\n", tick, cmd.kind, cmd.value[0], cmd.value[1],
               cmd.value[2]);
        for (i = 0; i < 3; i++) state.position[i] = cmd.position[i]; /* a perfect robot */
    }
    tactile_controller_free(controller);
    free(lb), free(lc), free(rb), free(rc);
    return 0;
}
