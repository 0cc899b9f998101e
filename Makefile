# libtactile: the two commands of the quick start, and a few helpers.
#   make demo   the paper's task: the shipped policy on four simulated
#               students x three goals, Tables I and II, pictures in out/demo
#   make train  demonstrations -> dataset -> training -> models/ (committed)
#   make test   format, lint and every test (Rust, the core alone, C/ASan,
#               C++/CMake, Python, the wheel, the installed tool, ABI, docs, fuzz)
#   make qualify the acceptance experiments in full (make test runs them reduced)
#   make bench  tactile bench, criterion benches, and the side-by-side Python run
#   make docs   the user guide (docs/, mdBook) and the API docs, in out/docs/book
SHELL := bash
.SHELLFLAGS := -eu -o pipefail -c
.DEFAULT_GOAL := demo

CARGO ?= cargo
VENV_PY := .venv/bin/python
export ORT_DYLIB_PATH ?= $(CURDIR)/.deps/onnxruntime/lib/libonnxruntime.so

.PHONY: setup demo train train-check test lint qualify bench compare clean lib header check-abi test-c test-c-panics test-c-threads test-cpp test-python install test-install fuzz docs wheel test-wheel test-under-load study

FUZZ_SECONDS ?= 60
FUZZ_SANITIZER ?= none

# Only `make header` may rewrite include/tactile.h: a TACTILE_BLESS_HEADER
# in the caller's environment does not reach any other recipe.
unexport TACTILE_BLESS_HEADER

# The lab's shared folder beside the checkout: when it is there, the test
# comparing the bundled reference data with it must run (not just report).
SHARED_DIR := $(abspath $(CURDIR)/../shared)
SHARED_ENV := $(if $(wildcard $(SHARED_DIR)/reference),TACTILE_SHARED_DIR=$(SHARED_DIR))

PREFIX ?= /usr/local
PROFILE ?= release

# What the debug library and tool are built with. Alone (make lib, make
# install PROFILE=debug) the two packages. make test passes TEST_BUILD
# instead: cargo resolves a dependency's features over the packages a
# command selects, so `-p tactile-capi -p tactile-cli` builds serde,
# tactile and everything between them with other features than `cargo test
# --workspace` did (training's candle enables more of them), and rebuilt
# it all: 102 s for the library and 86 s for the header test on a clean
# clone (2026-12-18). The whole workspace's lib, bins and tests, as cargo
# test built them, are fresh and uplift target/debug/libtactile.a.
LIB_BUILD ?= -p tactile-capi -p tactile-cli
TEST_BUILD := --workspace --lib --bins --tests

# The fault-injection builds: the SDK's test (make test) and the C one's
# library (make test-c-panics) select the same packages and targets, so
# tactile and tactile-sim are built with the feature once. (Without
# `--test realtime` the library's build would not take the dev-dependencies'
# features, and would rebuild them.)
FAULTS := -p tactile-sim -p tactile-capi --features tactile-capi/fault-injection --test realtime

CC ?= cc
CXX ?= c++
CWARN := -Wall -Wextra -Werror -pedantic
SAN := -fsanitize=address,undefined -fno-omit-frame-pointer -fno-sanitize-recover=undefined

setup:
	@scripts/setup.sh

demo: setup
	$(CARGO) run --quiet -p tactile-cli -- demo --out out/demo

# Reproduces models/hhd-sfe-pt.onnx and models/linear-sf.onnx from nothing
# but the repository: 62 simulated demonstrations, the pre-training
# contacts, training and export (see the model cards for the time).
train: setup
	$(CARGO) run --quiet -p tactile-training --bin tactile-train -- all --models models --work out/train

# Trains again into out/train-check and compares the validation loss with
# the committed model's card (same seed: the same loss to 1e-4).
train-check: setup
	$(CARGO) run --quiet -p tactile-training --bin tactile-train -- all --models out/train-check --work out/train-check/work
	$(CARGO) run --quiet -p tactile-training --bin tactile-train -- check models/hhd-sfe-pt.onnx out/train-check/hhd-sfe-pt.onnx

lint: setup
	$(CARGO) fmt --all -- --check
	$(CARGO) clippy --workspace --all-targets --quiet -- -D warnings
	$(CARGO) clippy -p tactile --no-default-features --all-targets --quiet -- -D warnings
	$(CARGO) clippy -p tactile-firmware-bridge --no-default-features --lib --quiet -- -D warnings

