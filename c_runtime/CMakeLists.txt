# hqsym C runtime: the generated controller (../generated) plus validation, lifting, jumps,
# integration and the fault monitor. Standalone:
#   cmake -S c_runtime -B build && cmake --build build && ctest --test-dir build
# From a parent project:
#   add_subdirectory(path/to/hqsym/c_runtime hqsym)
#   target_link_libraries(my_firmware PRIVATE hqsym::runtime_f32)   # or hqsym::runtime (double)
cmake_minimum_required(VERSION 3.16)
project(hqsym_runtime VERSION 0.1.0 LANGUAGES C)

set(HQSYM_TOP_LEVEL OFF)
if(CMAKE_SOURCE_DIR STREQUAL CMAKE_CURRENT_SOURCE_DIR AND NOT CMAKE_CROSSCOMPILING)
  set(HQSYM_TOP_LEVEL ON)
endif()

set(HQSYM_GENERATED_DIR "${CMAKE_CURRENT_SOURCE_DIR}/../generated"
    CACHE PATH "folder with the files written by `hqsym generate`")
option(HQSYM_BUILD_SHARED "shared libraries (used by the Python bindings)" ${HQSYM_TOP_LEVEL})
option(HQSYM_BUILD_TESTS "C tests of the runtime" ${HQSYM_TOP_LEVEL})
option(HQSYM_BUILD_EXAMPLES "the firmware-style SITL loop example" ${HQSYM_TOP_LEVEL})
option(HQSYM_SANITIZE "build with -fsanitize=address,undefined" OFF)

if(NOT EXISTS "${HQSYM_GENERATED_DIR}/hqsym_generated.h")
  message(FATAL_ERROR "hqsym: no generated code in ${HQSYM_GENERATED_DIR}; run `hqsym generate`")
endif()

set(CMAKE_C_STANDARD 99)
set(CMAKE_C_STANDARD_REQUIRED ON)
set(CMAKE_C_EXTENSIONS OFF)

# Hand-written code: strict warnings, all errors.
set(HQSYM_WARNINGS -Wall -Wextra -Werror -pedantic -Wshadow -Wdouble-promotion)
# Generated code: the same flags; the only relaxation it may ever get is -Wno-unused-parameter
# (it needs none today: the generator emits no unused entry points or parameters).
set(HQSYM_GENERATED_WARNINGS ${HQSYM_WARNINGS} -Wno-unused-parameter)

set(HQSYM_GENERATED_NAMES hqsym_control_law hqsym_jump_test hqsym_diagnostics hqsym_plant_step)

function(hqsym_add_variant suffix real_define)
  set(gen_sources "")
  foreach(name ${HQSYM_GENERATED_NAMES})
    list(APPEND gen_sources "${HQSYM_GENERATED_DIR}/${name}${suffix}.c")
  endforeach()
  set_source_files_properties(${gen_sources} PROPERTIES COMPILE_OPTIONS
                              "${HQSYM_GENERATED_WARNINGS}")
  set(sources src/hqsym.c baselines/lee.c ${gen_sources})
  set(kinds static)
  if(HQSYM_BUILD_SHARED)
    list(APPEND kinds shared)
  endif()
  foreach(kind ${kinds})
    if(kind STREQUAL "static")
      set(target hqsym_runtime${suffix})
      add_library(${target} STATIC ${sources})
    else()
      set(target hqsym_runtime${suffix}_shared)
      add_library(${target} SHARED ${sources})
      set_target_properties(${target} PROPERTIES OUTPUT_NAME hqsym${suffix})
    endif()
    target_include_directories(${target} PUBLIC
      $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include>
      $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/baselines>
      $<BUILD_INTERFACE:${HQSYM_GENERATED_DIR}>)
    target_compile_options(${target} PRIVATE $<$<COMPILE_LANGUAGE:C>:${HQSYM_WARNINGS}>)
    if(real_define)
      target_compile_definitions(${target} PUBLIC ${real_define})
    endif()
    set_target_properties(${target} PROPERTIES POSITION_INDEPENDENT_CODE ON)
    if(NOT CMAKE_C_COMPILER_ID STREQUAL "MSVC" AND NOT CMAKE_SYSTEM_NAME STREQUAL "Generic")
      target_link_libraries(${target} PUBLIC m)
    endif()
    if(HQSYM_SANITIZE)
      target_compile_options(${target} PUBLIC -fsanitize=address,undefined
                             -fno-sanitize-recover=all -fno-omit-frame-pointer)
      target_link_options(${target} PUBLIC -fsanitize=address,undefined)
    endif()
  endforeach()
endfunction()

hqsym_add_variant("" "")
hqsym_add_variant("_f32" "HQSYM_FLOAT32")
add_library(hqsym::runtime ALIAS hqsym_runtime)
add_library(hqsym::runtime_f32 ALIAS hqsym_runtime_f32)

if(HQSYM_BUILD_TESTS)
  enable_testing()
  foreach(suffix "" "_f32")
    add_executable(hqsym_test_runtime${suffix} tests/test_runtime.c)
    target_link_libraries(hqsym_test_runtime${suffix} PRIVATE hqsym_runtime${suffix})
    target_compile_options(hqsym_test_runtime${suffix} PRIVATE ${HQSYM_WARNINGS})
    add_test(NAME runtime${suffix} COMMAND hqsym_test_runtime${suffix})
  endforeach()
endif()

if(HQSYM_BUILD_EXAMPLES)
  foreach(suffix "" "_f32")
    add_executable(hqsym_sitl_loop${suffix} examples/sitl_loop.c)
    target_link_libraries(hqsym_sitl_loop${suffix} PRIVATE hqsym_runtime${suffix})
    target_compile_options(hqsym_sitl_loop${suffix} PRIVATE -Wall -Wextra -Werror -pedantic)
  endforeach()
endif()
