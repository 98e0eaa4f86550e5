# Runs the carpus pytest suite for CTest (python/CMakeLists.txt, test Python.pytest):
#   cmake -DPYTHON=... -DMODULE_DIR=... -DTESTS_DIR=... -DREFERENCE=... -DSOURCE_DIR=... [-DPRELOAD=...] [-DCLI=...]
#         -P run_pytest.cmake
# The built module's folder goes first on PYTHONPATH; nothing is written into the source tree.
# pytest exit codes: 0 passed; 5 = no tests collected, which means the test folder or the command is
# misconfigured, so it fails here with a message instead of passing silently; anything else fails.
foreach(var PYTHON MODULE_DIR TESTS_DIR REFERENCE SOURCE_DIR)
  if(NOT DEFINED ${var} OR "${${var}}" STREQUAL "")
    message(FATAL_ERROR "run_pytest.cmake: -D${var}=... is required")
  endif()
endforeach()
if(NOT EXISTS "${MODULE_DIR}")
  message(FATAL_ERROR "run_pytest.cmake: module folder ${MODULE_DIR} does not exist (build carpus_python first)")
endif()

set(env
  "PYTHONPATH=${MODULE_DIR}"
  "PYTHONDONTWRITEBYTECODE=1"
  "PYTHONNOUSERSITE=1"
  "CARPUS_PYTHON_REFERENCE=${REFERENCE}"
  "CARPUS_SOURCE_DIR=${SOURCE_DIR}"
  "CARPUS_PYTHON_MODULE_DIR=${MODULE_DIR}")
# The carpus CLI (for the tests comparing with `carpus analyze`); empty when apps are not built.
if(CLI)
  list(APPEND env "CARPUS_CLI=${CLI}")
endif()
if(PRELOAD)
  list(APPEND env "LD_PRELOAD=${PRELOAD}" "ASAN_OPTIONS=detect_leaks=0")
endif()

execute_process(
  COMMAND ${CMAKE_COMMAND} -E env ${env}
          "${PYTHON}" -m pytest -p no:cacheprovider -q -ra --strict-markers "${TESTS_DIR}"
  WORKING_DIRECTORY "${TESTS_DIR}"
  RESULT_VARIABLE status)

if(status EQUAL 5)
  message(FATAL_ERROR "pytest collected no tests from ${TESTS_DIR}: configuration error "
                      "(wrong folder, or test files not named test_*.py)")
elseif(NOT status EQUAL 0)
  message(FATAL_ERROR "pytest failed (exit status ${status})")
endif()
