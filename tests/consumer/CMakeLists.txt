# A tiny project that uses an installed carpus the way a downstream project would:
#   cmake -S tests/consumer -B <dir> -DCMAKE_PREFIX_PATH=<carpus install prefix>
# Built and run by tests/consumer/run.sh (CTest test Packaging.InstallAndConsume).
cmake_minimum_required(VERSION 3.20)
project(carpus_consumer LANGUAGES CXX)

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)

find_package(carpus REQUIRED)
message(STATUS "carpus ${carpus_VERSION} from ${carpus_DIR}")

add_executable(carpus_consumer main.cpp)
target_link_libraries(carpus_consumer PRIVATE carpus::surface carpus::kinematics)