# make test lints as it builds: every cargo command in it compiles the
# workspace's crates with clippy-driver and -D warnings
# (scripts/clippy-rustc.sh), so the build the tests run from is the lint
# that make lint's cargo clippy does in check mode, over the same targets
# (lib, bins, tests and examples; the benches built, not run), and the
# dependencies are compiled once. The core alone and the fault-injection
# builds are linted too.
test: export RUSTC_WORKSPACE_WRAPPER := $(CURDIR)/scripts/clippy-rustc.sh
test: setup
	$(CARGO) fmt --all -- --check
	scripts/clippy-rustc.sh --self-test
	$(CARGO) test --workspace --benches --no-run --quiet
	$(CARGO) clippy -p tactile-firmware-bridge --no-default-features --lib --quiet -- -D warnings
	env -u TACTILE_BLESS_HEADER $(SHARED_ENV) $(CARGO) test --workspace --quiet
	@echo "the core alone (tactile --no-default-features): pipeline, policy, controller;" \
		"skipped there, needing features: pipeline_reference, opencv_parity (record, opencv), gcode_link, gcode_wire, gcode_virtual_printer (gcode)"
	$(SHARED_ENV) $(CARGO) test -p tactile --no-default-features --benches --no-run --quiet
	$(SHARED_ENV) $(CARGO) test -p tactile --no-default-features --quiet
	@echo "a panic injected in each stage of the SDK (the fault-injection feature, never shipped):"
	$(CARGO) test $(FAULTS) --quiet a_panic_in_any_stage
	$(VENV_PY) bench/python_pipeline.py --check
	TACTILE_BIN=target/debug/tactile $(VENV_PY) -m pytest -q -rs tests/python
	$(MAKE) --no-print-directory study QUICK=1
	$(CARGO) run --quiet --example closed_loop
	$(MAKE) --no-print-directory test-cpp test-c-panics test-c-threads test-python test-wheel test-install check-abi docs \
		LIB_BUILD="$(TEST_BUILD)"
	$(MAKE) --no-print-directory fuzz FUZZ_SECONDS=20

# The full forms of the acceptance experiments that make test runs reduced
# (the tests read TACTILE_QUALIFY): all 20 random calibration draws, all
# four students with sensors turned 90° (about 3 minutes on two cores), and
# the qualification verdict on eight policies x four students x 27 trials
# of 8 s (about 860 trials), beside the same for the reference's defective
# copies: the first took 95 minutes on two cores (2026-12-25).
qualify: setup
	TACTILE_QUALIFY=1 $(CARGO) test -p tactile-sim --quiet --test calibration --test mounting_eval --test qualification -- --nocapture --include-ignored

# The paper's 12-variant study (study/run.py, docs/study/README.md): each
# training and each trial one Ray task, 1 CPU each, on a local Ray bound to
# loopback, or on the cluster RAY_ADDRESS names (the binaries at the same
# path on every node). The full form: the qualification in full first
# (make qualify: the verdict the study's variants are read beside), then
# 12 variants x 3 seeds, 4 students x 3 goals x 3 operators, release
# binaries, rendered into docs/study. QUICK=1
# (make test): 2 variants x 1 seed x 1 robot, a tiny budget, the debug
# binaries that make test's cargo test --workspace has built (run.py
# refuses if they are missing), rendered into out/study-quick/report and
# checked. About 80 s on two idle cores.
STUDY_OUT := $(if $(QUICK),out/study-quick,out/study)
STUDY_DOCS := $(if $(QUICK),out/study-quick/report,docs/study)
STUDY_BIN := target/$(if $(QUICK),debug,release)

study: setup
	$(if $(QUICK),,$(MAKE) --no-print-directory qualify)
	$(if $(QUICK),,$(CARGO) build --quiet --release -p tactile-cli -p tactile-training)
	$(VENV_PY) study/run.py $(if $(QUICK),--quick) --out $(STUDY_OUT) --bin-dir $(STUDY_BIN)
	$(VENV_PY) study/report.py $(STUDY_OUT)/results.json --docs $(STUDY_DOCS)
	$(if $(QUICK),,cp $(STUDY_OUT)/results.json $(STUDY_DOCS)/results.json)
	$(VENV_PY) study/report.py --check $(STUDY_OUT)/results.json --docs $(STUDY_DOCS) --tactile $(STUDY_BIN)/tactile
	$(VENV_PY) -m pytest -q study/tests

