# lidarnn: every command a developer or CI needs. `make demo` and `make test` start from a fresh
# Debian 12 machine: system packages with apt, Python packages into .venv.
SHELL := /bin/bash
SUDO := $(shell [ "$$(id -u)" -eq 0 ] || echo sudo)
PY := .venv/bin/python
JOBS ?= $(shell nproc)
APT_PACKAGES := build-essential cmake ninja-build pkg-config git libpcap-dev libeigen3-dev \
	libnanoflann-dev libyaml-cpp-dev nlohmann-json3-dev libgtest-dev clang-format python3 python3-venv python3-dev tcpdump \
	verilator iverilog yosys
BENCH_APT := libusb-1.0-0 libgl1 libgomp1  # what the Open3D wheel loads

.PHONY: deps venv dev-module ouster-oracle lint demo test test-cpp test-python test-min-deps test-hw synth bench bench-odometry bench-sequences bench-batch sanitize sanitize-python tsan fuzz fuzz-coverage flood clean

deps:  ## system packages (Debian 12)
	@if ! dpkg -s $(APT_PACKAGES) >/dev/null 2>&1; then \
	  $(SUDO) apt-get update -qq && \
	  DEBIAN_FRONTEND=noninteractive $(SUDO) apt-get install -y -qq $(APT_PACKAGES); fi

.venv/bin/python:
	python3 -m venv .venv
	$(PY) -m pip install -q --upgrade pip

venv: deps .venv/bin/python  ## builds the C++ core and installs the package into .venv
	$(PY) -m pip install -q ".[test]"

demo: venv  ## simulate an RS-16 drive, run the odometry on it, write trajectory, plot, timing
	mkdir -p demo
	.venv/bin/lidarnn simulate -o demo/demo.pcap --frames 30 --speed-mps 10 --yaw-rate-dps 20 --tum demo/ground_truth.tum
	.venv/bin/lidarnn info demo/demo.pcap
	.venv/bin/lidarnn odometry demo/demo.pcap -o demo/trajectory.tum --ground-truth demo/ground_truth.tum --plot demo/odometry.png
	@echo "demo: capture demo/demo.pcap, trajectory demo/trajectory.tum, plot demo/odometry.png"

build/cpp/build.ninja: | deps
	cmake -S . -B build/cpp -G Ninja -DCMAKE_BUILD_TYPE=Release -DLIDARNN_BUILD_TESTS=ON $(LAUNCHER)

test-cpp: deps build/cpp/build.ninja
	cmake --build build/cpp -j $(JOBS)
	ctest --test-dir build/cpp --output-on-failure -j $(JOBS)

test-python: venv ouster-oracle
	$(PY) -m pytest -q tests/python --ignore=tests/python/test_hw.py

# ouster-sdk, the oracle of the Ouster decoder, in a venv of its own: it pins rosbags and
# nanobind versions that lidarnn's cannot share. Its decoding of the shared captures is cached in
# build/ouster-oracle (tests/python/ouster_oracle.py; nothing when the data is absent).
OUSTER_VENV := build/venv-ouster
OUSTER_SDK := ouster-sdk==1.0.1
$(OUSTER_VENV)/installed:  # a stamp: a venv whose install failed is made again
	python3 -m venv $(OUSTER_VENV)
	$(OUSTER_VENV)/bin/python -m pip install -q --upgrade pip
	$(OUSTER_VENV)/bin/python -m pip install -q "$(OUSTER_SDK)"
	echo "$(OUSTER_SDK)" > $@
ouster-oracle: $(OUSTER_VENV)/installed  ## ouster-sdk's decoding of the shared Ouster captures, for tests/python/test_ouster.py
	$(OUSTER_VENV)/bin/python tests/python/ouster_oracle.py build/ouster-oracle

# pyproject.toml's dependency floors pinned (>= read as ==) in a venv of their own; the package
# installs under them as constraints, so a floor that does not satisfy another fails here too
MIN_VENV := build/venv-min
test-min-deps: deps  ## the bag and bad-input tests on the oldest dependency versions declared
	python3 -m venv $(MIN_VENV)
	$(MIN_VENV)/bin/python -m pip install -q --upgrade pip
	$(MIN_VENV)/bin/python -c "import tomllib; d = tomllib.load(open('pyproject.toml', 'rb')); \
	  print('\n'.join(x.replace('>=', '==') for x in d['project']['dependencies']))" > $(MIN_VENV)/floors.txt
	$(MIN_VENV)/bin/python -m pip install -q -c $(MIN_VENV)/floors.txt ".[test]"
	LIDARNN_MIN_DEPS=1 $(MIN_VENV)/bin/python -m pytest -q tests/python/test_bad_units.py \
	  tests/python/test_bad_input.py tests/python/test_sources.py tests/python/test_pointcloud2.py \
	  tests/python/test_sequence.py -k "not live_udp"

