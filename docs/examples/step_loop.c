/* The step-form controller in a host-owned control loop, with a perception
 * thread and a command thread, as the user guide's integration chapter
 * shows it. The cameras and the robot are stand-ins (synthetic GelSlims
 * and a robot that goes exactly where it is told); replace the functions
 * marked "your code".
 *
 * Usage: step_loop MODEL.onnx [SECONDS]
 * Build: cc -std=c11 step_loop.c -o step_loop $(pkg-config --cflags --libs tactile) -lpthread
 *
 * After SECONDS (default 1) the cameras stop: the controller notices the
 * stale answers, ramps the velocity to zero and asks for a stop. */
#define _POSIX_C_SOURCE 200809L /* clock_gettime, clock_nanosleep */
#include <pthread.h>
#include <stdatomic.h>
#include <stdio.h>
#include <stdlib.h>
#include <time.h>

#include "tactile.h"

enum { ROWS = 320, COLS = 427, IMAGE_BYTES = ROWS * COLS * 3 };

/* ANCHOR: clock */
static uint64_t monotonic_ns(void) {
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return (uint64_t)t.tv_sec * 1000000000u + (uint64_t)t.tv_nsec;
}
/* ANCHOR_END: clock */

static void sleep_until(uint64_t deadline_ns) {
    struct timespec t = {(time_t)(deadline_ns / 1000000000u), (long)(deadline_ns % 1000000000u)};
    while (clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &t, NULL) != 0) {
    }
}

/* --- Stand-ins: your code ------------------------------------------------ */

static tactile_synthetic *gel[2];
static atomic_int cameras_on = 1;
static double robot_position[3] = {0.45, 0.0, 0.35};

/* Blocks until the next synchronised pair; its capture time on
 * CLOCK_MONOTONIC. Returns 0, or -1 when the cameras have stopped. */
static int read_pair(uint8_t *left, uint8_t *right, uint64_t *capture_ns) {
    static uint64_t next;
    if (!atomic_load(&cameras_on)) return -1;
    next = next ? next + 33333333u : monotonic_ns(); /* 30 Hz */
    sleep_until(next);
    *capture_ns = monotonic_ns();
    if (tactile_synthetic_read(gel[0], left, IMAGE_BYTES, NULL) != TACTILE_OK ||
        tactile_synthetic_read(gel[1], right, IMAGE_BYTES, NULL) != TACTILE_OK)
        return -1;
    return 0;
}

static void robot_read(double position[3], double velocity[3]) {
    for (int i = 0; i < 3; i++) position[i] = robot_position[i], velocity[i] = 0.0;
}
static void robot_move_by(const double delta[3]) {
    for (int i = 0; i < 3; i++) robot_position[i] += delta[i];
}
static void robot_move_at(const double velocity[3], double dt) {
    for (int i = 0; i < 3; i++) robot_position[i] += velocity[i] * dt;
}
static void robot_stop_and_hold(void) {}

/* --- The integration ------------------------------------------------------ */

#define TRY(call)                                                                       \
    do {                                                                                \
        tactile_status s_ = (call);                                                     \
        if (s_ != TACTILE_OK) {                                                         \
            fprintf(stderr, "%s: %s\n", tactile_status_name(s_), tactile_last_error()); \
            exit(1);                                                                    \
        }                                                                               \
    } while (0)

/* ANCHOR: perception */
/* The perception thread: one feed per pair of frames, at the cameras' rate. */
static void *perception_main(void *arg) {
    tactile_controller *controller = arg;
    static uint8_t left[IMAGE_BYTES], right[IMAGE_BYTES];
    uint64_t capture_ns;
    tactile_perception answer;
    while (read_pair(left, right, &capture_ns) == 0) {
        tactile_status s = tactile_controller_feed(controller, left, right, IMAGE_BYTES, capture_ns, &answer);
        if (s != TACTILE_OK) /* a wrong image length, or a handle that is not live */
            fprintf(stderr, "feed: %s: %s\n", tactile_status_name(s), tactile_last_error());
        else if (!answer.valid) /* perception or policy failed: the command side ramps to zero */
            fprintf(stderr, "feed: no answer: %s\n", tactile_status_name(answer.status));
    }
    return NULL;
}
/* ANCHOR_END: perception */

