# Host (or cross) build of the compasscal runtime. The coefficient table is generated at build time from the
# installed coefficient packages by tools/gen_coefficients.py (Python with compasscal installed): never committed.
#   cmake -S runtime -B runtime/build -DPython3_EXECUTABLE=$PWD/.venv/bin/python && cmake --build runtime/build
cmake_minimum_required(VERSION 3.13)
project(compasscal_rt C)
set(CMAKE_C_STANDARD 99)
set(CMAKE_C_STANDARD_REQUIRED ON)
set(CMAKE_C_EXTENSIONS OFF)
option(CC_WITH_IGRF "also generate IGRF-14 (epochs from CC_IGRF_FROM)" ON)
set(CC_IGRF_FROM 2015 CACHE STRING "first IGRF-14 epoch in the table")
find_package(Python3 REQUIRED COMPONENTS Interpreter)

set(CC_TABLE ${CMAKE_CURRENT_BINARY_DIR}/cc_coefficients.c)
set(CC_GEN_ARGS -o ${CC_TABLE})
if(CC_WITH_IGRF)
  list(APPEND CC_GEN_ARGS --igrf-from ${CC_IGRF_FROM})
endif()
add_custom_command(OUTPUT ${CC_TABLE}
  COMMAND ${Python3_EXECUTABLE} ${CMAKE_CURRENT_SOURCE_DIR}/tools/gen_coefficients.py ${CC_GEN_ARGS}
  DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/tools/gen_coefficients.py
  COMMENT "Generating the WMM2025/IGRF-14 coefficient table from the installed packages")

add_library(compasscal_rt src/cc_apply.c src/cc_heading.c src/cc_geomag.c src/cc_calib.c src/cc_solve.c src/cc_judge.c
            src/cc_buffer.c src/cc_noise.c src/cc_lines.c ${CC_TABLE})
target_include_directories(compasscal_rt PUBLIC src)
target_compile_options(compasscal_rt PRIVATE -Wall -Wextra -Werror -pedantic -Wdouble-promotion)
find_library(CC_LIBM m)
if(CC_LIBM)
  target_link_libraries(compasscal_rt PUBLIC ${CC_LIBM})
endif()

add_executable(cc_runner test/runner.c)
target_compile_definitions(cc_runner PRIVATE $<$<BOOL:${CC_WITH_IGRF}>:CC_RUNNER_IGRF>)
target_compile_options(cc_runner PRIVATE -Wall -Wextra -Werror -pedantic -Wdouble-promotion)
target_link_libraries(cc_runner compasscal_rt)
