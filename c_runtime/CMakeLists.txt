# hqsym C runtime: a design's generated folder (../generated for the paper's design) built into
# libraries with the design's names, plus hqsym's own C tests and the SITL example. Standalone
# (presets in CMakePresets.json: host, host-sanitize, m4f):
#   cmake -S c_runtime --preset host && cmake --build build-host && ctest --test-dir build-host
#   cmake --install build-host --prefix /opt/hqsym   # then find_package(hqsym) -> hqsym::runtime
# A user's design (a folder written by `hqsym generate --design FILE --out DIR`):
#   cmake -S c_runtime -B build-mine -DHQSYM_GENERATED_DIR=DIR  -> <prefix>_runtime[_f32]
#   (and the runtime's validation tests with its names: ctest --test-dir build-mine)
# From a parent project:
#   add_subdirectory(path/to/hqsym/c_runtime hqsym)
#   target_link_libraries(my_firmware PRIVATE hqsym::runtime_f32)   # or hqsym::runtime (double)
# and, for more designs in the same firmware, hqsym_add_design(DIR) once per folder (cmake/).
cmake_minimum_required(VERSION 3.16)
project(hqsym_runtime VERSION 0.1.0 LANGUAGES C)

# An empty build type means optimised: Release (-O3 on the host; -O2 on the M4F, set by
# cmake/arm-none-eabi.cmake, the level `hqsym embedded` measures). MinSizeRel gives -Os.
# (top level only: inside a parent project the parent's build type stands)
get_property(HQSYM_MULTI_CONFIG GLOBAL PROPERTY GENERATOR_IS_MULTI_CONFIG)
if(CMAKE_SOURCE_DIR STREQUAL CMAKE_CURRENT_SOURCE_DIR AND NOT HQSYM_MULTI_CONFIG
   AND NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "build type (empty means Release)" FORCE)
endif()

set(HQSYM_TOP_LEVEL OFF)
if(CMAKE_SOURCE_DIR STREQUAL CMAKE_CURRENT_SOURCE_DIR AND NOT CMAKE_CROSSCOMPILING)
  set(HQSYM_TOP_LEVEL ON)
endif()

set(HQSYM_GENERATED_DIR "${CMAKE_CURRENT_SOURCE_DIR}/../generated"
    CACHE PATH "folder written by `hqsym generate` (any design's)")
option(HQSYM_BUILD_SHARED "shared libraries too" ${HQSYM_TOP_LEVEL})
option(HQSYM_BUILD_TESTS "C tests of the runtime (a user's design: the validation tests)"
       ${HQSYM_TOP_LEVEL})
option(HQSYM_BUILD_EXAMPLES "the firmware-style SITL loop example (paper's design only)"
       ${HQSYM_TOP_LEVEL})
option(HQSYM_SANITIZE "build with -fsanitize=address,undefined" OFF)
option(HQSYM_INSTALL "install rules and the exported package (find_package(<prefix>))" ON)

if(NOT IS_DIRECTORY "${HQSYM_GENERATED_DIR}")
  message(FATAL_ERROR "hqsym: HQSYM_GENERATED_DIR=${HQSYM_GENERATED_DIR} is not a folder; run "
                      "`hqsym generate --out DIR`")
endif()

set(CMAKE_C_STANDARD 99)
set(CMAKE_C_STANDARD_REQUIRED ON)
set(CMAKE_C_EXTENSIONS OFF)

include("${CMAKE_CURRENT_SOURCE_DIR}/cmake/hqsym_design.cmake")
hqsym_add_design("${HQSYM_GENERATED_DIR}" OUT_PREFIX HQSYM_PREFIX SHARED ${HQSYM_BUILD_SHARED}
                 SANITIZE ${HQSYM_SANITIZE} INSTALL ${HQSYM_INSTALL})
string(TOUPPER "${CMAKE_BUILD_TYPE}" HQSYM_BUILD_TYPE_UPPER)
message(STATUS "hqsym: build type ${CMAKE_BUILD_TYPE}; C flags: ${CMAKE_C_FLAGS} "
               "${CMAKE_C_FLAGS_${HQSYM_BUILD_TYPE_UPPER}}; on the runtime targets also: "
               "${HQSYM_REQUIRED_FLAGS}")

