/* The header's threading model under a race detector: one thread feeds
 * frames (perception and the policy) while another steps (commands) on
 * one controller, with the pipeline's own worker thread on. make test runs
 * it under valgrind's Helgrind and DRD (tests/c/valgrind.supp lists what
 * is suppressed, and why); it also checks what the threads computed.
 * Usage: test_two_threads FIXTURE_DIR */
#define _POSIX_C_SOURCE 200809L
#include <math.h>
#include <pthread.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "tactile.h"

enum { ROWS = 320, COLS = 427, IMAGE = ROWS * COLS * 3, FRAMES = 12, TICKS = 40 };

/* Both threads stamp on CLOCK_MONOTONIC, as the header asks. */
static uint64_t monotonic_ns(void) {
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return (uint64_t)t.tv_sec * 1000000000ull + (uint64_t)t.tv_nsec;
}

static void sleep_ms(long ms) {
    struct timespec t;
    t.tv_sec = 0, t.tv_nsec = ms * 1000000L;
    nanosleep(&t, NULL);
}

static int failures = 0;
#define CHECK(cond)                                                                   \
    do {                                                                              \
        if (!(cond)) {                                                                \
            fprintf(stderr, "%s:%d: CHECK failed: %s (last error: %s)\n", __FILE__,   \
                    __LINE__, #cond, tactile_last_error());                           \
            failures++;                                                               \
        }                                                                             \
    } while (0)
#define CHECK_OK(call) CHECK((call) == TACTILE_OK)

static unsigned char *image(const char *dir, const char *side, const char *which) {
    char path[1024];
    FILE *f;
    unsigned char *data = malloc(IMAGE);
    snprintf(path, sizeof path, "%s/pair01_%s_%s.rgb", dir, side, which);
    f = fopen(path, "rb");
    if (!f || !data || fread(data, 1, IMAGE, f) != IMAGE) {
        fprintf(stderr, "cannot read %s\n", path);
        exit(2);
    }
    fclose(f);
    return data;
}

struct feeder {
    tactile_controller *controller;
    const unsigned char *left, *right;
    pthread_mutex_t lock; /* guards valid and done (the test's own data) */
    int valid, done;
};

static void *feeder_main(void *arg) {
    struct feeder *f = arg;
    int i;
    for (i = 0; i < FRAMES; i++) {
        tactile_perception answer;
        uint64_t capture = monotonic_ns();
        int ok = tactile_controller_feed(f->controller, f->left, f->right, IMAGE, capture, &answer) == TACTILE_OK &&
                 answer.valid && isfinite(answer.velocity[0]);
        pthread_mutex_lock(&f->lock);
        f->valid += ok;
        pthread_mutex_unlock(&f->lock);
    }
    pthread_mutex_lock(&f->lock);
    f->done = 1;
    pthread_mutex_unlock(&f->lock);
    return NULL;
}

int main(int argc, char **argv) {
    char path[1024];
    tactile_policy *policy = NULL;
    tactile_controller_options opts;
    tactile_robot robot;
    tactile_shaping shaping;
    tactile_controller *c = NULL;
    tactile_robot_state state;
    tactile_command cmd;
    unsigned char *lb, *lc, *rb, *rc;
    pthread_t thread;
    struct feeder feeder;
    int ticks, done = 0, following = 0;
    if (argc != 2) {
        fprintf(stderr, "usage: %s FIXTURE_DIR\n", argv[0]);
        return 2;
    }
    lb = image(argv[1], "left", "base"), lc = image(argv[1], "left", "current");
    rb = image(argv[1], "right", "base"), rc = image(argv[1], "right", "current");
    snprintf(path, sizeof path, "%s/linear_hhd.onnx", argv[1]);
    CHECK_OK(tactile_policy_load(path, NULL, NULL, &policy));
    CHECK_OK(tactile_controller_options_default(&opts));
    CHECK_OK(tactile_robot_from_profile("lbr_med", &robot));
    /* A race detector slows perception a hundredfold: this test is about
     * the threads, not the staleness limit. */
    CHECK_OK(tactile_shaping_default(&shaping));
    shaping.stale_after_s = 60.0;
    opts.robot = &robot, opts.shaping = &shaping;
    CHECK_OK(tactile_controller_new(&opts, policy, &c));
    CHECK_OK(tactile_controller_tare(c, lb, rb, IMAGE));
    feeder.controller = c, feeder.left = lc, feeder.right = rc, feeder.valid = 0, feeder.done = 0;
    pthread_mutex_init(&feeder.lock, NULL);
    CHECK(pthread_create(&thread, NULL, feeder_main, &feeder) == 0);
    memset(&state, 0, sizeof state);
    state.position[0] = 0.55, state.position[2] = 0.40;
    /* Step (every millisecond) until every frame is in. */
    for (ticks = 0; ticks < TICKS || !done; ticks++) {
        CHECK_OK(tactile_controller_step(c, &state, monotonic_ns(), &cmd));
        CHECK(cmd.hold == TACTILE_HOLD_NONE || cmd.hold == TACTILE_HOLD_STALE);
        if (cmd.hold == TACTILE_HOLD_NONE && cmd.kind == TACTILE_COMMAND_DELTA_POSE) following++;
        memcpy(state.position, cmd.position, sizeof cmd.position); /* a perfect robot */
        sleep_ms(1);
        pthread_mutex_lock(&feeder.lock);
        done = feeder.done;
        pthread_mutex_unlock(&feeder.lock);
    }
    pthread_join(thread, NULL);
    CHECK(feeder.valid == FRAMES);
    CHECK(following > 0);
    tactile_controller_free(c);
    free(lb), free(lc), free(rb), free(rc);
    if (failures) {
        fprintf(stderr, "test_two_threads: %d checks failed\n", failures);
        return 1;
    }
    pthread_mutex_destroy(&feeder.lock);
    printf("test_two_threads: %d frames fed while %d ticks stepped (%d following)\n", FRAMES, ticks, following);
    return 0;
}
