# One GoogleTest executable per layer folder: tests/<layer>/*_test.cpp -> carpus_<layer>_tests.
find_package(GTest REQUIRED)
include(GoogleTest)

get_filename_component(CARPUS_SHARED_DATA_DIR "${PROJECT_SOURCE_DIR}/../shared/data" ABSOLUTE)

foreach(layer surface fit kinematics analysis cohort apps)
  file(GLOB test_sources CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/${layer}/*_test.cpp)
  list(LENGTH test_sources n_sources)
  if(n_sources EQUAL 0)
    continue()
  endif()
  if(NOT layer STREQUAL "apps" AND NOT TARGET carpus::${layer})
    continue()
  endif()
  if(layer STREQUAL "apps" AND NOT TARGET carpus)
    continue()
  endif()
  add_executable(carpus_${layer}_tests ${test_sources})
  target_include_directories(carpus_${layer}_tests PRIVATE ${CMAKE_CURRENT_SOURCE_DIR}
    ${PROJECT_SOURCE_DIR}/${layer}/src)
  target_compile_definitions(carpus_${layer}_tests PRIVATE
    CARPUS_SOURCE_DIR="${PROJECT_SOURCE_DIR}"
    CARPUS_SHARED_DATA_DIR="${CARPUS_SHARED_DATA_DIR}"
    CARPUS_BINARY_DIR="${PROJECT_BINARY_DIR}")
  if(layer STREQUAL "apps")
    target_link_libraries(carpus_${layer}_tests PRIVATE nlohmann_json::nlohmann_json Eigen3::Eigen GTest::gtest_main)
    target_compile_definitions(carpus_${layer}_tests PRIVATE CARPUS_CLI="$<TARGET_FILE:carpus>")
    add_dependencies(carpus_${layer}_tests carpus)
  else()
    target_link_libraries(carpus_${layer}_tests PRIVATE carpus::${layer} GTest::gtest_main)
  endif()
  if(layer STREQUAL "analysis" AND TARGET carpus::fit)  # fitted spheres and phantom bones as test data
    target_link_libraries(carpus_analysis_tests PRIVATE carpus::fit)
  endif()
  if(layer STREQUAL "surface")  # OpenMesh: an independent reader to cross-check the mesh I/O tests
    find_package(OpenMesh CONFIG QUIET)
    if(OpenMesh_FOUND)
      target_link_libraries(carpus_surface_tests PRIVATE OpenMeshCore)
      target_compile_definitions(carpus_surface_tests PRIVATE CARPUS_HAVE_OPENMESH=1)
    endif()
  endif()
  gtest_discover_tests(carpus_${layer}_tests DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 600)
endforeach()

# Packaging: `cmake --install` of this build into a fresh prefix, then tests/consumer built against it
# with find_package(carpus) and run; also the installed CLI and Python module (tests/consumer/run.sh).
# Needs the whole build (ctest after building all, as scripts/test.sh does).
set(consumer_env CMAKE=${CMAKE_COMMAND})
set(consumer_python "")  # run.sh then uses the build's CARPUS_PYTHON_EXECUTABLE
if(CARPUS_SANITIZE)  # instrumented libraries: link the consumer alike; no uninstrumented Python
  list(APPEND consumer_env "CARPUS_CONSUMER_CMAKE_ARGS=-DCMAKE_EXE_LINKER_FLAGS=-fsanitize=address,undefined")
  set(consumer_python none)
endif()
add_test(NAME Packaging.InstallAndConsume
  COMMAND ${CMAKE_COMMAND} -E env ${consumer_env}
    bash ${CMAKE_CURRENT_SOURCE_DIR}/consumer/run.sh ${PROJECT_BINARY_DIR} ${CMAKE_CURRENT_BINARY_DIR}/consumer
    ${CMAKE_CXX_COMPILER} ${CMAKE_GENERATOR} ${consumer_python})
set_tests_properties(Packaging.InstallAndConsume PROPERTIES TIMEOUT 900)