# hqsym's own C programs use the paper's names (prefix hqsym) and both precisions.
set(HQSYM_OWN OFF)
if(HQSYM_PREFIX STREQUAL "hqsym" AND "float32" IN_LIST HQSYM_PREFIX_PRECISIONS
   AND "double" IN_LIST HQSYM_PREFIX_PRECISIONS)
  set(HQSYM_OWN ON)
  target_include_directories(hqsym_runtime PUBLIC
                             $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include>)
  target_include_directories(hqsym_runtime_f32 PUBLIC
                             $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include>)
  if(HQSYM_INSTALL)
    install(FILES include/hqsym/hqsym.h DESTINATION ${CMAKE_INSTALL_INCLUDEDIR}/hqsym)
  endif()
endif()

if(HQSYM_BUILD_TESTS AND HQSYM_OWN)
  enable_testing()
  foreach(suffix "" "_f32")
    add_executable(hqsym_test_runtime${suffix} tools/tests/test_runtime.c)
    target_link_libraries(hqsym_test_runtime${suffix} PRIVATE hqsym_runtime${suffix})
    target_compile_options(hqsym_test_runtime${suffix} PRIVATE ${HQSYM_WARNINGS})
    add_test(NAME runtime${suffix} COMMAND hqsym_test_runtime${suffix})
  endforeach()
elseif(HQSYM_BUILD_TESTS)
  # a user's design: the runtime's validation tests (tools/tests/test_runtime.c) renamed to its
  # prefix, with TEST_ANY_DESIGN (the checks that rest on the paper's law use the design's own),
  # one per precision the design emits
  enable_testing()
  set(p "${HQSYM_PREFIX}")
  string(TOUPPER "${p}" up)
  set(src "${CMAKE_CURRENT_SOURCE_DIR}/tools/tests/test_runtime.c")
  set_property(DIRECTORY APPEND PROPERTY CMAKE_CONFIGURE_DEPENDS "${src}")
  file(READ "${src}" text)
  string(REPLACE "hqsym_" "${p}_" text "${text}")
  string(REPLACE "HQSYM_" "${up}_" text "${text}")
  file(WRITE "${CMAKE_CURRENT_BINARY_DIR}/${p}_test_runtime.c.new" "${text}")
  configure_file("${CMAKE_CURRENT_BINARY_DIR}/${p}_test_runtime.c.new"
                 "${CMAKE_CURRENT_BINARY_DIR}/${p}_test_runtime.c" COPYONLY)  # only when changed
  set(tests "")
  foreach(precision ${HQSYM_PREFIX_PRECISIONS})
    set(suffix "")
    if(precision STREQUAL "float32")
      set(suffix "_f32")
    endif()
    add_executable(${p}_test_runtime${suffix} "${CMAKE_CURRENT_BINARY_DIR}/${p}_test_runtime.c")
    target_link_libraries(${p}_test_runtime${suffix} PRIVATE ${p}_runtime${suffix})
    target_compile_definitions(${p}_test_runtime${suffix} PRIVATE TEST_ANY_DESIGN)
    target_compile_options(${p}_test_runtime${suffix} PRIVATE ${HQSYM_WARNINGS})
    add_test(NAME runtime${suffix} COMMAND ${p}_test_runtime${suffix})
    list(APPEND tests runtime${suffix})
  endforeach()
  list(JOIN tests ", " tests)
  message(STATUS "hqsym: C tests of design ${p}: ${tests} (the runtime's validation tests with "
                 "its names; ctest --test-dir ${CMAKE_BINARY_DIR})")
endif()

