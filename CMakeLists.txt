cmake_minimum_required(VERSION 3.20)
project(carpus VERSION 0.1.0 LANGUAGES CXX)

# carpus: smooth manifold surfaces of wrist bones, their fit, kinematics and joint-space analysis.
# One library per folder; the links below encode the layer rule (docs/architecture.md):
#   surface <- fit, kinematics <- analysis <- cohort (also uses fit) <- apps

if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()
set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_POSITION_INDEPENDENT_CODE ON)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)

option(CARPUS_BUILD_TESTS "Build the GoogleTest suite" ON)
option(CARPUS_BUILD_BENCH "Build the Google Benchmark programs" ON)
option(CARPUS_BUILD_APPS "Build the carpus command-line tool" ON)
option(CARPUS_BUILD_PYTHON "Build the Python bindings" ON)
option(CARPUS_SANITIZE "Build with AddressSanitizer and UndefinedBehaviorSanitizer" OFF)
option(CARPUS_BUILD_FUZZERS "Build the libFuzzer targets in fuzz/ (clang; see scripts/fuzz.sh)" OFF)

include(GNUInstallDirs)
include(CMakePackageConfigHelpers)

find_package(Eigen3 3.3 REQUIRED NO_MODULE)
find_package(embree 3 REQUIRED)
find_package(TBB REQUIRED)
find_package(nlohmann_json 3 REQUIRED)

set(CARPUS_WARNINGS -Wall -Wextra -Wpedantic -Wshadow -Wconversion -Wno-sign-conversion)
if(CARPUS_SANITIZE)
  add_compile_options(-fsanitize=address,undefined -fno-omit-frame-pointer -fno-sanitize-recover=undefined)
  add_link_options(-fsanitize=address,undefined)
endif()

