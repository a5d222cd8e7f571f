# A downstream project: checks that an installed meshcvd is found with find_package and links.
cmake_minimum_required(VERSION 3.20)
project(meshcvd_consumer LANGUAGES CXX)
find_package(meshcvd REQUIRED)
add_executable(consumer main.cpp)
target_link_libraries(consumer PRIVATE meshcvd::meshcvd)