# The Crazyflie adapter of the design (DIR/crazyflie, from `hqsym generate --crazyflie`), compiled
# against the firmware's own headers: point CRAZYFLIE_FIRMWARE_DIR (CMake or environment variable)
# at a checkout. Targets: <prefix>_crazyflie (the adapter and its entry points, on the float32
# runtime) and, on the host only (not in a cross build), <prefix>_cf_sitl (the SITL harness); the
# configure log names the ones this build has. Any design's folder works; when
# the targets cannot be made, the configure log says why.
set(CRAZYFLIE_FIRMWARE_DIR "$ENV{CRAZYFLIE_FIRMWARE_DIR}" CACHE PATH
    "crazyflie-firmware checkout, for the Crazyflie adapter (empty: not built)")
set(cf_dir "${HQSYM_GENERATED_DIR}/crazyflie")
set(cf_why "")
if(NOT CRAZYFLIE_FIRMWARE_DIR)
  set(cf_why "CRAZYFLIE_FIRMWARE_DIR is not set")
elseif(NOT EXISTS "${CRAZYFLIE_FIRMWARE_DIR}/src/modules/interface/stabilizer_types.h")
  message(FATAL_ERROR "hqsym: CRAZYFLIE_FIRMWARE_DIR=${CRAZYFLIE_FIRMWARE_DIR} has no "
                      "src/modules/interface/stabilizer_types.h")
elseif(NOT "float32" IN_LIST HQSYM_PREFIX_PRECISIONS)
  set(cf_why "design ${HQSYM_PREFIX} emits no float32 variant")
elseif(NOT EXISTS "${cf_dir}/${HQSYM_PREFIX}_crazyflie.c")
  set(cf_why "${cf_dir} has no adapter (run `hqsym generate --crazyflie --out ${HQSYM_GENERATED_DIR}`)")
endif()
if(cf_why STREQUAL "")
  set(cf "${CRAZYFLIE_FIRMWARE_DIR}")
  set(p "${HQSYM_PREFIX}")
  add_library(${p}_crazyflie STATIC "${cf_dir}/${p}_crazyflie.c" "${cf_dir}/controller_${p}.c")
  target_include_directories(${p}_crazyflie PUBLIC "${cf_dir}"
    "${cf}/src/modules/interface" "${cf}/src/modules/interface/controller"
    "${cf}/src/hal/interface" "${cf}/src/utils/interface/lighthouse")
  target_compile_definitions(${p}_crazyflie PUBLIC CONFIG_CONTROLLER_OOT)
  target_link_libraries(${p}_crazyflie PUBLIC ${p}_runtime_f32)
  # the firmware's headers need C11 (anonymous unions), as the firmware builds with -std=gnu11
  set_target_properties(${p}_crazyflie PROPERTIES C_STANDARD 11 C_EXTENSIONS ON)
  target_compile_options(${p}_crazyflie PRIVATE -Wall -Wextra -Werror -fno-math-errno)
  set(cf_targets "${p}_crazyflie")
  if(NOT CMAKE_CROSSCOMPILING)
    add_executable(${p}_cf_sitl "${cf_dir}/sitl/${p}_cf_sitl.c")
    target_link_libraries(${p}_cf_sitl PRIVATE ${p}_crazyflie)
    set_target_properties(${p}_cf_sitl PROPERTIES C_STANDARD 11 C_EXTENSIONS ON)
    target_compile_options(${p}_cf_sitl PRIVATE -Wall -Wextra -Werror)
    set(cf_targets "${p}_crazyflie (and SITL ${p}_cf_sitl)")
  endif()
  message(STATUS "hqsym: Crazyflie adapter ${cf_targets} against ${cf}")  # targets made only
else()
  message(STATUS "hqsym: no Crazyflie adapter target: ${cf_why}")
endif()

if(HQSYM_BUILD_EXAMPLES AND HQSYM_OWN)
  foreach(suffix "" "_f32")
    add_executable(hqsym_sitl_loop${suffix} examples/sitl_loop.c)
    target_link_libraries(hqsym_sitl_loop${suffix} PRIVATE hqsym_runtime${suffix})
    target_compile_options(hqsym_sitl_loop${suffix} PRIVATE -Wall -Wextra -Werror -pedantic)
  endforeach()
endif()