# carpus_add_library(NAME <folder> ...): a library carpus::<folder> from <folder>/src/*.cpp with
# public headers in <folder>/include/carpus/<folder>/.
function(carpus_add_library name)
  cmake_parse_arguments(ARG "" "" "PUBLIC_LINKS;PRIVATE_LINKS" ${ARGN})
  file(GLOB sources CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/${name}/src/*.cpp)
  add_library(carpus_${name} ${sources})
  add_library(carpus::${name} ALIAS carpus_${name})
  set_target_properties(carpus_${name} PROPERTIES EXPORT_NAME ${name} OUTPUT_NAME carpus_${name})
  target_include_directories(carpus_${name} PUBLIC
    $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/${name}/include>
    $<INSTALL_INTERFACE:${CMAKE_INSTALL_INCLUDEDIR}>
    PRIVATE ${CMAKE_CURRENT_SOURCE_DIR}/${name}/src)
  # Complex arithmetic without the C99 inf/nan recovery calls (__muldc3): our complex numbers are
  # finite chart coordinates, and the recovery path costs more than the evaluation itself.
  # errno is never read, so sqrt and friends can stay inline instructions.
  target_compile_options(carpus_${name} PRIVATE ${CARPUS_WARNINGS} $<$<CXX_COMPILER_ID:GNU>:-fcx-limited-range> -fno-math-errno)
  target_link_libraries(carpus_${name} PUBLIC ${ARG_PUBLIC_LINKS} PRIVATE ${ARG_PRIVATE_LINKS})
  if(CARPUS_SANITIZE)
    # An installed sanitized package makes its consumers sanitized too: Eigen allocates differently
    # under ASan, so a plain consumer would free the library's Eigen memory with the wrong function.
    target_compile_options(carpus_${name} INTERFACE $<INSTALL_INTERFACE:-fsanitize=address>
      $<INSTALL_INTERFACE:-fsanitize=undefined> $<INSTALL_INTERFACE:-fno-omit-frame-pointer>)
    target_link_options(carpus_${name} INTERFACE $<INSTALL_INTERFACE:-fsanitize=address>
      $<INSTALL_INTERFACE:-fsanitize=undefined>)
  endif()
  install(TARGETS carpus_${name} EXPORT carpusTargets
    ARCHIVE DESTINATION ${CMAKE_INSTALL_LIBDIR} LIBRARY DESTINATION ${CMAKE_INSTALL_LIBDIR})
  install(DIRECTORY ${CMAKE_CURRENT_SOURCE_DIR}/${name}/include/carpus DESTINATION ${CMAKE_INSTALL_INCLUDEDIR})
endfunction()

carpus_add_library(surface PUBLIC_LINKS Eigen3::Eigen PRIVATE_LINKS embree TBB::tbb)
# Later layers join when their folder has sources; the links are the layer rule.
macro(carpus_optional_layer name)
  file(GLOB _layer_sources ${CMAKE_CURRENT_SOURCE_DIR}/${name}/src/*.cpp)
  if(_layer_sources)
    carpus_add_library(${name} ${ARGN})
  endif()
endmacro()
carpus_optional_layer(kinematics PUBLIC_LINKS carpus::surface PRIVATE_LINKS TBB::tbb nlohmann_json::nlohmann_json)
carpus_optional_layer(fit PUBLIC_LINKS carpus::surface PRIVATE_LINKS TBB::tbb)
# CHOLMOD (libsuitesparse-dev, installed by scripts/setup.sh): the fit's supernodal Cholesky. Without
# it the fit falls back to Eigen's simplicial LDLT (same results to rounding, 2-3x slower at level 3).
find_path(CARPUS_CHOLMOD_INCLUDE_DIR cholmod.h PATH_SUFFIXES suitesparse)
find_library(CARPUS_CHOLMOD_LIBRARY cholmod)
if(TARGET carpus_fit AND CARPUS_CHOLMOD_INCLUDE_DIR AND CARPUS_CHOLMOD_LIBRARY AND NOT CARPUS_NO_CHOLMOD)
  target_compile_definitions(carpus_fit PRIVATE CARPUS_HAVE_CHOLMOD)
  target_include_directories(carpus_fit PRIVATE ${CARPUS_CHOLMOD_INCLUDE_DIR})
  target_link_libraries(carpus_fit PRIVATE ${CARPUS_CHOLMOD_LIBRARY})
  message(STATUS "carpus: fit uses CHOLMOD (${CARPUS_CHOLMOD_LIBRARY})")
else()
  message(STATUS "carpus: CHOLMOD not found or disabled; the fit uses Eigen's simplicial LDLT")
endif()
if(TARGET carpus_kinematics)
  carpus_optional_layer(analysis PUBLIC_LINKS carpus::surface carpus::kinematics PRIVATE_LINKS TBB::tbb nlohmann_json::nlohmann_json)
endif()
if(TARGET carpus_analysis AND TARGET carpus_fit)
  carpus_optional_layer(cohort PUBLIC_LINKS carpus::fit carpus::kinematics carpus::analysis PRIVATE_LINKS TBB::tbb nlohmann_json::nlohmann_json)
endif()

if(CARPUS_BUILD_APPS)
  add_subdirectory(apps)
endif()
if(CARPUS_BUILD_FUZZERS)
  add_subdirectory(fuzz)
endif()
if(CARPUS_BUILD_TESTS)
  enable_testing()
  add_subdirectory(tests)
endif()
if(CARPUS_BUILD_BENCH)
  find_package(benchmark QUIET)
  if(benchmark_FOUND)
    add_subdirectory(bench)
  endif()
endif()
if(CARPUS_BUILD_PYTHON)  # after tests/: registers its pytest run with CTest; skipped without pybind11
  add_subdirectory(python)
endif()

install(DIRECTORY data/generators DESTINATION ${CMAKE_INSTALL_DATADIR}/carpus)
install(EXPORT carpusTargets NAMESPACE carpus:: DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/carpus)
configure_package_config_file(cmake/carpusConfig.cmake.in ${CMAKE_CURRENT_BINARY_DIR}/carpusConfig.cmake
  INSTALL_DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/carpus)
write_basic_package_version_file(${CMAKE_CURRENT_BINARY_DIR}/carpusConfigVersion.cmake COMPATIBILITY SameMajorVersion)
install(FILES ${CMAKE_CURRENT_BINARY_DIR}/carpusConfig.cmake ${CMAKE_CURRENT_BINARY_DIR}/carpusConfigVersion.cmake
  DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/carpus)
