# Build against the libtorch inside the torch wheel:
#   cmake -S examples/cpp -B build/cpp -DCMAKE_BUILD_TYPE=Release \
#         -DCMAKE_PREFIX_PATH="$(python -c 'import torch; print(torch.utils.cmake_prefix_path)')"
#   cmake --build build/cpp -j2
cmake_minimum_required(VERSION 3.18)
project(deltacl_stream_controller LANGUAGES CXX)

if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release)
endif()

find_package(Torch REQUIRED)

add_executable(stream_controller stream_controller.cpp)
# TORCH_CXX_FLAGS carries the wheel's libstdc++ ABI flag (also attached to the torch target).
target_compile_options(stream_controller PRIVATE ${TORCH_CXX_FLAGS})
target_link_libraries(stream_controller PRIVATE "${TORCH_LIBRARIES}")
set_target_properties(stream_controller PROPERTIES CXX_STANDARD 17 CXX_STANDARD_REQUIRED ON)

# The AOTInductor package (python -m deltacl.export --format aoti): torch::inductor::AOTIModelPackageLoader.
add_executable(stream_aoti stream_aoti.cpp)
target_compile_options(stream_aoti PRIVATE ${TORCH_CXX_FLAGS})
target_link_libraries(stream_aoti PRIVATE "${TORCH_LIBRARIES}")
set_target_properties(stream_aoti PROPERTIES CXX_STANDARD 17 CXX_STANDARD_REQUIRED ON)
