# libsmsh: the native decoder of .smsh streams (issue 21; in progress).
#   cmake -S native -B native/build -DCMAKE_BUILD_TYPE=Release && cmake --build native/build
#   -DSMSH_SANITIZE=ON: AddressSanitizer + UndefinedBehaviorSanitizer (make native-asan)
cmake_minimum_required(VERSION 3.16)
project(smsh VERSION 0.1.0 LANGUAGES CXX)

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE Release)
endif()

option(SMSH_SANITIZE "Build with AddressSanitizer and UndefinedBehaviorSanitizer" OFF)
option(SMSH_TESTS "Build the GoogleTest tests" ON)

add_compile_options(-Wall -Wextra -Werror)
if(SMSH_SANITIZE)
  add_compile_options(-fsanitize=address,undefined -fno-sanitize-recover=all
                      -fno-omit-frame-pointer -g)
  add_link_options(-fsanitize=address,undefined -fno-sanitize-recover=all)
endif()

# Compiled once: into libsmsh.so (only the C API exported: a stable ABI, the C++ inside
# hidden) and into the unit tests, which also test the internals.
add_library(smsh_objects OBJECT
  src/reader.cpp src/container.cpp src/entropy.cpp src/stream.cpp src/capi.cpp
  src/connectivity.cpp  # n-conn: CONNECTIVITY
  src/motion.cpp src/keyframes.cpp)  # n-keys: MOTION, KEYFRAMES
target_include_directories(smsh_objects PUBLIC include PRIVATE src)
# The numerics (docs/format.md "Decoding procedure"): Eigen 3.4, header-only (Debian libeigen3-dev)
if(EMSCRIPTEN)
  # The WASM build (make web, issue 22): Eigen and Spectra from Debian through a folder of
  # links holding only them (the wasm sysroot's libc headers must not be shadowed by
  # /usr/include's), no threads (a Web Worker decodes), no tests, no shared library.
  set(SMSH_EIGEN_DIR /usr/include/eigen3/Eigen CACHE PATH "Eigen's header folder")
  set(SMSH_SPECTRA_DIR /usr/include/Spectra CACHE PATH "Spectra's header folder")
  set(smsh_wasm_include ${CMAKE_CURRENT_BINARY_DIR}/wasm-include)
  file(MAKE_DIRECTORY ${smsh_wasm_include})
  file(CREATE_LINK ${SMSH_EIGEN_DIR} ${smsh_wasm_include}/Eigen SYMBOLIC)
  file(CREATE_LINK ${SMSH_SPECTRA_DIR} ${smsh_wasm_include}/Spectra SYMBOLIC)
  add_library(smsh_eigen INTERFACE)
  target_include_directories(smsh_eigen SYSTEM INTERFACE ${smsh_wasm_include})
  add_library(Eigen3::Eigen ALIAS smsh_eigen)
  target_link_libraries(smsh_objects PUBLIC Eigen3::Eigen)
  set(SMSH_TESTS OFF)
else()
  find_package(Eigen3 3.3 REQUIRED NO_MODULE)
  find_package(Threads REQUIRED)
  target_link_libraries(smsh_objects PUBLIC Eigen3::Eigen Threads::Threads)
endif()
# n-keys: one IEEE operation at a time (no fused multiply-add): bit-exact with the Python
set_source_files_properties(src/motion.cpp src/keyframes.cpp PROPERTIES COMPILE_OPTIONS -ffp-contract=off)
set_target_properties(smsh_objects PROPERTIES POSITION_INDEPENDENT_CODE ON
                      CXX_VISIBILITY_PRESET hidden VISIBILITY_INLINES_HIDDEN ON)
target_sources(smsh_objects PRIVATE src/coefficients.cpp)  # COEFFICIENTS (n-coef)
target_sources(smsh_objects PRIVATE src/basis.cpp src/frames.cpp)  # the canonical basis, the frames (lead)
target_sources(smsh_objects PRIVATE src/transfer.cpp)  # stiffness, mass, transfers (n-dt)
target_sources(smsh_objects PRIVATE src/correspondence.cpp)  # ghost correspondence (n-ghost)
set_source_files_properties(src/correspondence.cpp PROPERTIES COMPILE_OPTIONS -ffp-contract=off)  # n-ghost

