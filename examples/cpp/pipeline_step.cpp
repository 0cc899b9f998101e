// libtactile from C++: the pipeline on a bundled sample pair, then the
// controller in step form for a few ticks of a host-owned loop.
// Usage: pipeline_step_cpp FIXTURE_DIR (raw RGB made from the bundled PNGs
// by `make test-c`) [MODEL.onnx]
#include <tactile.hpp>

#include <cstdio>
#include <fstream>
#include <iterator>
#include <string>
#include <vector>

static std::vector<uint8_t> load(const std::string &path) {
    std::ifstream in(path, std::ios::binary);
    return std::vector<uint8_t>((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
}

int main(int argc, char **argv) try {
    if (argc < 2) {
        std::fprintf(stderr, "usage: %s FIXTURE_DIR [MODEL.onnx]\n", argv[0]);
        return 2;
    }
    const std::string dir = argv[1];
    const std::string model = argc > 2 ? argv[2] : dir + "/linear_hhd.onnx";
    auto lb = load(dir + "/pair00_left_base.rgb"), lc = load(dir + "/pair00_left_current.rgb");
    auto rb = load(dir + "/pair00_right_base.rgb"), rc = load(dir + "/pair00_right_current.rgb");

    tactile::Pipeline pipeline;
    pipeline.set_base(tactile::Side::Left, lb);
    pipeline.set_base(tactile::Side::Right, rb);
    auto hhd = pipeline.process(lc, rc);
    std::printf("libtactile %s: HHD tensor of %zu floats, left sol_u[0] = %.4f\n", tactile::version().c_str(),
                hhd.size(), hhd[0]);

    auto options = tactile::controller_defaults();
    const auto robot = tactile::robot_profile("panda");
    options.robot = &robot;  // read by the constructor only
    tactile::Controller controller(options, tactile::Policy::load(model));
    controller.tare(lb, rb);
    uint64_t now = 1000000000ull;
    auto answer = controller.feed(lc, rc, now);
    std::printf("policy: v_tool = (%+.4f, %+.4f, %+.4f) m/s\n", answer.velocity[0], answer.velocity[1],
                answer.velocity[2]);
    tactile_robot_state state{};
    state.position[0] = 0.45, state.position[2] = 0.35;
    for (int tick = 0; tick < 5; ++tick, now += 10000000ull) {
        auto cmd = controller.step(state, now);
        std::printf("tick %d: kind %u, delta (%+.6f, %+.6f, %+.6f) m\n", tick, cmd.kind, cmd.value[0], cmd.value[1],
                    cmd.value[2]);
        for (int i = 0; i < 3; ++i) state.position[i] = cmd.position[i];  // a perfect robot
    }
    return 0;
} catch (const tactile::Error &e) {
    std::fprintf(stderr, "error (%s): %s\n", e.name(), e.what());
    return 1;
}
