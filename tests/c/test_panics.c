/* A panic in each stage of the control path, through the C ABI: the call
 * returns TACTILE_ERR_PANIC (nothing unwinds into C), the step says STOP,
 * and a controller that panicked stays stopped until it is freed. Also the
 * closed-loop run (tactile_sim_run) with each stage panicking: a status,
 * no hang. Needs the library built with the fault-injection feature (make
 * test-c-panics links it apart; it is never shipped), whose test-only
 * entry point is declared here, not in the header.
 * Usage: test_panics FIXTURE_DIR */
#define _POSIX_C_SOURCE 200809L
#include <pthread.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include <unistd.h>

#include "tactile.h"

/* 1 sensor, 2 perception, 3 policy, 4 shaping, 5 embodiment; 0 none. */
tactile_status tactile_testing_inject_panic(uint32_t stage);
enum { NONE = 0, SENSOR = 1, PERCEPTION = 2, POLICY = 3, SHAPING = 4, EMBODIMENT = 5 };
static const char *const STAGES[] = {"none", "sensor", "perception", "policy", "shaping", "embodiment"};

static int failures = 0;
static const char *fixtures = NULL;
static const char *stage_name = "";

#define CHECK(cond)                                                                          \
    do {                                                                                     \
        if (!(cond)) {                                                                       \
            fprintf(stderr, "%s:%d: [%s] CHECK failed: %s (last error: %s)\n", __FILE__,     \
                    __LINE__, stage_name, #cond, tactile_last_error());                      \
            failures++;                                                                      \
        }                                                                                    \
    } while (0)
#define CHECK_OK(call) CHECK((call) == TACTILE_OK)

enum { ROWS = 320, COLS = 427, IMAGE = ROWS * COLS * 3 };
static const uint64_t PERIOD_NS = 10000000ull; /* lbr_med: 100 Hz */

static unsigned char *image(const char *side, const char *which) {
    char path[1024];
    FILE *f;
    unsigned char *data = malloc(IMAGE);
    snprintf(path, sizeof path, "%s/pair01_%s_%s.rgb", fixtures, side, which);
    f = fopen(path, "rb");
    if (!f || !data || fread(data, 1, IMAGE, f) != IMAGE) {
        fprintf(stderr, "cannot read %s\n", path);
        exit(2);
    }
    fclose(f);
    return data;
}

static unsigned char *lb, *lc, *rb, *rc;

static void sleep_us(long us) {
    struct timespec t;
    t.tv_sec = 0, t.tv_nsec = us * 1000;
    nanosleep(&t, NULL);
}

/* A controller for the lbr_med profile that has been fed and has moved. */
static tactile_controller *moving_controller(tactile_robot_state *state, uint64_t *now) {
    char path[1024];
    tactile_policy *policy = NULL;
    tactile_controller_options opts;
    tactile_robot robot;
    tactile_controller *c = NULL;
    tactile_perception answer;
    tactile_command cmd;
    int i, moved = 0;
    snprintf(path, sizeof path, "%s/linear_hhd.onnx", fixtures);
    CHECK_OK(tactile_policy_load(path, NULL, NULL, &policy));
    CHECK_OK(tactile_controller_options_default(&opts));
    CHECK_OK(tactile_robot_from_profile("lbr_med", &robot));
    opts.robot = &robot;
    CHECK_OK(tactile_controller_new(&opts, policy, &c));
    CHECK_OK(tactile_controller_tare(c, lb, rb, IMAGE));
    memset(state, 0, sizeof *state);
    state->position[0] = 0.55, state->position[2] = 0.40;
    for (i = 0; i < 5; i++, *now += PERIOD_NS) {
        CHECK_OK(tactile_controller_feed(c, lc, rc, IMAGE, *now, &answer));
        CHECK_OK(tactile_controller_step(c, state, *now, &cmd));
        if (cmd.kind == TACTILE_COMMAND_DELTA_POSE && cmd.hold == TACTILE_HOLD_NONE) moved = 1;
        memcpy(state->position, cmd.position, sizeof cmd.position); /* a perfect robot */
    }
    CHECK(moved);
    return c;
}

/* A panic at `stage` during feed (perception, policy) or step (shaping,
 * embodiment): that call returns TACTILE_ERR_PANIC; every later step says
 * STOP (the first with the panic's status), also once the injection is
 * off, and a resume does not clear it. */
static void test_controller_stage(uint32_t stage) {
    tactile_robot_state state;
    tactile_command cmd;
    tactile_perception answer;
    uint64_t now = 1000000000ull;
    int i;
    tactile_controller *c;
    stage_name = STAGES[stage];
    c = moving_controller(&state, &now);
    CHECK_OK(tactile_testing_inject_panic(stage));
    if (stage == PERCEPTION || stage == POLICY) {
        CHECK(tactile_controller_feed(c, lc, rc, IMAGE, now, &answer) == TACTILE_ERR_PANIC);
        CHECK(strstr(tactile_last_error(), "injected panic") != NULL);
    }
    memset(&cmd, 0, sizeof cmd);
    CHECK(tactile_controller_step(c, &state, now, &cmd) == TACTILE_ERR_PANIC);
    CHECK(cmd.kind == TACTILE_COMMAND_STOP && cmd.hold == TACTILE_HOLD_FAULT);
    CHECK_OK(tactile_testing_inject_panic(NONE));
    CHECK(tactile_controller_resume(c) == TACTILE_ERR_PANIC);
    for (i = 1; i <= 3; i++) {
        memset(&cmd, 0, sizeof cmd);
        CHECK(tactile_controller_step(c, &state, now + (uint64_t)i * PERIOD_NS, &cmd) == TACTILE_ERR_PANIC);
        CHECK(cmd.kind == TACTILE_COMMAND_STOP && cmd.hold == TACTILE_HOLD_FAULT);
        CHECK(strstr(tactile_last_error(), "earlier call on this controller panicked") != NULL);
    }
    CHECK(tactile_controller_feed(c, lc, rc, IMAGE, now, &answer) == TACTILE_ERR_PANIC);
    CHECK_OK(tactile_controller_stop(c)); /* a stop always goes through */
    tactile_controller_free(c);
}

/* The two threads of the header's model: the policy panics on the feeding
 * thread while the other one steps; the stepping thread is told STOP. */
struct feeder {
    tactile_controller *controller;
    pthread_mutex_t lock;
    int fed, panicked, quit;
    uint64_t capture_ns;
};

static void *feeder_main(void *arg) {
    struct feeder *f = arg;
    for (;;) {
        tactile_perception answer;
        uint64_t capture;
        int quit;
        tactile_status s;
        pthread_mutex_lock(&f->lock);
        quit = f->quit, capture = f->capture_ns;
        pthread_mutex_unlock(&f->lock);
        if (quit) break;
        s = tactile_controller_feed(f->controller, lc, rc, IMAGE, capture, &answer);
        pthread_mutex_lock(&f->lock);
        f->fed++;
        if (s == TACTILE_ERR_PANIC) f->panicked = 1;
        pthread_mutex_unlock(&f->lock);
        if (s == TACTILE_ERR_PANIC) break;
        sleep_us(2000);
    }
    return NULL;
}

static void test_panic_on_the_feeding_thread(void) {
    tactile_robot_state state;
    tactile_command cmd;
    uint64_t now = 1000000000ull;
    pthread_t thread;
    struct feeder f;
    int tick, panicked = 0, stop_seen = 0, fed = 0;
    stage_name = "policy, two threads";
    memset(&f, 0, sizeof f);
    f.controller = moving_controller(&state, &now);
    f.capture_ns = now;
    pthread_mutex_init(&f.lock, NULL);
    CHECK(pthread_create(&thread, NULL, feeder_main, &f) == 0);
    for (tick = 0; tick < 2000 && !stop_seen; tick++, now += PERIOD_NS) {
        tactile_status s;
        pthread_mutex_lock(&f.lock);
        f.capture_ns = now;
        fed = f.fed;
        pthread_mutex_unlock(&f.lock);
        if (fed >= 5 && !panicked) {
            CHECK_OK(tactile_testing_inject_panic(POLICY));
            panicked = 1;
        }
        memset(&cmd, 0, sizeof cmd);
        s = tactile_controller_step(f.controller, &state, now, &cmd);
        if (s == TACTILE_ERR_PANIC) {
            CHECK(cmd.kind == TACTILE_COMMAND_STOP && cmd.hold == TACTILE_HOLD_FAULT);
            stop_seen = 1;
        } else {
            CHECK(s == TACTILE_OK);
            memcpy(state.position, cmd.position, sizeof cmd.position);
        }
        sleep_us(1000);
    }
    CHECK(panicked && stop_seen);
    pthread_mutex_lock(&f.lock);
    f.quit = 1;
    pthread_mutex_unlock(&f.lock);
    pthread_join(thread, NULL);
    CHECK(f.panicked);
    CHECK_OK(tactile_testing_inject_panic(NONE));
    tactile_controller_free(f.controller);
    pthread_mutex_destroy(&f.lock);
}

/* A sensor handle's read, and the closed-loop run with each stage
 * panicking: TACTILE_ERR_PANIC, and the run returns. */
static void test_sensor_and_sim_run(void) {
    char path[1024];
    uint32_t stage;
    tactile_synthetic *gel = NULL;
    tactile_frame_info info;
    unsigned char *frame = malloc(IMAGE);
    stage_name = "sensor";
    CHECK_OK(tactile_synthetic_new(TACTILE_SIDE_LEFT, 1, ROWS, COLS, &gel));
    CHECK_OK(tactile_synthetic_read(gel, frame, IMAGE, &info));
    CHECK_OK(tactile_testing_inject_panic(SENSOR));
    CHECK(tactile_synthetic_read(gel, frame, IMAGE, &info) == TACTILE_ERR_PANIC);
    CHECK_OK(tactile_testing_inject_panic(NONE));
    tactile_synthetic_free(gel);
    free(frame);
    snprintf(path, sizeof path, "%s/linear_hhd.onnx", fixtures);
    for (stage = SENSOR; stage <= EMBODIMENT; stage++) {
        tactile_policy *policy = NULL;
        tactile_sim_options sim;
        tactile_sim_report report;
        stage_name = STAGES[stage];
        CHECK_OK(tactile_policy_load(path, NULL, NULL, &policy));
        CHECK_OK(tactile_sim_options_default(&sim));
        sim.seconds = 1.0;
        CHECK_OK(tactile_testing_inject_panic(stage));
        CHECK(tactile_sim_run(&sim, policy, &report) == TACTILE_ERR_PANIC);
        CHECK(strstr(tactile_last_error(), "injected panic") != NULL);
        CHECK_OK(tactile_testing_inject_panic(NONE));
    }
    stage_name = "none";
    CHECK(tactile_testing_inject_panic(7) == TACTILE_ERR_INVALID_ARGUMENT);
}

int main(int argc, char **argv) {
    uint32_t stage;
    if (argc != 2) {
        fprintf(stderr, "usage: %s FIXTURE_DIR\n", argv[0]);
        return 2;
    }
    fixtures = argv[1];
    /* A hang is a failure too. */
    alarm(120);
    lb = image("left", "base"), lc = image("left", "current");
    rb = image("right", "base"), rc = image("right", "current");
    for (stage = PERCEPTION; stage <= EMBODIMENT; stage++) test_controller_stage(stage);
    test_panic_on_the_feeding_thread();
    test_sensor_and_sim_run();
    free(lb), free(lc), free(rb), free(rc);
    if (failures) {
        fprintf(stderr, "test_panics: %d checks failed\n", failures);
        return 1;
    }
    printf("test_panics: a panic in each stage returned TACTILE_ERR_PANIC with STOP, and latched\n");
    return 0;
}