int main(int argc, char **argv) {
    static uint8_t left[IMAGE_BYTES], right[IMAGE_BYTES];
    double seconds = argc > 2 ? atof(argv[2]) : 1.0;
    if (argc < 2) {
        fprintf(stderr, "usage: %s MODEL.onnx [SECONDS]\n", argv[0]);
        return 2;
    }
    TRY(tactile_synthetic_new(TACTILE_SIDE_LEFT, 1, ROWS, COLS, &gel[0]));
    TRY(tactile_synthetic_new(TACTILE_SIDE_RIGHT, 2, ROWS, COLS, &gel[1]));

    /* ANCHOR: setup */
    tactile_controller_options options;
    tactile_policy *policy = NULL;
    tactile_controller *controller = NULL;

    /* NULL pipeline options: the pipeline the model declares (the shipped
     * hhd-sfe-pt.onnx was trained on fast preprocessing and takes HHD). */
    TRY(tactile_policy_load(argv[1], NULL, NULL, &policy));

    /* options.pipeline and options.shaping stay NULL: the defaults. The
     * pipeline's are TACTILE_MODE_FROM_MODEL and
     * TACTILE_REPRESENTATION_FROM_MODEL: the policy's pipeline. */
    TRY(tactile_controller_options_default(&options));
    /* Your robot, in its base frame: metres, seconds. Start from a profile
     * (which sets struct_size), then set what differs. */
    tactile_robot robot;
    TRY(tactile_robot_from_profile("panda", &robot));
    robot.command_kind = TACTILE_COMMAND_DELTA_POSE; /* or TACTILE_COMMAND_VELOCITY */
    robot.rate_hz = 100.0;                           /* you call step at this rate */
    robot.max_speed = 1.0;                           /* m/s */
    robot.max_accel = 5.0;                           /* m/s^2 */
    robot.max_jerk = 500.0;                          /* m/s^3 */
    const double lo[3] = {0.25, -0.25, 0.15}, hi[3] = {0.65, 0.25, 0.55};
    /* The tool points down: tool z = -base z, tool x = base x (row-major). */
    const double tool_to_base[9] = {1, 0, 0, 0, -1, 0, 0, 0, -1};
    for (int i = 0; i < 3; i++) robot.workspace_min[i] = lo[i], robot.workspace_max[i] = hi[i];
    for (int i = 0; i < 9; i++) robot.tool_to_base[i] = tool_to_base[i];
    options.robot = &robot; /* read by tactile_controller_new only */
    /* The default shaping: 0.15 m/s, 1 m/s^2, 100 m/s^3, stale after
     * 60 ms, 3 mm/s deadband, 2 mm from the walls; a stop on a clock fault
     * (10 ms), a robot 50 mm off its set-point, or a 0.2 s gap. To change
     * it: tactile_shaping shaping; tactile_shaping_default(&shaping);
     * shaping.max_speed = 0.1; options.shaping = &shaping; */

    /* The controller owns the policy from here on, even if this fails. */
    TRY(tactile_controller_new(&options, policy, &controller));
    /* ANCHOR_END: setup */

    /* ANCHOR: tare */
    /* Tare with the object grasped and nobody touching it. */
    uint64_t capture_ns;
    if (read_pair(left, right, &capture_ns) != 0) return 1;
    TRY(tactile_controller_tare(controller, left, right, IMAGE_BYTES));
    /* ANCHOR_END: tare */

    /* Someone pushes: the gels shear along their image u axis. */
    TRY(tactile_synthetic_set_load(gel[0], 3.0, 0.0, 20.0, 0.0));
    TRY(tactile_synthetic_set_load(gel[1], 3.0, 0.0, 20.0, 0.0));

    /* ANCHOR: command */
    pthread_t perception;
    if (pthread_create(&perception, NULL, perception_main, controller) != 0) return 1;

    const uint64_t period_ns = (uint64_t)(1e9 / robot.rate_hz);
    const uint64_t start_ns = monotonic_ns();
    tactile_robot_state state;
    tactile_command cmd;
    int exit_code = 0;
    for (uint64_t tick = 1;; tick++) {
        sleep_until(start_ns + tick * period_ns); /* absolute deadlines: no drift */
        robot_read(state.position, state.velocity);
        state.time_ns = monotonic_ns();
        tactile_status s = tactile_controller_step(controller, &state, state.time_ns, &cmd);
        if (s != TACTILE_OK) { /* cmd was not written: stop the robot yourself */
            fprintf(stderr, "step: %s: %s\n", tactile_status_name(s), tactile_last_error());
            robot_stop_and_hold();
            exit_code = 1;
            break;
        }
        switch (cmd.kind) {
        case TACTILE_COMMAND_DELTA_POSE: robot_move_by(cmd.value); break;
        case TACTILE_COMMAND_VELOCITY: robot_move_at(cmd.value, 1.0 / robot.rate_hz); break;
        case TACTILE_COMMAND_STOP: robot_stop_and_hold(); break;
        case TACTILE_COMMAND_NONE: break; /* holding: send nothing */
        }
        if (tick % 25 == 0 || cmd.kind == TACTILE_COMMAND_STOP)
            printf("t %.2f s: kind %u hold %u, v (%+.4f, %+.4f, %+.4f) m/s\n", (double)tick * period_ns * 1e-9,
                   cmd.kind, cmd.hold, cmd.velocity[0], cmd.velocity[1], cmd.velocity[2]);
        if (tick * period_ns >= (uint64_t)(seconds * 1e9)) atomic_store(&cameras_on, 0);
        /* (The very first tick, before any answer, is a STOP too.) */
        if (!atomic_load(&cameras_on) && cmd.kind == TACTILE_COMMAND_STOP) break;
    }
    atomic_store(&cameras_on, 0);
    pthread_join(perception, NULL);
    tactile_controller_free(controller); /* frees the policy too */
    /* ANCHOR_END: command */
    tactile_synthetic_free(gel[0]);
    tactile_synthetic_free(gel[1]);
    return exit_code;
}