# The wall-clock tests three times each while two busy loops occupy both
# cores (CI's machine is a shared 2-core one). Long: not part of make test.
test-under-load: setup
	scripts/under-load.sh 3

# Coverage-guided fuzzing (cargo fuzz, libFuzzer) of each target in turn:
# the recording reader, the firmware bridge's codec and its handshake and
# session logic, and the industrial adapters' codecs (RSI, EGM, RTDE, J519). make test gives each
# 20 s; `make fuzz FUZZ_SECONDS=3600` for a real run (per target).
# No sanitizer by default (FUZZ_SANITIZER=address for one): the code under
# fuzzing is safe Rust, where a bug is a panic, a hang or a blown memory
# limit, which libFuzzer catches without ASan; ASan's allocator made the
# recording target run 5,484 inputs in 20 s against 1,072,762 without it,
# the bridge codec 3.0 M against 12.3 M, and its build took 183 s against
# 139 s (side by side, 2026-12-24). FUZZ_SANITIZER=address also watches
# the dependencies' unsafe code (not their C: cargo fuzz instruments Rust).
# The machine's stable toolchain is told to accept the unstable flags.
# Each target's longest input: a recording of a few chunks; a datagram
# (the longest message is 112 bytes; longer inputs only test the length
# check); a few dozen handshake and session steps; an RTDE stream of a few
# packages (ur_rtde's set-up is 1,127 bytes; a J519 status 416).
FUZZ_TARGETS := recording:65536 bridge_codec:256 bridge_handshake:4096 industrial_wire:2048

