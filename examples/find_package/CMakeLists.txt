# A user project consuming the installed crane-hinf library through CMake:
#   cmake -S examples/find_package -B build/user -DCMAKE_PREFIX_PATH=<install prefix>
#   cmake --build build/user && build/user/one_step
cmake_minimum_required(VERSION 3.16)
project(crane_hinf_user LANGUAGES C)
find_package(crane_hinf 0.1 REQUIRED)
add_executable(one_step ../one_step.c)
target_link_libraries(one_step PRIVATE crane_hinf::crane_hinf)
