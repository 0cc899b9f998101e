// The C++ wrapper: same tensors as Rust, exceptions with status and
// message, RAII, the controller in step form, two threads.
// Usage: test_cpp FIXTURE_DIR
#include <tactile.hpp>

#include <cmath>
#include <cstdio>
#include <cstring>
#include <fstream>
#include <iterator>
#include <string>
#include <thread>
#include <vector>

namespace {

int failures = 0;
std::string fixtures;

#define CHECK(cond)                                                                            \
    do {                                                                                       \
        if (!(cond)) {                                                                         \
            std::fprintf(stderr, "%s:%d: CHECK failed: %s\n", __FILE__, __LINE__, #cond);      \
            ++failures;                                                                        \
        }                                                                                      \
    } while (0)

template <class T> std::vector<T> read(const std::string &name) {
    std::ifstream in(fixtures + "/" + name, std::ios::binary);
    if (!in) {
        std::fprintf(stderr, "cannot open %s\n", name.c_str());
        std::exit(2);
    }
    std::vector<char> bytes((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
    std::vector<T> out(bytes.size() / sizeof(T));
    std::memcpy(out.data(), bytes.data(), out.size() * sizeof(T));
    return out;
}

std::vector<uint8_t> image(const std::string &pair, const char *side, const char *which) {
    return read<uint8_t>(pair + "_" + side + "_" + which + ".rgb");
}

template <class F> tactile_status status_of(F &&f) {
    try {
        f();
    } catch (const tactile::Error &e) {
        CHECK(std::strlen(e.what()) > 0);
        return e.status();
    }
    return TACTILE_OK;
}

void test_pipeline() {
    tactile::Pipeline pipeline;
    CHECK(pipeline.tensor_shape() == (std::array<uint32_t, 3>{8, 13, 18}));
    for (const char *pair : {"pair00", "pair01", "pair02"}) {
        auto lb = image(pair, "left", "base"), lc = image(pair, "left", "current");
        auto rb = image(pair, "right", "base"), rc = image(pair, "right", "current");
        pipeline.set_base(tactile::Side::Left, lb);
        pipeline.set_base(tactile::Side::Right, rb);
        auto hhd = pipeline.process(lc, rc);
        CHECK(hhd == read<float>(std::string(pair) + "_rust_hhd.f32"));
        CHECK(pipeline.shear_field() == read<float>(std::string(pair) + "_rust_sf.f32"));
    }
}

void test_errors() {
    tactile::Pipeline pipeline;
    std::vector<uint8_t> small(10);
    CHECK(status_of([&] { pipeline.set_base(tactile::Side::Left, small); }) == TACTILE_ERR_SHAPE);
    std::vector<uint8_t> img(320 * 427 * 3);
    CHECK(status_of([&] { pipeline.process(img, img); }) == TACTILE_ERR_NOT_TARED);
    try {
        tactile::Policy::load("/nonexistent.onnx");
        CHECK(false);
    } catch (const tactile::Error &e) {
        CHECK(e.status() == TACTILE_ERR_IO);
        CHECK(std::string(e.name()) == "TACTILE_ERR_IO");
        CHECK(std::string(e.what()).find("/nonexistent.onnx") != std::string::npos);
    }
    auto options = tactile::pipeline_defaults();
    options.mode = 99;
    CHECK(status_of([&] { tactile::Pipeline bad(options); }) == TACTILE_ERR_INVALID_ARGUMENT);
}

void test_policy_and_controller() {
    auto policy = tactile::Policy::load(fixtures + "/linear_hhd.onnx");
    CHECK(policy.metadata("tactile.representation") == "hhd");
    auto velocity = policy.infer(read<float>("pair00_rust_hhd.f32"));
    auto want = read<float>("rust_velocity.f32");
    for (int i = 0; i < 3; ++i) CHECK(std::fabs(velocity[i] - want[i]) < 1e-6f);

    auto options = tactile::controller_defaults();
    const auto robot = tactile::robot_profile("gantry3d");
    auto shaping = tactile::shaping_defaults();
    CHECK(shaping.struct_size == sizeof shaping && shaping.max_step_interval_s == 0.2);
    shaping.max_tracking_error_m = 0.08;
    options.robot = &robot;
    options.shaping = &shaping;
    tactile::Controller controller(options, std::move(policy));
    CHECK(policy.get() == nullptr);  // moved into the controller
    auto lb = image("pair01", "left", "base"), lc = image("pair01", "left", "current");
    auto rb = image("pair01", "right", "base"), rc = image("pair01", "right", "current");
    controller.tare(lb, rb);
    uint64_t now = 5000000000ull;
    tactile_robot_state state{};
    state.position[0] = 0.11, state.position[1] = 0.11, state.position[2] = 0.1;
    // Feeding on another thread while stepping here.
    std::thread feeder([&] {
        for (int i = 0; i < 3; ++i) CHECK(controller.feed(lc, rc, now).valid);
    });
    feeder.join();
    bool moved = false;
    for (int i = 0; i < 3; ++i) {
        auto cmd = controller.step(state, now + static_cast<uint64_t>(i) * 50000000ull / 2);
        moved = moved || (cmd.kind == TACTILE_COMMAND_DELTA_POSE && cmd.hold == TACTILE_HOLD_NONE);
    }
    CHECK(moved);
    // The C call takes one length for both images: the wrapper refuses a
    // right image of another size (it would be read past its end).
    std::vector<uint8_t> short_right(rc.begin(), rc.begin() + 100);
    CHECK(status_of([&] { controller.feed(lc, short_right, now); }) == TACTILE_ERR_SHAPE);
    CHECK(status_of([&] { controller.tare(lb, short_right); }) == TACTILE_ERR_SHAPE);
    controller.stop();
    auto stop = controller.step(state, now + 100000000ull);
    CHECK(stop.kind == TACTILE_COMMAND_STOP && stop.hold == TACTILE_HOLD_STOPPED);
    auto log = controller.flight_log();
    // Three steps, the stop (recorded when asked for), the held step.
    CHECK(log.size() == 5 && log[3].sent == TACTILE_COMMAND_STOP && log.back().hold == TACTILE_HOLD_STOPPED);
    CHECK(log.front().now_ns == now && log.front().answer_seq == 3);
    CHECK(controller.flight_log(TACTILE_FLIGHT_LOG_LAST_FAULT).empty());  // a requested stop is no fault
}

void test_synthetic_threads() {
    std::vector<float> a, b;
    std::thread ta([&] {
        tactile::Synthetic s(tactile::Side::Left, 3);
        s.set_load(1.0, 0.0, 2.0, 0.0);
        auto img = s.read();
        a.assign(img.begin(), img.begin() + 100);
    });
    std::thread tb([&] {
        tactile::Synthetic s(tactile::Side::Left, 3);
        s.set_load(1.0, 0.0, 2.0, 0.0);
        auto img = s.read();
        b.assign(img.begin(), img.begin() + 100);
    });
    ta.join();
    tb.join();
    CHECK(!a.empty() && a == b);  // deterministic by seed, thread or not
}

}  // namespace

/// The shipped policy, where the installed package says the models are.
void test_installed_model() {
    const std::string path = std::string(TACTILE_TEST_MODELS_DIR) + "/hhd-sfe-pt.onnx";
    // It was trained on the fast preprocessing: the default pipeline is the
    // model's own, and an explicitly compat one refuses it.
    auto compat = tactile::pipeline_defaults();
    compat.mode = TACTILE_MODE_COMPAT;
    CHECK(status_of([&] { tactile::Policy::load(path, compat); }) == TACTILE_ERR_MODEL);
    auto policy = tactile::Policy::load(path);
    CHECK(policy.metadata("tactile.representation") == "hhd");
    CHECK(policy.metadata("tactile.preprocessing") == "fast");
    auto shape = policy.input_shape();
    CHECK(shape[0] == 8);
    // Nobody pushing, no field: training removed the rest bias, so the
    // answer is zero to float rounding.
    const size_t len = static_cast<size_t>(shape[0]) * shape[1] * shape[2];
    std::vector<float> rest(len, 0.0f);
    auto v = policy.infer(rest);
    for (int i = 0; i < 3; ++i) CHECK(std::fabs(v[i]) < 1e-4f);
}

int main(int argc, char **argv) {
    if (argc != 2) return 2;
    fixtures = argv[1];
    CHECK(tactile::version() == "0.1.0");
    test_pipeline();
    test_errors();
    test_policy_and_controller();
    test_synthetic_threads();
    test_installed_model();
    if (failures) {
        std::fprintf(stderr, "test_cpp: %d checks failed\n", failures);
        return 1;
    }
    std::printf("test_cpp: all checks passed\n");
    return 0;
}
