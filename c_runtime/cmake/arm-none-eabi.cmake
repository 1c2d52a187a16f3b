# CMake toolchain file: bare-metal Cortex-M4F (single-precision FPU, hard float ABI).
#   cmake -S c_runtime --preset m4f && cmake --build build-m4f   # libhqsym_runtime_f32.a
# or, without presets (CMake resolves a relative toolchain path against the build folder, so give
# an absolute one):
#   cmake -S c_runtime -B build-m4f -DCMAKE_TOOLCHAIN_FILE="$PWD/c_runtime/cmake/arm-none-eabi.cmake"
set(CMAKE_SYSTEM_NAME Generic)
set(CMAKE_SYSTEM_PROCESSOR arm)
set(CMAKE_C_COMPILER arm-none-eabi-gcc)
set(CMAKE_TRY_COMPILE_TARGET_TYPE STATIC_LIBRARY)
set(HQSYM_M4_FLAGS "-mcpu=cortex-m4 -mthumb -mfloat-abi=hard -mfpu=fpv4-sp-d16")
set(CMAKE_C_FLAGS_INIT "${HQSYM_M4_FLAGS} -ffunction-sections -fdata-sections")
# Release on the M4F is -O2 (what `hqsym embedded` measures), not CMake's -O3 (a cache entry:
# CMake appends its own defaults to *_INIT)
set(CMAKE_C_FLAGS_RELEASE "-O2 -DNDEBUG" CACHE STRING "C flags of the Release build (M4F: -O2)")
set(CMAKE_EXE_LINKER_FLAGS_INIT "${HQSYM_M4_FLAGS} -Wl,--gc-sections --specs=nano.specs --specs=nosys.specs")
set(CMAKE_FIND_ROOT_PATH_MODE_PROGRAM NEVER)
set(CMAKE_FIND_ROOT_PATH_MODE_LIBRARY ONLY)
set(CMAKE_FIND_ROOT_PATH_MODE_INCLUDE ONLY)
