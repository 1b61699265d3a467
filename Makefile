# lidarnn: every command a developer or CI needs. `make demo` and `make test` start from a fresh
# Debian 12 machine: system packages with apt, Python packages into .venv.
SHELL := /bin/bash
SUDO := $(shell [ "$$(id -u)" -eq 0 ] || echo sudo)
PY := .venv/bin/python
JOBS ?= $(shell nproc)
APT_PACKAGES := build-essential cmake ninja-build pkg-config git libpcap-dev libeigen3-dev \
	libnanoflann-dev libyaml-cpp-dev libgtest-dev python3 python3-venv python3-dev tcpdump \
	verilator iverilog yosys
BENCH_APT := libusb-1.0-0 libgl1 libgomp1  # what the Open3D wheel loads

.PHONY: deps venv demo test test-cpp test-python test-hw synth bench sanitize clean

deps:  ## system packages (Debian 12)
	@if ! dpkg -s $(APT_PACKAGES) >/dev/null 2>&1; then \
	  $(SUDO) apt-get update -qq && \
	  DEBIAN_FRONTEND=noninteractive $(SUDO) apt-get install -y -qq $(APT_PACKAGES); fi

.venv/bin/python:
	python3 -m venv .venv
	$(PY) -m pip install -q --upgrade pip

venv: deps .venv/bin/python  ## builds the C++ core and installs the package into .venv
	$(PY) -m pip install -q ".[test]"

demo: venv  ## simulate an RS-16 drive, decode it, write frames
	mkdir -p demo
	.venv/bin/lidarnn simulate -o demo/demo.pcap --frames 10 --speed 5 --yaw-rate 10 --tum demo/ground_truth.tum
	.venv/bin/lidarnn info demo/demo.pcap
	.venv/bin/lidarnn decode demo/demo.pcap -o demo/frames --format pcd
	@echo "demo: capture demo/demo.pcap, ground truth demo/ground_truth.tum, frames in demo/frames/"

build/cpp/build.ninja: | deps
	cmake -S . -B build/cpp -G Ninja -DCMAKE_BUILD_TYPE=Release -DLIDARNN_BUILD_TESTS=ON

test-cpp: deps build/cpp/build.ninja
	cmake --build build/cpp -j $(JOBS)
	ctest --test-dir build/cpp --output-on-failure -j $(JOBS)

test-python: venv
	$(PY) -m pytest -q tests/python --ignore=tests/python/test_hw.py

test-hw: venv  ## the hardware twin: RTL vs the C++ model, lint, gate level (about 5 min)
	$(PY) -m pytest -q tests/python/test_hw.py

test: test-cpp test-python test-hw  ## the whole suite (what .ci/run runs)

synth: venv  ## yosys synth_xilinx of the full 20 x 10 design vs the XC7K325T; fails if it does not fit
	.venv/bin/lidarnn hw report --run

bench: venv  ## every benchmark of BENCHMARK.md, results in bench/results/
	@dpkg -s $(BENCH_APT) >/dev/null 2>&1 || DEBIAN_FRONTEND=noninteractive $(SUDO) apt-get install -y -qq $(BENCH_APT)
	$(PY) -m pip install -q ".[bench]"
	OPENBLAS_NUM_THREADS=1 $(PY) bench/frontend.py -o bench/results/frontend.json
	OPENBLAS_NUM_THREADS=1 .venv/bin/lidarnn bench nn --json > bench/results/nn.json

sanitize: deps  ## the C++ tests under AddressSanitizer + UndefinedBehaviorSanitizer
	cmake -S . -B build/asan -G Ninja -DCMAKE_BUILD_TYPE=RelWithDebInfo -DLIDARNN_BUILD_BENCH=OFF \
	  -DLIDARNN_SANITIZE=address,undefined
	cmake --build build/asan -j $(JOBS)
	UBSAN_OPTIONS=halt_on_error=1:print_stacktrace=1 ASAN_OPTIONS=detect_leaks=1 \
	  ctest --test-dir build/asan --output-on-failure -j $(JOBS)

clean:
	rm -rf build demo .venv