test-hw: venv  ## the hardware twin: RTL vs the C++ model, lint, gate level (about 5 min)
	$(PY) -m pytest -q tests/python/test_hw.py

# Style and size, checked before anything is built: C++ by .clang-format (Debian 12's clang-format
# 14), Python by ruff (pinned in the lint extra: formatters change between versions), and lizard:
# no library function over 120 lines of code or cyclomatic complexity 40.
lint: deps .venv/bin/python  ## clang-format, ruff, lizard: the code as formatted, no function over 120 lines or complexity 40
	$(PY) -c "import tomllib; print('\n'.join(tomllib.load(open('pyproject.toml', 'rb'))['project']['optional-dependencies']['lint']))" \
	  | xargs $(PY) -m pip install -q  # the lint extra's tools only, not the package
	git ls-files '*.cpp' '*.hpp' '*.h' | grep -v '^shared/' | xargs clang-format --dry-run -Werror
	$(PY) -m ruff check .
	$(PY) -m ruff format --check .
	$(PY) -m lizard cpp/lidarnn cpp/bindings python/lidarnn -L 120 -C 40 -w  # no function over either

test: lint test-cpp test-python test-hw  ## the whole suite (what .ci/run runs)

synth: venv  ## yosys synth_xilinx of the full 20 x 10 design vs the XC7K325T; fails if it does not fit
	.venv/bin/lidarnn hw report --run

bench: venv $(OUSTER_VENV)/installed  ## every benchmark of BENCHMARK.md, results in bench/results/
	@dpkg -s $(BENCH_APT) >/dev/null 2>&1 || DEBIAN_FRONTEND=noninteractive $(SUDO) apt-get install -y -qq $(BENCH_APT)
	$(PY) -m pip install -q ".[bench]"
	OPENBLAS_NUM_THREADS=1 $(PY) bench/frontend.py -o bench/results/frontend.json
	OPENBLAS_NUM_THREADS=1 .venv/bin/lidarnn bench nn --json > bench/results/nn.json
	OPENBLAS_NUM_THREADS=1 $(PY) bench/query_order.py --reps 9 -o bench/results/query_order.json

sanitize: deps  ## the C++ tests under AddressSanitizer + UndefinedBehaviorSanitizer
	cmake -S . -B build/asan -G Ninja -DCMAKE_BUILD_TYPE=RelWithDebInfo -DLIDARNN_BUILD_BENCH=OFF \
	  -DLIDARNN_SANITIZE=address,undefined
	cmake --build build/asan -j $(JOBS)
	UBSAN_OPTIONS=halt_on_error=1:print_stacktrace=1 ASAN_OPTIONS=detect_leaks=1 \
	  ctest --test-dir build/asan --output-on-failure -j $(JOBS)

bench-odometry: venv  ## odometry accuracy and speed vs KISS-ICP and small_gicp (BENCHMARK.md)
	$(PY) -m pip install -q ".[bench]"
	OPENBLAS_NUM_THREADS=1 $(PY) bench/odometry.py --reps 5 -o bench/results/odometry.json

bench-batch: venv  ## lidarnn batch on a local Ray: recordings per minute with 1 and 2 workers
	OPENBLAS_NUM_THREADS=1 $(PY) bench/batch.py -o bench/results/batch.json

bench-sequences: venv  ## odometry on point-cloud sequences (KITTI folders, PointCloud2 bags) vs KISS-ICP
	$(PY) -m pip install -q ".[bench]"
	OPENBLAS_NUM_THREADS=1 $(PY) bench/sequences.py --frames 20 -o bench/results/sequences.json

# The compiled module built with sanitizers $(1) in build/py-$(2), beside a copy of the Python
# package in build/py-$(2)/pkg, for the venv's Python to load with the sanitizer's runtime preloaded.
define sanitized_module
	$(PY) -m pip install -q "nanobind>=2.0"  # pip install . builds in isolation: not in .venv
	cmake -S . -B build/py-$(2) -G Ninja -DCMAKE_BUILD_TYPE=RelWithDebInfo -DSKBUILD=ON \
	  -DSKBUILD_PROJECT_VERSION=$$($(PY) -c "import tomllib;print(tomllib.load(open('pyproject.toml','rb'))['project']['version'])") \
	  -DPython_EXECUTABLE=$(CURDIR)/$(PY) -Dnanobind_DIR=$$($(PY) -c "import nanobind;print(nanobind.cmake_dir())") \
	  -DLIDARNN_BUILD_TESTS=OFF -DLIDARNN_BUILD_BENCH=OFF -DLIDARNN_SANITIZE=$(1)
	cmake --build build/py-$(2) -j $(JOBS)
	rm -rf build/py-$(2)/pkg && mkdir -p build/py-$(2)/pkg && cp -r python/lidarnn build/py-$(2)/pkg/ && \
	  rm -f build/py-$(2)/pkg/lidarnn/_core*.so && cp build/py-$(2)/_core*.so build/py-$(2)/pkg/lidarnn/
