# A firmware-style project that uses an installed hqsym runtime through find_package:
#   cmake --install build-host --prefix "$PWD/install"
#   cmake -S c_runtime/examples/consumer -B build-consumer -DCMAKE_PREFIX_PATH="$PWD/install"
#   cmake --build build-consumer && ./build-consumer/hover && ./build-consumer/hover_f32
# For a user's design, find_package(<prefix>) gives <prefix>::runtime and <prefix>::runtime_f32.
cmake_minimum_required(VERSION 3.16)
project(hqsym_consumer LANGUAGES C)

find_package(hqsym 0.1 REQUIRED)

add_executable(hover hover.c)
target_link_libraries(hover PRIVATE hqsym::runtime)        # double
add_executable(hover_f32 hover.c)
target_link_libraries(hover_f32 PRIVATE hqsym::runtime_f32) # float32: defines HQSYM_FLOAT32
foreach(exe hover hover_f32)
  set_target_properties(${exe} PROPERTIES C_STANDARD 99 C_STANDARD_REQUIRED ON C_EXTENSIONS OFF)
  target_compile_options(${exe} PRIVATE -Wall -Wextra -Werror -pedantic)
endforeach()
