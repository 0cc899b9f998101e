// The step-form controller from C++17 (tactile.hpp), with a perception
// thread and a command loop, as the user guide shows it. The cameras and
// the robot are stand-ins (synthetic GelSlims, a robot that goes exactly
// where it is told); replace them with yours.
//
// Usage: step_loop_cpp MODEL.onnx [SECONDS]
// Build: c++ -std=c++17 step_loop.cpp -o step_loop_cpp $(pkg-config --cflags --libs tactile) -lpthread
#include <tactile.hpp>

#include <array>
#include <atomic>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <thread>

int main(int argc, char **argv) try {
    if (argc < 2) {
        std::fprintf(stderr, "usage: %s MODEL.onnx [SECONDS]\n", argv[0]);
        return 2;
    }
    const double seconds = argc > 2 ? std::atof(argv[2]) : 1.0;
    // std::chrono::steady_clock is CLOCK_MONOTONIC on Linux (libstdc++ and libc++).
    auto now_ns = [] {
        return static_cast<uint64_t>(std::chrono::duration_cast<std::chrono::nanoseconds>(
                                         std::chrono::steady_clock::now().time_since_epoch())
                                         .count());
    };
    tactile::Synthetic left_gel(tactile::Side::Left, 1), right_gel(tactile::Side::Right, 2);

    // ANCHOR: setup
    // The defaults' pipeline mode and representation are FROM_MODEL: the
    // policy loads with the pipeline its model declares, and the controller
    // runs the policy's.
    auto options = tactile::controller_defaults();
    auto robot = tactile::robot_profile("panda");  // then change your robot's fields
    options.robot = &robot;                         // read by the constructor only
    tactile::Controller controller(options, tactile::Policy::load(argv[1]));
    // ANCHOR_END: setup

    controller.tare(left_gel.read(), right_gel.read());
    left_gel.set_load(3.0, 0.0, 20.0, 0.0);
    right_gel.set_load(3.0, 0.0, 20.0, 0.0);

    // ANCHOR: threads
    std::atomic<bool> cameras_on{true};
    std::thread perception([&] {
        try {
            auto next = std::chrono::steady_clock::now();
            while (cameras_on) {
                next += std::chrono::microseconds(33333);  // 30 Hz
                std::this_thread::sleep_until(next);
                uint64_t capture_ns = now_ns();
                auto answer = controller.feed(left_gel.read(), right_gel.read(), capture_ns);
                if (!answer.valid) std::fprintf(stderr, "no answer: %s\n", tactile_status_name(answer.status));
            }
        } catch (const tactile::Error &e) {  // the command side sees the answers go stale
            std::fprintf(stderr, "perception: %s: %s\n", e.name(), e.what());
        }
    });
    struct Join {  // stop and join the perception thread however the loop ends
        std::atomic<bool> &on;
        std::thread &thread;
        ~Join() { on = false, thread.join(); }
    } join{cameras_on, perception};

    std::array<double, 3> position{0.45, 0.0, 0.35};  // the stand-in robot
    const auto period = std::chrono::nanoseconds(static_cast<int64_t>(1e9 / robot.rate_hz));
    const auto start = std::chrono::steady_clock::now();
    for (int64_t tick = 1;; ++tick) {
        std::this_thread::sleep_until(start + tick * period);
        tactile_robot_state state{};
        for (int i = 0; i < 3; ++i) state.position[i] = position[i];
        state.time_ns = now_ns();
        tactile_command cmd = controller.step(state, state.time_ns);  // throws tactile::Error
        if (cmd.kind == TACTILE_COMMAND_DELTA_POSE)
            for (int i = 0; i < 3; ++i) position[i] += cmd.value[i];
        if (tick % 25 == 0 || cmd.kind == TACTILE_COMMAND_STOP)
            std::printf("tick %lld: kind %u hold %u, v (%+.4f, %+.4f, %+.4f) m/s\n", static_cast<long long>(tick),
                        cmd.kind, cmd.hold, cmd.velocity[0], cmd.velocity[1], cmd.velocity[2]);
        if (tick * period >= std::chrono::duration<double>(seconds)) cameras_on = false;
        // (The very first tick, before any answer, is a STOP too.)
        if (!cameras_on && cmd.kind == TACTILE_COMMAND_STOP) break;
    }
    // ANCHOR_END: threads
    return 0;
} catch (const tactile::Error &e) {
    std::fprintf(stderr, "%s: %s\n", e.name(), e.what());
    return 1;
}
