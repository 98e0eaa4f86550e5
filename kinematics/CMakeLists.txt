# Included from the root CMakeLists (carpus_add_library works relative to the project root).