if(EMSCRIPTEN)
  # smsh.mjs (an ES module: `createSmsh(options)` -> the module) + smsh.wasm, exporting
  # every function of the C API (read from smsh.h) and malloc/free.
  file(STRINGS include/smsh.h smsh_decls REGEX "^[a-z_0-9 ]+[ *]smsh_[a-z0-9_]+\\(")
  set(smsh_exports _malloc _free)
  foreach(decl IN LISTS smsh_decls)
    string(REGEX MATCH "smsh_[a-z0-9_]+\\(" fn "${decl}")
    string(REPLACE "(" "" fn "${fn}")
    list(APPEND smsh_exports _${fn})
  endforeach()
  list(REMOVE_DUPLICATES smsh_exports)
  list(JOIN smsh_exports "," smsh_exports_csv)
  add_executable(smsh_wasm $<TARGET_OBJECTS:smsh_objects>)
  set_target_properties(smsh_wasm PROPERTIES OUTPUT_NAME smsh SUFFIX .mjs)
  # libsmsh throws: WebAssembly's own exceptions (-fwasm-exceptions: Chromium >= 95,
  # Firefox >= 100, Safari >= 15.2, Node >= 17) make a smaller module (0.68 MB and a 17 kB
  # .mjs, against 0.81 MB and 39 kB with emscripten's JS-based -fexceptions) and decode at
  # the same speed (W1, docs/benchmarks.md "WebAssembly decoder"); -msimd128 gained nothing
  # measurable (Debian's Eigen 3.4 has no WebAssembly SIMD kernels). Both are options.
  set(SMSH_WASM_EXCEPTIONS -fwasm-exceptions CACHE STRING "-fwasm-exceptions or -fexceptions")
  set(SMSH_WASM_FLAGS "" CACHE STRING "extra compile and link flags of the WASM build")
  separate_arguments(smsh_wasm_flags UNIX_COMMAND "${SMSH_WASM_FLAGS}")
  target_link_options(smsh_wasm PRIVATE ${SMSH_WASM_EXCEPTIONS} ${smsh_wasm_flags} -sALLOW_MEMORY_GROWTH=1
    -sMAXIMUM_MEMORY=4GB -sMODULARIZE=1 -sEXPORT_ES6=1 -sEXPORT_NAME=createSmsh
    -sENVIRONMENT=web,worker -sEXPORTED_FUNCTIONS=${smsh_exports_csv}
    -sEXPORTED_RUNTIME_METHODS=UTF8ToString)
  target_compile_options(smsh_objects PRIVATE ${SMSH_WASM_EXCEPTIONS} ${smsh_wasm_flags})
  return()
endif()

add_library(smsh SHARED $<TARGET_OBJECTS:smsh_objects>)
target_include_directories(smsh PUBLIC include)
target_link_libraries(smsh PRIVATE Eigen3::Eigen Threads::Threads)
set_target_properties(smsh PROPERTIES VERSION ${PROJECT_VERSION} SOVERSION 0)

add_executable(smsh-decode tools/smsh_decode.cpp)
target_link_libraries(smsh-decode PRIVATE smsh)
set_target_properties(smsh-decode PROPERTIES BUILD_RPATH "$ORIGIN")

if(SMSH_TESTS)
  find_package(GTest REQUIRED)
  enable_testing()
  add_executable(smsh_tests
    tests/test_primitives.cpp tests/test_container.cpp tests/test_entropy.cpp
    tests/test_api.cpp
    tests/test_connectivity.cpp  # n-conn
    tests/test_keys.cpp)  # n-keys
  target_sources(smsh_tests PRIVATE $<TARGET_OBJECTS:smsh_objects>)
  target_sources(smsh_tests PRIVATE tests/test_coefficients.cpp)  # COEFFICIENTS (n-coef)
  target_sources(smsh_tests PRIVATE tests/test_wire.cpp)  # key-frames C API (n-wire)
  target_sources(smsh_tests PRIVATE tests/test_basis.cpp)  # the canonical basis (lead)
  target_sources(smsh_tests PRIVATE tests/test_transfer.cpp)  # n-dt
  target_sources(smsh_tests PRIVATE tests/test_correspondence.cpp)  # n-ghost
  target_include_directories(smsh_tests PRIVATE include src)
  target_link_libraries(smsh_tests PRIVATE GTest::gtest GTest::gtest_main Eigen3::Eigen)
  target_compile_definitions(smsh_tests PRIVATE
    SMSH_TEST_DATA="${CMAKE_CURRENT_SOURCE_DIR}/tests/data"
    SMSH_FIXTURES="${CMAKE_CURRENT_SOURCE_DIR}/../tests/fixtures")
  include(GoogleTest)
  gtest_discover_tests(smsh_tests)
endif()

# n-fuzz: the libFuzzer target (native/fuzz/fuzz_smsh.cpp), clang only, ASan + UBSan;
# `make native-fuzz` builds it alone (--target smsh_fuzz) in native/build-fuzz.
option(SMSH_FUZZ "Build the libFuzzer target smsh_fuzz (clang)" OFF)
if(SMSH_FUZZ)
  if(NOT CMAKE_CXX_COMPILER_ID MATCHES "Clang")
    message(FATAL_ERROR "SMSH_FUZZ needs clang: -DCMAKE_CXX_COMPILER=clang++")
  endif()
  set(smsh_fuzz_san -fsanitize=address,undefined -fno-sanitize-recover=all -fno-omit-frame-pointer -g)
  # clang warns where gcc does not: shown, not fatal here (gcc -Werror is the gate)
  target_compile_options(smsh_objects PRIVATE -fsanitize=fuzzer-no-link ${smsh_fuzz_san} -Wno-error
    -fsanitize-coverage-ignorelist=${CMAKE_CURRENT_SOURCE_DIR}/fuzz/coverage_ignore.txt)
  add_executable(smsh_fuzz fuzz/fuzz_smsh.cpp $<TARGET_OBJECTS:smsh_objects>)
  target_include_directories(smsh_fuzz PRIVATE include)
  target_link_libraries(smsh_fuzz PRIVATE Eigen3::Eigen)
  target_compile_options(smsh_fuzz PRIVATE -fsanitize=fuzzer ${smsh_fuzz_san})
  target_link_options(smsh_fuzz PRIVATE -fsanitize=fuzzer ${smsh_fuzz_san})
endif()
