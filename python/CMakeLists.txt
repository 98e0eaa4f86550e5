# carpus Python bindings: the pybind11 extension module `carpus` (python/src), its pytest suite
# (python/tests, registered with CTest) and a tiny C++ program the tests compare against.
# Included from the root CMakeLists.txt when CARPUS_BUILD_PYTHON is ON; skipped with a message when
# Python or pybind11 is missing. The interpreter is Debian's /usr/bin/python3 by default (the one that
# sees python3-numpy, python3-pytest and pybind11-dev), never whatever `python3` is first on PATH.

set(CARPUS_PYTHON_EXECUTABLE "/usr/bin/python3" CACHE FILEPATH
  "Python interpreter the bindings are built for and tested with (needs numpy and pytest)")
if(NOT EXISTS "${CARPUS_PYTHON_EXECUTABLE}")
  message(STATUS "carpus: ${CARPUS_PYTHON_EXECUTABLE} not found; Python bindings not built")
  return()
endif()
set(Python3_EXECUTABLE "${CARPUS_PYTHON_EXECUTABLE}")
set(PYTHON_EXECUTABLE "${CARPUS_PYTHON_EXECUTABLE}")
find_package(Python3 COMPONENTS Interpreter Development.Module QUIET)
if(NOT Python3_FOUND)
  message(STATUS "carpus: Python 3 development files not found for ${CARPUS_PYTHON_EXECUTABLE}; "
                 "Python bindings not built (install python3-dev)")
  return()
endif()
find_package(pybind11 CONFIG QUIET)
if(NOT pybind11_FOUND)
  message(STATUS "carpus: pybind11 not found; Python bindings not built (install pybind11-dev)")
  return()
endif()
message(STATUS "carpus: Python bindings for ${Python3_EXECUTABLE} (${Python3_VERSION}), pybind11 ${pybind11_VERSION}")

set(sources src/module.cpp src/surface.cpp)
set(links carpus::surface)
if(TARGET carpus::kinematics)
  list(APPEND sources src/kinematics.cpp src/registration.cpp)
  list(APPEND links carpus::kinematics)
endif()
if(TARGET carpus::fit)
  list(APPEND sources src/fit.cpp)
  list(APPEND links carpus::fit)
endif()
if(TARGET carpus::analysis)
  list(APPEND sources src/analysis.cpp)
  list(APPEND links carpus::analysis)
endif()
if(TARGET carpus::cohort)
  list(APPEND sources src/cohort.cpp)
  list(APPEND links carpus::cohort)
  # The Dask runner is Python (src/cohort_dask.py), embedded in the module as a string and executed
  # into carpus.cohort at import.
  file(READ ${CMAKE_CURRENT_SOURCE_DIR}/src/cohort_dask.py CARPUS_COHORT_DASK_SOURCE)
  file(CONFIGURE OUTPUT ${CMAKE_CURRENT_BINARY_DIR}/generated/cohort_dask_source.h
    CONTENT "// Generated from python/src/cohort_dask.py by python/CMakeLists.txt; do not edit.\n#pragma once\nstatic const char* const kCohortDaskSource = R\"carpus_py(@CARPUS_COHORT_DASK_SOURCE@)carpus_py\";\n"
    @ONLY)
  set_property(DIRECTORY APPEND PROPERTY CMAKE_CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/src/cohort_dask.py)
endif()
# NO_EXTRAS: no LTO / strip (quicker builds on shared machines); symbols stay hidden.
pybind11_add_module(carpus_python MODULE NO_EXTRAS ${sources})
set_target_properties(carpus_python PROPERTIES OUTPUT_NAME carpus
  LIBRARY_OUTPUT_DIRECTORY "${CMAKE_CURRENT_BINARY_DIR}/module")
target_link_libraries(carpus_python PRIVATE ${links})
target_compile_definitions(carpus_python PRIVATE CARPUS_VERSION="${PROJECT_VERSION}"
  $<$<TARGET_EXISTS:carpus::kinematics>:CARPUS_PYTHON_KINEMATICS=1>
  $<$<TARGET_EXISTS:carpus::fit>:CARPUS_PYTHON_FIT=1>
  $<$<TARGET_EXISTS:carpus::analysis>:CARPUS_PYTHON_ANALYSIS=1>
  $<$<TARGET_EXISTS:carpus::cohort>:CARPUS_PYTHON_COHORT=1>)
