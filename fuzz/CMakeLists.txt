# libFuzzer targets, one per parser (docs/reliability.md). Configured by scripts/fuzz.sh in its own
# build folder with clang, the whole project instrumented with
# -fsanitize=fuzzer-no-link,address,undefined; each target here links -fsanitize=fuzzer.
if(NOT CMAKE_CXX_COMPILER_ID MATCHES "Clang")
  message(FATAL_ERROR "CARPUS_BUILD_FUZZERS needs clang (libFuzzer): configure with "
                      "-DCMAKE_CXX_COMPILER=clang++-14, or run scripts/fuzz.sh")
endif()

# carpus_add_fuzzer(NAME source LINKS ... DEFINES ...)
function(carpus_add_fuzzer name source)
  cmake_parse_arguments(ARG "" "" "LINKS;DEFINES;SOURCES;INCLUDES" ${ARGN})
  add_executable(${name} ${source} ${ARG_SOURCES})
  target_include_directories(${name} PRIVATE ${CMAKE_CURRENT_SOURCE_DIR} ${ARG_INCLUDES})
  target_compile_definitions(${name} PRIVATE ${ARG_DEFINES})
  target_compile_options(${name} PRIVATE -fsanitize=fuzzer,address,undefined)
  target_link_options(${name} PRIVATE -fsanitize=fuzzer,address,undefined)
  target_link_libraries(${name} PRIVATE ${ARG_LINKS})
  set_property(GLOBAL APPEND PROPERTY CARPUS_FUZZERS ${name})
endfunction()

foreach(format obj off ply stl vtk iv wrl)
  carpus_add_fuzzer(fuzz_mesh_${format} fuzz_mesh.cpp LINKS carpus::surface
    DEFINES CARPUS_FUZZ_MESH_NAME="fuzz.${format}")
endforeach()
carpus_add_fuzzer(fuzz_polyhedron fuzz_polyhedron.cpp LINKS carpus::surface)
carpus_add_fuzzer(fuzz_point_cloud fuzz_point_cloud.cpp LINKS carpus::surface)
carpus_add_fuzzer(fuzz_surface_file fuzz_surface_file.cpp LINKS carpus::surface)
if(TARGET carpus::kinematics)
  carpus_add_fuzzer(fuzz_pose_json fuzz_pose.cpp LINKS carpus::kinematics DEFINES CARPUS_FUZZ_POSE=1)
  carpus_add_fuzzer(fuzz_pose_csv fuzz_pose.cpp LINKS carpus::kinematics DEFINES CARPUS_FUZZ_POSE=2)
  carpus_add_fuzzer(fuzz_motion fuzz_pose.cpp LINKS carpus::kinematics DEFINES CARPUS_FUZZ_POSE=3)
endif()
if(TARGET carpus::analysis AND EXISTS ${PROJECT_SOURCE_DIR}/analysis/include/carpus/analysis/scene.h
   AND EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/fuzz_scene.cpp)
  carpus_add_fuzzer(fuzz_scene fuzz_scene.cpp LINKS carpus::analysis)
endif()

if(TARGET carpus::cohort)
  carpus_add_fuzzer(fuzz_cohort fuzz_cohort.cpp LINKS carpus::cohort)
endif()

# The command line: every apps/*.cpp but main.cpp (the commands register themselves statically).
file(GLOB cli_sources ${PROJECT_SOURCE_DIR}/apps/*.cpp)
list(FILTER cli_sources EXCLUDE REGEX "/main\\.cpp$")
if(cli_sources)
  find_package(CLI11 CONFIG REQUIRED)
  set(cli_links carpus::surface CLI11::CLI11 nlohmann_json::nlohmann_json)
  foreach(layer fit kinematics analysis cohort)
    if(TARGET carpus::${layer})
      list(APPEND cli_links carpus::${layer})
    endif()
  endforeach()
  carpus_add_fuzzer(fuzz_cli fuzz_cli.cpp SOURCES ${cli_sources} LINKS ${cli_links}
    INCLUDES ${PROJECT_SOURCE_DIR}/apps
    DEFINES CARPUS_VERSION="${PROJECT_VERSION}" CARPUS_DATA_DIR="${PROJECT_SOURCE_DIR}/data"
            CARPUS_INSTALLED_DATA_DIR="${CMAKE_INSTALL_FULL_DATADIR}/carpus")
endif()

get_property(all_fuzzers GLOBAL PROPERTY CARPUS_FUZZERS)
add_custom_target(fuzzers DEPENDS ${all_fuzzers})
