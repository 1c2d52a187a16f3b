# hqsym_add_design(DIR [OUT_PREFIX var] [SHARED ON|OFF] [SANITIZE ON|OFF] [INSTALL ON|OFF])
#
# Builds the folder that `hqsym generate --design FILE --out DIR` wrote into one static library per
# precision the design emits: <prefix>_runtime (double) and <prefix>_runtime_f32 (float32), with
# the aliases <prefix>::runtime and <prefix>::runtime_f32. The runtime is compiled with the
# design's own names, so several designs link into one program. Call it once per design.
# INSTALL ON adds install rules and an exported package: find_package(<prefix>) then gives the
# same <prefix>::runtime and <prefix>::runtime_f32 targets.
#
# Flags set on the targets, because the runtime's promises rest on them (PRIVATE: they apply to
# the runtime's own code, after the caller's CMAKE_C_FLAGS, so a firmware's -ffast-math cannot
# reach it): -ffp-contract=off (no fused multiply-add: the M4F build is bit-identical to the host
# float32 build), -fno-fast-math (the law is evaluated as generated) and -fno-math-errno (the
# runtime never reads errno: sqrt becomes one instruction, VSQRT on the M4F). Static libraries
# are never position-independent (no -fPIC in firmware).
include_guard(GLOBAL)

set(HQSYM_WARNINGS -Wall -Wextra -Werror -pedantic -Wshadow -Wdouble-promotion)
set(HQSYM_REQUIRED_FLAGS -ffp-contract=off -fno-fast-math -fno-math-errno)
set(HQSYM_CMAKE_DIR "${CMAKE_CURRENT_LIST_DIR}")

function(hqsym_add_design dir)
  cmake_parse_arguments(ARG "" "OUT_PREFIX;SHARED;SANITIZE;INSTALL" "" ${ARGN})
  get_filename_component(dir "${dir}" ABSOLUTE)
  file(GLOB manifests "${dir}/*_sources.cmake")
  list(LENGTH manifests n)
  if(NOT n EQUAL 1)
    message(FATAL_ERROR "hqsym: ${dir} holds ${n} *_sources.cmake manifests, expected exactly one "
                        "(run `hqsym generate --design FILE --out ${dir}`)")
  endif()
  include("${manifests}")
  set(prefix "${HQSYM_DESIGN_PREFIX}")
  string(TOUPPER "${prefix}" upper)
  foreach(precision ${HQSYM_DESIGN_PRECISIONS})
    if(precision STREQUAL "float32")
      set(suffix "_f32")
    else()
      set(suffix "")
    endif()
    set(sources "")
    foreach(f ${HQSYM_DESIGN_SOURCES_${precision}})
      if(NOT EXISTS "${dir}/${f}")
        message(FATAL_ERROR "hqsym: ${dir}/${f} is missing; regenerate the folder")
      endif()
      list(APPEND sources "${dir}/${f}")
    endforeach()
    set(kinds static)
    if(ARG_SHARED)
      list(APPEND kinds shared)
    endif()
    foreach(kind ${kinds})
      if(kind STREQUAL "static")
        set(target ${prefix}_runtime${suffix})
        add_library(${target} STATIC ${sources})
        add_library(${prefix}::runtime${suffix} ALIAS ${target})
        set_target_properties(${target} PROPERTIES POSITION_INDEPENDENT_CODE OFF
                                                   EXPORT_NAME runtime${suffix})
      else()
        set(target ${prefix}_runtime${suffix}_shared)
        add_library(${target} SHARED ${sources})
        set_target_properties(${target} PROPERTIES OUTPUT_NAME ${prefix}${suffix}
                                                   POSITION_INDEPENDENT_CODE ON)
      endif()
      target_include_directories(${target} PUBLIC $<BUILD_INTERFACE:${dir}>
                                                  $<INSTALL_INTERFACE:include>)
      target_compile_options(${target} PRIVATE $<$<COMPILE_LANGUAGE:C>:${HQSYM_WARNINGS}>)
      if(CMAKE_C_COMPILER_ID MATCHES "GNU|Clang")
        target_compile_options(${target} PRIVATE ${HQSYM_REQUIRED_FLAGS})
      endif()
      set_target_properties(${target} PROPERTIES C_STANDARD 99 C_STANDARD_REQUIRED ON
                                                 C_EXTENSIONS OFF)
      if(precision STREQUAL "float32")
        target_compile_definitions(${target} PUBLIC ${upper}_FLOAT32)
      endif()
      if(NOT CMAKE_C_COMPILER_ID STREQUAL "MSVC" AND NOT CMAKE_SYSTEM_NAME STREQUAL "Generic")
        target_link_libraries(${target} PUBLIC m)
      endif()
      if(ARG_SANITIZE)
        target_compile_options(${target} PUBLIC -fsanitize=address,undefined
                               -fno-sanitize-recover=all -fno-omit-frame-pointer)
        target_link_options(${target} PUBLIC -fsanitize=address,undefined)
      endif()
    endforeach()
  endforeach()
  message(STATUS "hqsym: design ${prefix} (${HQSYM_DESIGN_HASH}) from ${dir}: "
                 "${HQSYM_DESIGN_PRECISIONS}")
  if(ARG_INSTALL)
    include(GNUInstallDirs)
    include(CMakePackageConfigHelpers)
    set(targets "")
    foreach(precision ${HQSYM_DESIGN_PRECISIONS})
      if(precision STREQUAL "float32")
        list(APPEND targets ${prefix}_runtime_f32)
      else()
        list(APPEND targets ${prefix}_runtime)
      endif()
    endforeach()
    install(TARGETS ${targets} EXPORT ${prefix}Targets
            ARCHIVE DESTINATION ${CMAKE_INSTALL_LIBDIR}
            INCLUDES DESTINATION ${CMAKE_INSTALL_INCLUDEDIR})
    file(GLOB headers "${dir}/${prefix}_*.h")
    install(FILES ${headers} DESTINATION ${CMAKE_INSTALL_INCLUDEDIR})
    set(cmake_dir ${CMAKE_INSTALL_LIBDIR}/cmake/${prefix})
    install(EXPORT ${prefix}Targets NAMESPACE ${prefix}:: DESTINATION ${cmake_dir})
    set(HQSYM_PACKAGE_PREFIX ${prefix})
    configure_package_config_file("${HQSYM_CMAKE_DIR}/hqsymConfig.cmake.in"
                                  "${CMAKE_CURRENT_BINARY_DIR}/${prefix}Config.cmake"
                                  INSTALL_DESTINATION ${cmake_dir})
    write_basic_package_version_file("${CMAKE_CURRENT_BINARY_DIR}/${prefix}ConfigVersion.cmake"
                                     VERSION ${PROJECT_VERSION} COMPATIBILITY SameMajorVersion)
    install(FILES "${CMAKE_CURRENT_BINARY_DIR}/${prefix}Config.cmake"
                  "${CMAKE_CURRENT_BINARY_DIR}/${prefix}ConfigVersion.cmake"
            DESTINATION ${cmake_dir})
  endif()
  if(ARG_OUT_PREFIX)
    set(${ARG_OUT_PREFIX} "${prefix}" PARENT_SCOPE)
    set(${ARG_OUT_PREFIX}_PRECISIONS "${HQSYM_DESIGN_PRECISIONS}" PARENT_SCOPE)
  endif()
endfunction()