target_include_directories(carpus_python PRIVATE ${CMAKE_CURRENT_BINARY_DIR}/generated)
target_compile_options(carpus_python PRIVATE -Wall -Wextra -Wpedantic)

# Install next to the other site packages of the prefix: lib/pythonX.Y/dist-packages on Debian
# (posix_local scheme; lib/python3/dist-packages for the /usr prefix), lib/pythonX.Y/site-packages
# elsewhere. Override with -DCARPUS_PYTHON_INSTALL_DIR=<dir relative to the prefix>.
if(NOT DEFINED CARPUS_PYTHON_INSTALL_DIR)
  execute_process(COMMAND "${Python3_EXECUTABLE}" -c "import sysconfig; print(sysconfig.get_default_scheme())"
    OUTPUT_VARIABLE _scheme OUTPUT_STRIP_TRAILING_WHITESPACE ERROR_QUIET)
  set(_pyver "python${Python3_VERSION_MAJOR}.${Python3_VERSION_MINOR}")
  if(_scheme STREQUAL "posix_local" AND CMAKE_INSTALL_PREFIX STREQUAL "/usr")
    set(CARPUS_PYTHON_INSTALL_DIR "lib/python3/dist-packages")
  elseif(_scheme STREQUAL "posix_local")
    set(CARPUS_PYTHON_INSTALL_DIR "lib/${_pyver}/dist-packages")
  else()
    set(CARPUS_PYTHON_INSTALL_DIR "lib/${_pyver}/site-packages")
  endif()
endif()
# Shared carpus libraries (BUILD_SHARED_LIBS) are found relative to the installed module.
file(RELATIVE_PATH _libdir_rel "/prefix/${CARPUS_PYTHON_INSTALL_DIR}" "/prefix/${CMAKE_INSTALL_LIBDIR}")
set_target_properties(carpus_python PROPERTIES INSTALL_RPATH "$ORIGIN/${_libdir_rel}")
install(TARGETS carpus_python LIBRARY DESTINATION "${CARPUS_PYTHON_INSTALL_DIR}")

if(NOT CARPUS_BUILD_TESTS)
  return()
endif()

# The C++ side of the "same numbers as the C++ API" tests: prints quantities the pytest suite
# recomputes through the bindings.
add_executable(carpus_python_reference tests/cpp_reference.cpp)
target_link_libraries(carpus_python_reference PRIVATE carpus::surface)
target_compile_options(carpus_python_reference PRIVATE ${CARPUS_WARNINGS})

# pytest under CTest, with the interpreter above, the freshly built module first on PYTHONPATH and
# nothing written into the source tree (no .pytest_cache, no __pycache__). run_pytest.cmake turns
# pytest's exit code 5 (no tests collected) into a configuration error.
set(_sanitizer_preload "")
if(CARPUS_SANITIZE AND CMAKE_CXX_COMPILER_ID STREQUAL "GNU")
  # An instrumented module in an uninstrumented interpreter needs the sanitizer runtimes preloaded.
  execute_process(COMMAND ${CMAKE_CXX_COMPILER} -print-file-name=libasan.so OUTPUT_VARIABLE _asan OUTPUT_STRIP_TRAILING_WHITESPACE)
  execute_process(COMMAND ${CMAKE_CXX_COMPILER} -print-file-name=libubsan.so OUTPUT_VARIABLE _ubsan OUTPUT_STRIP_TRAILING_WHITESPACE)
  set(_sanitizer_preload "${_asan}:${_ubsan}")
endif()
# The carpus CLI, for the tests that compare with `carpus analyze` (skipped when it is not built).
set(_cli_arg "")
if(TARGET carpus)
  set(_cli_arg "-DCLI=$<TARGET_FILE:carpus>")
endif()
add_test(NAME Python.pytest
  COMMAND ${CMAKE_COMMAND}
    -DPYTHON=${Python3_EXECUTABLE}
    -DMODULE_DIR=$<TARGET_FILE_DIR:carpus_python>
    -DTESTS_DIR=${CMAKE_CURRENT_SOURCE_DIR}/tests
    -DREFERENCE=$<TARGET_FILE:carpus_python_reference>
    -DSOURCE_DIR=${PROJECT_SOURCE_DIR}
    -DPRELOAD=${_sanitizer_preload}
    ${_cli_arg}
    -P ${CMAKE_CURRENT_SOURCE_DIR}/tests/run_pytest.cmake)
set_tests_properties(Python.pytest PROPERTIES TIMEOUT 600)