endef
ASAN_UBSAN := address,undefined

# The developer's loop: the module built incrementally (ccache when installed) in build/py-dev and
# linked into python/lidarnn, so `PYTHONPATH=python` runs the working tree without a pip install.
LAUNCHER := $(if $(shell command -v ccache),-DCMAKE_CXX_COMPILER_LAUNCHER=ccache)
dev-module: .venv/bin/python  ## build lidarnn._core into build/py-dev and link it into python/lidarnn
	$(PY) -m pip install -q "nanobind>=2.0"
	cmake -S . -B build/py-dev -G Ninja -DCMAKE_BUILD_TYPE=Release -DSKBUILD=ON $(LAUNCHER) \
	  -DSKBUILD_PROJECT_VERSION=$$($(PY) -c "import tomllib;print(tomllib.load(open('pyproject.toml','rb'))['project']['version'])") \
	  -DPython_EXECUTABLE=$(CURDIR)/$(PY) -Dnanobind_DIR=$$($(PY) -c "import nanobind;print(nanobind.cmake_dir())") \
	  -DLIDARNN_BUILD_TESTS=OFF -DLIDARNN_BUILD_BENCH=OFF
	cmake --build build/py-dev -j $(JOBS)
	ln -sf $(CURDIR)/$$(ls build/py-dev/_core*.so) python/lidarnn/

# Leak checks off: the interpreter keeps its objects to the end by design.
sanitize-python: venv  ## the Python tests over an ASan + UBSan build of lidarnn._core
	$(call sanitized_module,$(ASAN_UBSAN),asan)
	LD_PRELOAD="$$(gcc -print-file-name=libasan.so) $$(gcc -print-file-name=libubsan.so)" \
	  ASAN_OPTIONS=detect_leaks=0 UBSAN_OPTIONS=halt_on_error=1:print_stacktrace=1 \
	  LIDARNN_HW_DIR=$(CURDIR)/hw PYTHONPATH=build/py-asan/pkg $(PY) -m pytest -q -p no:cacheprovider tests/python

# The C++ tests of shared objects, then the Python thread tests (tests/python/test_threads.py) over
# a ThreadSanitizer build of the module: the bindings' locks and guards, the engines' concurrent
# queries. CPython itself is not instrumented; its locks (the GIL) are seen through TSan's
# interceptors, so what the module does on both sides of a released GIL is checked.
tsan: venv  ## ThreadSanitizer: cache, odometry, live UDP, engines (C++), and the Python thread tests
	cmake -S . -B build/tsan -G Ninja -DCMAKE_BUILD_TYPE=RelWithDebInfo -DLIDARNN_BUILD_BENCH=OFF \
	  -DLIDARNN_SANITIZE=thread
	cmake --build build/tsan -j $(JOBS)
	TSAN_OPTIONS=halt_on_error=1 build/tsan/lidarnn_tests --gtest_filter='FrameCache.*:Odometry.*:Udp.*:Buffer.*:Threads.*:ParallelFor.*'
	$(call sanitized_module,thread,tsan)
	LD_PRELOAD="$$(gcc -print-file-name=libtsan.so)" TSAN_OPTIONS=halt_on_error=1 \
	  PYTHONPATH=build/py-tsan/pkg $(PY) -m pytest -q -p no:cacheprovider tests/python/test_threads.py

flood: venv  ## live UDP at 10x the sensor rate for 60 s plus a foreign host (bench/flood.py)
	$(PY) bench/flood.py --seconds 60 -o bench/results/flood.json

