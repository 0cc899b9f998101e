# libtactile: the two commands of the quick start, and a few helpers.
#   make demo   run the pipeline on the bundled sample pair, write out/demo.png
#   make test   format, lint and every test (Rust, C/C++ later, Python)
#   make bench  tactile bench, criterion benches, and the side-by-side Python run
SHELL := bash
.SHELLFLAGS := -eu -o pipefail -c
.DEFAULT_GOAL := demo

CARGO ?= cargo
VENV_PY := .venv/bin/python
export ORT_DYLIB_PATH ?= $(CURDIR)/.deps/onnxruntime/lib/libonnxruntime.so

.PHONY: setup demo test lint bench compare clean

setup:
	@scripts/setup.sh

demo: setup
	$(CARGO) run --quiet -p tactile-cli -- demo --out out/demo.png

lint: setup
	$(CARGO) fmt --all -- --check
	$(CARGO) clippy --workspace --all-targets --quiet -- -D warnings

test: lint
	$(CARGO) test --workspace --quiet
	$(VENV_PY) bench/python_pipeline.py --check

bench: setup
	$(CARGO) build --release --quiet -p tactile-cli
	target/release/tactile bench
	$(VENV_PY) bench/compare.py --tactile target/release/tactile
	$(CARGO) bench -p tactile --bench perception

compare: setup
	$(CARGO) build --release --quiet -p tactile-cli
	$(VENV_PY) bench/compare.py --tactile target/release/tactile

clean:
	$(CARGO) clean
	rm -rf out
