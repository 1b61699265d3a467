cmake_minimum_required(VERSION 3.22)

# The version lives in pyproject.toml only; scikit-build-core passes it, plain CMake reads it.
if(DEFINED SKBUILD_PROJECT_VERSION)
  set(LIDARNN_VERSION "${SKBUILD_PROJECT_VERSION}")
else()
  file(READ "${CMAKE_CURRENT_SOURCE_DIR}/pyproject.toml" _pyproject)
  string(REGEX MATCH "\nversion = \"([0-9.]+)\"" _m "${_pyproject}")
  set(LIDARNN_VERSION "${CMAKE_MATCH_1}")
endif()
project(lidarnn VERSION ${LIDARNN_VERSION} LANGUAGES CXX)

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_POSITION_INDEPENDENT_CODE ON)
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release)
endif()

option(LIDARNN_BUILD_TESTS "Build the C++ tests (GoogleTest)" ON)
option(LIDARNN_BUILD_BENCH "Build the C++ benchmarks" ON)
# The package is always built on the machine that runs it (pip install . / make), so it may use
# that CPU's vector units.
option(LIDARNN_NATIVE "Optimise for the build machine's CPU (-march=native)" ON)
set(LIDARNN_SANITIZE "" CACHE STRING "Sanitizers, e.g. address,undefined")
# libFuzzer targets (fuzz/*.cpp, clang only): the core is instrumented for coverage
option(LIDARNN_FUZZ "Build the libFuzzer targets (needs clang)" OFF)
if(LIDARNN_FUZZ)
  add_compile_options(-fsanitize=fuzzer-no-link
    -fsanitize-coverage-ignorelist=${CMAKE_CURRENT_SOURCE_DIR}/fuzz/coverage_ignorelist.txt)
endif()
if(LIDARNN_SANITIZE)
  add_compile_options(-fsanitize=${LIDARNN_SANITIZE} -fno-omit-frame-pointer)
  add_link_options(-fsanitize=${LIDARNN_SANITIZE})
endif()

find_package(PkgConfig REQUIRED)
pkg_check_modules(PCAP REQUIRED IMPORTED_TARGET libpcap)
find_package(Eigen3 3.3 REQUIRED NO_MODULE)
find_package(Threads REQUIRED)
find_package(yaml-cpp REQUIRED)
find_package(nlohmann_json 3.10 REQUIRED)

# The C++ core: every .cpp under cpp/lidarnn, one static library.
file(GLOB_RECURSE LIDARNN_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/cpp/lidarnn/*.cpp)
add_library(lidarnn_core STATIC ${LIDARNN_SOURCES})
target_include_directories(lidarnn_core PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/cpp)
target_compile_definitions(lidarnn_core PUBLIC LIDARNN_VERSION="${LIDARNN_VERSION}")
# -ffp-contract=off: no fused multiply-adds, so every engine computes a squared distance with the
# same IEEE operations as the float64 oracle (numpy), and results compare bit for bit.
# -fno-math-errno: sqrt need not set errno (nothing reads it), so loops with one vectorize; the
# values are IEEE's either way.
target_compile_options(lidarnn_core PRIVATE -Wall -Wextra -Wpedantic -ffp-contract=off
  -fno-math-errno)
if(LIDARNN_NATIVE)
  # PUBLIC: Eigen's alignment (and so struct layouts) must agree in every translation unit
  target_compile_options(lidarnn_core PUBLIC -march=native)
endif()
target_link_libraries(lidarnn_core PUBLIC PkgConfig::PCAP Eigen3::Eigen Threads::Threads yaml-cpp
  nlohmann_json::nlohmann_json)

if(SKBUILD)
  find_package(Python 3.11 REQUIRED COMPONENTS Interpreter Development.Module)
  find_package(nanobind CONFIG REQUIRED)
  file(GLOB LIDARNN_BINDINGS CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/cpp/bindings/*.cpp)
  nanobind_add_module(_core NB_STATIC ${LIDARNN_BINDINGS})
  target_link_libraries(_core PRIVATE lidarnn_core)
  # reported by `lidarnn bench --json`: numbers are only comparable with the build behind them
  string(TOUPPER "${CMAKE_BUILD_TYPE}" _bt)
  target_compile_definitions(_core PRIVATE
    LIDARNN_COMPILER="${CMAKE_CXX_COMPILER_ID} ${CMAKE_CXX_COMPILER_VERSION}"
    LIDARNN_CXX_FLAGS="${CMAKE_BUILD_TYPE}: ${CMAKE_CXX_FLAGS} ${CMAKE_CXX_FLAGS_${_bt}} -ffp-contract=off -fno-math-errno$<$<BOOL:${LIDARNN_NATIVE}>: -march=native>")
  install(TARGETS _core LIBRARY DESTINATION lidarnn)
  # the hardware twin's sources, so `lidarnn hw` runs from an installed package too
  install(DIRECTORY hw/rtl hw/tb hw/synth DESTINATION lidarnn/hw)
endif()

if(LIDARNN_BUILD_TESTS)
  enable_testing()
  find_package(GTest REQUIRED)
  file(GLOB LIDARNN_TESTS CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/tests/cpp/*.cpp)
  add_executable(lidarnn_tests ${LIDARNN_TESTS})
  target_link_libraries(lidarnn_tests PRIVATE lidarnn_core GTest::gtest GTest::gtest_main)
  # the tests compute reference distances themselves (sq_dist_m2 inlined): the same IEEE operations
  target_compile_options(lidarnn_tests PRIVATE -ffp-contract=off)
  target_compile_definitions(lidarnn_tests PRIVATE
    LIDARNN_SOURCE_DIR="${CMAKE_CURRENT_SOURCE_DIR}")
  include(GoogleTest)
  gtest_discover_tests(lidarnn_tests DISCOVERY_TIMEOUT 60)
endif()

if(LIDARNN_BUILD_BENCH)
  file(GLOB LIDARNN_BENCH CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/bench/*.cpp)
  foreach(src ${LIDARNN_BENCH})
    get_filename_component(name ${src} NAME_WE)
    add_executable(${name} ${src})
    target_link_libraries(${name} PRIVATE lidarnn_core)
  endforeach()
  if(SKBUILD)
    # beside the installed package, where `lidarnn bench nn` looks for its plain-nanoflann peer
    install(TARGETS nanoflann_peer RUNTIME DESTINATION lidarnn)
  endif()
endif()

if(LIDARNN_FUZZ)
  file(GLOB LIDARNN_FUZZERS CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/fuzz/*.cpp)
  foreach(src ${LIDARNN_FUZZERS})
    get_filename_component(name ${src} NAME_WE)
    add_executable(${name} ${src})
    target_link_libraries(${name} PRIVATE lidarnn_core)
    target_link_options(${name} PRIVATE -fsanitize=fuzzer)
  endforeach()
endif()