fuzz: setup
	for tl in $(FUZZ_TARGETS); do \
		t=$${tl%%:*}; len=$${tl##*:}; \
		mkdir -p fuzz/corpus/$$t; \
		echo "fuzz $$t:"; \
		(cd fuzz && env -u RUSTC_WORKSPACE_WRAPPER RUSTC_BOOTSTRAP=1 cargo fuzz run --sanitizer $(FUZZ_SANITIZER) $$t corpus/$$t seeds/$$t -- \
			-max_total_time=$(FUZZ_SECONDS) -max_len=$$len -rss_limit_mb=2048 \
			-print_final_stats=1 2>&1 \
			| grep -E "^(Done|stat::number_of_executed_units)|ERROR|panicked" ; test $${PIPESTATUS[0]} -eq 0) || exit 1; \
	done

# libtactile.so with only tactile_* exported (see scripts/link-libtactile.sh).
lib: setup
	$(CARGO) build --quiet $(LIB_BUILD)
	scripts/link-libtactile.sh debug out/lib

# Regenerate include/tactile.h from capi/ (commit the result); the test
# says when it rewrote it. The only recipe that sets TACTILE_BLESS_HEADER.
header:
	TACTILE_BLESS_HEADER=1 $(CARGO) test --quiet --workspace --test header -- --nocapture

# The C API from C99 under AddressSanitizer and UBSan, and the header on
# its own as C99, C11, C++11 and C++17 with warnings as errors.
test-c: lib
	$(VENV_PY) tests/c/make_fixtures.py target/debug/tactile out/c-fixtures
	$(CC) -std=c99 $(CWARN) $(SAN) -g -Iinclude tests/c/test_capi.c -o out/test_capi \
		-Lout/lib -ltactile -Wl,-rpath,$(CURDIR)/out/lib -lpthread -lm
	ASAN_OPTIONS=detect_leaks=1 LSAN_OPTIONS=suppressions=$(CURDIR)/tests/c/lsan.supp:print_suppressions=0 \
		UBSAN_OPTIONS=print_stacktrace=1 out/test_capi out/c-fixtures models
	$(CC) -std=c99 $(CWARN) $(SAN) -g -Iinclude tests/c/test_adapter.c -o out/test_adapter \
		-Lout/lib -ltactile -Wl,-rpath,$(CURDIR)/out/lib -lpthread -lm
	ASAN_OPTIONS=detect_leaks=1 LSAN_OPTIONS=suppressions=$(CURDIR)/tests/c/lsan.supp:print_suppressions=0 \
		UBSAN_OPTIONS=print_stacktrace=1 out/test_adapter target/debug/tactile
	for std in c99 c11; do $(CC) -std=$$std $(CWARN) -Iinclude -c tests/c/header_only.c -o /dev/null || exit 1; done
	for std in c++11 c++17; do $(CXX) -std=$$std $(CWARN) -Iinclude -c tests/c/header_only.cpp -o /dev/null || exit 1; done
	$(CC) -std=c99 $(CWARN) -Iinclude examples/c/pipeline_step.c -o out/pipeline_step \
		-Lout/lib -ltactile -Wl,-rpath,$(CURDIR)/out/lib
	out/pipeline_step out/c-fixtures

# A panic injected in each stage of the control path, through the C ABI
# (tests/c/test_panics.c), against a library built with the fault-injection
# feature and linked apart in out/lib-faults (never installed or shipped).
# The shipped build's archive is put back at once.
test-c-panics: test-c
	$(CARGO) build --quiet $(FAULTS) --lib
	mkdir -p out/lib-faults && cp target/debug/libtactile.a out/lib-faults/libtactile-faults.a
	$(CARGO) build --quiet $(LIB_BUILD)
	scripts/link-libtactile.sh debug out/lib-faults out/lib-faults/libtactile-faults.a
	$(CC) -std=c99 $(CWARN) $(SAN) -g -Iinclude tests/c/test_panics.c -o out/test_panics \
		-Lout/lib-faults -ltactile -Wl,-rpath,$(CURDIR)/out/lib-faults -lpthread
	ASAN_OPTIONS=detect_leaks=1 LSAN_OPTIONS=suppressions=$(CURDIR)/tests/c/lsan.supp:print_suppressions=0 \
		UBSAN_OPTIONS=print_stacktrace=1 out/test_panics out/c-fixtures 2>out/test_panics.stderr \
		|| { tail -40 out/test_panics.stderr; exit 1; }
	@grep -c "injected panic" out/test_panics.stderr | sed 's/^/test_panics: panics reported on stderr: /'

# The header's two-thread model (feed on one thread, step on another, the
# pipeline's worker on) under valgrind's Helgrind: no data race. libtactile's
# threads meet only in sdk::sync's annotated mutexes; tests/c/valgrind.supp
# says what else is suppressed (ONNX Runtime's and glibc's internals) and
# why. (DRD also reads std's futex lock words as races: see safety.md.)
test-c-threads: test-c
	$(CC) -std=c99 $(CWARN) -g -Iinclude tests/c/test_two_threads.c -o out/test_two_threads \
		-Lout/lib -ltactile -Wl,-rpath,$(CURDIR)/out/lib -lpthread -lm
	valgrind --tool=helgrind --error-exitcode=9 --suppressions=tests/c/valgrind.supp -q \
		out/test_two_threads out/c-fixtures

# The Python package over ctypes, against the freshly linked library.
test-python: test-c
	TACTILE_LIBRARY=$(CURDIR)/out/lib/libtactile.so $(VENV_PY) -m pytest -q -rs bindings/python/tests

# The Python package as a platform wheel carrying libtactile.so (from make
# lib) and the shipped models: dist/tactile-VERSION-py3-none-PLATFORM.whl.
# It depends on numpy and onnxruntime, whose ONNX Runtime library it uses.
wheel: lib
	bindings/python/wheel/build.sh out/lib dist

# The wheel installed in a fresh venv (out/wheel-venv), the Python example
# run outside the checkout with no TACTILE_LIBRARY or ORT_DYLIB_PATH, and
# its numbers checked (bindings/python/wheel/check_example.py).
test-wheel: wheel
	bindings/python/wheel/test.sh dist

# Install the library, headers, CMake package, tactile.pc, the `tactile`
# tool, the shipped models and the robot description files under PREFIX.
install:
	$(CARGO) build --quiet $(if $(filter release,$(PROFILE)),--release -p tactile-capi -p tactile-cli,$(LIB_BUILD))
	scripts/install.sh $(PREFIX) $(PROFILE)

# The installed `tactile`, copied away from the source tree, finds the
# models of its own prefix and runs the shipped policy.
test-install: setup
	ORT_DYLIB_PATH=$(ORT_DYLIB_PATH) MAKE=$(MAKE) tests/install/installed_cli.sh

# The C++ wrapper through the installed CMake package (and pkg-config).
test-cpp: test-c
	$(MAKE) --no-print-directory install PREFIX=$(CURDIR)/out/prefix PROFILE=debug
	cmake -S tests/cpp -B out/cpp-build -DCMAKE_PREFIX_PATH=$(CURDIR)/out/prefix -DCMAKE_BUILD_TYPE=Debug >/dev/null
	cmake --build out/cpp-build -j2 >/dev/null
	LD_LIBRARY_PATH=$(CURDIR)/out/prefix/lib out/cpp-build/test_cpp out/c-fixtures
	LD_LIBRARY_PATH=$(CURDIR)/out/prefix/lib out/cpp-build/pipeline_step_cpp out/c-fixtures
	PKG_CONFIG_PATH=$(CURDIR)/out/prefix/lib/pkgconfig $(CC) -std=c99 $(CWARN) examples/c/pipeline_step.c \
		-o out/pipeline_step_pc $$(PKG_CONFIG_PATH=$(CURDIR)/out/prefix/lib/pkgconfig pkg-config --cflags --libs tactile)
	LD_LIBRARY_PATH=$(CURDIR)/out/prefix/lib out/pipeline_step_pc out/c-fixtures >/dev/null
	test -f "$$(PKG_CONFIG_PATH=$(CURDIR)/out/prefix/lib/pkgconfig pkg-config --variable=modelsdir tactile)/hhd-sfe-pt.onnx"

# The committed header and ABI baseline match what the sources build.
check-abi: lib
	env -u TACTILE_BLESS_HEADER $(CARGO) test --quiet --workspace --test header
	scripts/check-abi.sh out/lib/libtactile.so include/tactile.h
	scripts/check-abi.sh --self-test out/lib/libtactile.so include/tactile.h

bench: setup
	$(CARGO) build --release --quiet -p tactile-cli
	target/release/tactile bench
	$(VENV_PY) bench/compare.py --tactile target/release/tactile
	$(CARGO) bench -p tactile-sim --bench perception
	$(CARGO) bench -p tactile-sim --bench industrial_cycle

compare: setup
	$(CARGO) build --release --quiet -p tactile-cli
	$(VENV_PY) bench/compare.py --tactile target/release/tactile

# The user guide (docs/, mdBook) in out/docs/book, with the API docs copied
# into out/docs/book/api, where the guide's links (api/...) point.
# cargo doc covers the workspace's libraries except tactile-capi, whose
# library is also called `tactile` (rustdoc refuses two crates of one name;
# include/tactile.h documents the C API), and not the binaries (the CLI's
# `tactile` would overwrite the SDK's pages). The guide's example programs
# (docs/examples/) are compiled, not run. Fails on any warning: mdbook's,
# the compilers', rustdoc's (-D warnings) and a broken link
# (docs/check_links.py).
MDBOOK ?= $(or $(shell command -v mdbook),$(or $(CARGO_HOME),$(HOME)/.cargo)/bin/mdbook)

docs: setup
	mkdir -p out/docs
	$(MDBOOK) build docs 2>out/docs/mdbook.log || { cat out/docs/mdbook.log >&2; exit 1; }
	if grep -v ' INFO ' out/docs/mdbook.log >&2; then echo "make docs: mdbook warned" >&2; exit 1; fi
	$(CC) -std=c11 $(CWARN) -Iinclude -fsyntax-only docs/examples/step_loop.c
	$(CXX) -std=c++17 $(CWARN) -Iinclude -Ibindings/cpp -fsyntax-only docs/examples/step_loop.cpp
	$(VENV_PY) -m py_compile docs/examples/step_loop.py
	RUSTDOCFLAGS="-D warnings" $(CARGO) doc --quiet --workspace --no-deps --lib --exclude tactile-capi
	rm -rf out/docs/book/api
	cp -a target/doc out/docs/book/api
	$(VENV_PY) docs/check_links.py out/docs/book
	@echo "make docs: out/docs/book/index.html"

clean:
	$(CARGO) clean
	rm -rf out