FUZZ_SECONDS ?= 60
FUZZ_RUNS ?=
FUZZ_LIMIT = $(if $(FUZZ_RUNS),-runs=$(FUZZ_RUNS),-max_total_time=$(FUZZ_SECONDS))
# max_len: 8 KB holds six packets, so every decoder, split and calibration path is reachable, and
# short inputs keep ~1,000 executions/s under ASan (200 KB inputs ran at ~100/s); 64 KB for bags
# (a dozen packets in a sqlite3 bag of 4 KB pages) and PointCloud2 messages (a VLP-16 sweep of
# 120-200 columns); 300 KB for point-cloud files and sequence folders (three 3,000-point scans)
FUZZ_TARGETS ?= reader pcap calibration formats bag udp pointcloud2 sequence ouster ouster_metadata
fuzz: venv  ## fuzz targets (FUZZ_TARGETS) for FUZZ_SECONDS each (or FUZZ_RUNS executions), ASan + UBSan
	@command -v clang++ >/dev/null || DEBIAN_FRONTEND=noninteractive $(SUDO) apt-get install -y -qq clang
	CC=clang CXX=clang++ cmake -S . -B build/fuzz -G Ninja -DCMAKE_BUILD_TYPE=RelWithDebInfo \
	  -DLIDARNN_FUZZ=ON -DLIDARNN_SANITIZE=address,undefined -DLIDARNN_BUILD_TESTS=OFF -DLIDARNN_BUILD_BENCH=OFF
	cmake --build build/fuzz -j $(JOBS)
	$(PY) fuzz/make_seeds.py
	$(PY) -m pip install -q atheris
	set -e; for t in $(FUZZ_TARGETS); do \
	  mkdir -p build/fuzz/corpus/$$t; \
	  case $$t in calibration|ouster_metadata) len=32768;; formats|sequence) len=300000;; \
	    bag|pointcloud2|ouster) len=65536;; *) len=8192;; esac; \
	  if [ -f fuzz/fuzz_$$t.py ]; then run="$(PY) fuzz/fuzz_$$t.py"; \
	  else run=build/fuzz/fuzz_$$t; fi; \
	  if ls fuzz/regressions/$$t/* >/dev/null 2>&1; then $$run fuzz/regressions/$$t/*; fi; \
	  UBSAN_OPTIONS=halt_on_error=1:print_stacktrace=1 $$run build/fuzz/corpus/$$t \
	    build/fuzz/seeds/fuzz_$$t $(FUZZ_LIMIT) -max_len=$$len -rss_limit_mb=2048 -timeout=20 \
	    -print_final_stats=1 -artifact_prefix=build/fuzz/crash-$$t- 2>&1 | tail -12; \
	  test $${PIPESTATUS[0]} -eq 0; done

# Line and region coverage of the corpora `make fuzz` grew: the targets rebuilt with clang's
# source-based coverage (no sanitizers), each corpus replayed once (-runs=0), llvm-cov per file.
fuzz-coverage: venv  ## coverage of the fuzz corpora over the untrusted-input code (after make fuzz)
	CC=clang CXX=clang++ cmake -S . -B build/fuzz-cov -G Ninja -DCMAKE_BUILD_TYPE=RelWithDebInfo \
	  -DLIDARNN_FUZZ=ON -DLIDARNN_BUILD_TESTS=OFF -DLIDARNN_BUILD_BENCH=OFF \
	  -DCMAKE_CXX_FLAGS="-fprofile-instr-generate -fcoverage-mapping" \
	  -DCMAKE_EXE_LINKER_FLAGS="-fprofile-instr-generate"
	cmake --build build/fuzz-cov -j $(JOBS)
	rm -f build/fuzz-cov/*.profraw
	for t in reader pcap calibration udp ouster ouster_metadata; do \
	  LLVM_PROFILE_FILE=build/fuzz-cov/$$t.profraw build/fuzz-cov/fuzz_$$t -runs=0 \
	    build/fuzz/corpus/$$t $$(ls -d fuzz/regressions/$$t 2>/dev/null) 2>&1 | grep -E "DONE" | tail -1; done
	llvm-profdata merge -o build/fuzz-cov/all.profdata build/fuzz-cov/*.profraw
	llvm-cov report build/fuzz-cov/fuzz_reader -object build/fuzz-cov/fuzz_pcap \
	  -object build/fuzz-cov/fuzz_calibration -object build/fuzz-cov/fuzz_udp \
	  -object build/fuzz-cov/fuzz_ouster -object build/fuzz-cov/fuzz_ouster_metadata \
	  -instr-profile build/fuzz-cov/all.profdata \
	  $(addprefix $(CURDIR)/cpp/lidarnn/,source sensors reader frame convert) | tee build/fuzz-cov/report.txt
	$(PY) -m pip install -q coverage atheris
	$(PY) -m coverage run --include='*/lidarnn/formats.py' fuzz/fuzz_formats.py \
	  --replay build/fuzz/corpus/formats
	for t in pointcloud2 sequence; do $(PY) -m coverage run -a \
	  --include='*/lidarnn/sequence.py,*/lidarnn/pointcloud2.py' fuzz/fuzz_$$t.py \
	  --replay build/fuzz/corpus/$$t; done
	$(PY) -m coverage report | tee -a build/fuzz-cov/report.txt

clean:
	rm -rf build demo .venv
