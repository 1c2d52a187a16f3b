# hqsym C runtime: a design's generated folder (../generated for the paper's design) built into
# libraries with the design's names, plus hqsym's own C tests and the SITL example. Standalone:
#   cmake -S c_runtime -B build && cmake --build build && ctest --test-dir build
# A user's design (a folder written by `hqsym generate --design FILE --out DIR`):
#   cmake -S c_runtime -B build-mine -DHQSYM_GENERATED_DIR=DIR  -> <prefix>_runtime[_f32]
# From a parent project:
#   add_subdirectory(path/to/hqsym/c_runtime hqsym)
#   target_link_libraries(my_firmware PRIVATE hqsym::runtime_f32)   # or hqsym::runtime (double)
# and, for more designs in the same firmware, hqsym_add_design(DIR) once per folder (cmake/).
cmake_minimum_required(VERSION 3.16)
project(hqsym_runtime VERSION 0.1.0 LANGUAGES C)

set(HQSYM_TOP_LEVEL OFF)
if(CMAKE_SOURCE_DIR STREQUAL CMAKE_CURRENT_SOURCE_DIR AND NOT CMAKE_CROSSCOMPILING)
  set(HQSYM_TOP_LEVEL ON)
endif()

set(HQSYM_GENERATED_DIR "${CMAKE_CURRENT_SOURCE_DIR}/../generated"
    CACHE PATH "folder written by `hqsym generate` (any design's)")
option(HQSYM_BUILD_SHARED "shared libraries too" ${HQSYM_TOP_LEVEL})
option(HQSYM_BUILD_TESTS "C tests of the runtime (paper's design only)" ${HQSYM_TOP_LEVEL})
option(HQSYM_BUILD_EXAMPLES "the firmware-style SITL loop example (paper's design only)"
       ${HQSYM_TOP_LEVEL})
option(HQSYM_SANITIZE "build with -fsanitize=address,undefined" OFF)

if(NOT IS_DIRECTORY "${HQSYM_GENERATED_DIR}")
  message(FATAL_ERROR "hqsym: HQSYM_GENERATED_DIR=${HQSYM_GENERATED_DIR} is not a folder; run "
                      "`hqsym generate --out DIR`")
endif()

set(CMAKE_C_STANDARD 99)
set(CMAKE_C_STANDARD_REQUIRED ON)
set(CMAKE_C_EXTENSIONS OFF)

include("${CMAKE_CURRENT_SOURCE_DIR}/cmake/hqsym_design.cmake")
hqsym_add_design("${HQSYM_GENERATED_DIR}" OUT_PREFIX HQSYM_PREFIX SHARED ${HQSYM_BUILD_SHARED}
                 SANITIZE ${HQSYM_SANITIZE})

# hqsym's own C programs use the paper's names (prefix hqsym) and both precisions.
set(HQSYM_OWN OFF)
if(HQSYM_PREFIX STREQUAL "hqsym" AND "float32" IN_LIST HQSYM_PREFIX_PRECISIONS
   AND "double" IN_LIST HQSYM_PREFIX_PRECISIONS)
  set(HQSYM_OWN ON)
  target_include_directories(hqsym_runtime PUBLIC
                             $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include>)
  target_include_directories(hqsym_runtime_f32 PUBLIC
                             $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include>)
endif()

if(HQSYM_BUILD_TESTS AND HQSYM_OWN)
  enable_testing()
  foreach(suffix "" "_f32")
    add_executable(hqsym_test_runtime${suffix} tests/test_runtime.c)
    target_link_libraries(hqsym_test_runtime${suffix} PRIVATE hqsym_runtime${suffix})
    target_compile_options(hqsym_test_runtime${suffix} PRIVATE ${HQSYM_WARNINGS})
    add_test(NAME runtime${suffix} COMMAND hqsym_test_runtime${suffix})
  endforeach()
endif()

if(HQSYM_BUILD_EXAMPLES AND HQSYM_OWN)
  foreach(suffix "" "_f32")
    add_executable(hqsym_sitl_loop${suffix} examples/sitl_loop.c)
    target_link_libraries(hqsym_sitl_loop${suffix} PRIVATE hqsym_runtime${suffix})
    target_compile_options(hqsym_sitl_loop${suffix} PRIVATE -Wall -Wextra -Werror -pedantic)
  endforeach()
endif()
