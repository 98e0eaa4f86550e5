#!/usr/bin/env bash
# Packaging test (CTest: Packaging.InstallAndConsume): installs a carpus build into a fresh prefix,
# checks what was installed, builds tests/consumer against it with find_package(carpus), runs it and
# checks its output; also runs the installed CLI and imports the installed Python module when the
# build has them.
#   run.sh BUILD_DIR WORK_DIR CXX_COMPILER CMAKE_GENERATOR [PYTHON]
# PYTHON defaults to the build's CARPUS_PYTHON_EXECUTABLE; "none" skips the Python check.
# Environment: CMAKE (default cmake), CARPUS_CONSUMER_CMAKE_ARGS (extra configure arguments, e.g.
# sanitizer link flags). WORK_DIR is emptied first and left behind for inspection.
set -euo pipefail
if [ $# -lt 4 ]; then
  echo "usage: $0 BUILD_DIR WORK_DIR CXX_COMPILER CMAKE_GENERATOR [PYTHON]" >&2
  exit 2
fi
build_dir=$(cd "$1" && pwd)
work=$2
cxx=$3
generator=$4
python=${5:-$(sed -n 's/^CARPUS_PYTHON_EXECUTABLE:FILEPATH=//p' "$build_dir/CMakeCache.txt")}
[ "$python" != none ] || python=""
cmake=${CMAKE:-cmake}
source_dir=$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)

fail() { echo "FAIL: $*" >&2; exit 1; }

rm -rf "$work"
mkdir -p "$work"
work=$(cd "$work" && pwd)
prefix="$work/prefix"

# --- install -------------------------------------------------------------------------------------
echo "== cmake --install $build_dir --prefix $prefix"
"$cmake" --install "$build_dir" --prefix "$prefix" >"$work/install.log" 2>&1 || { cat "$work/install.log" >&2; fail "cmake --install failed"; }

expect_file() {  # expect_file DESCRIPTION FIND-ARGUMENTS...: at least one match under the prefix
  local what=$1; shift
  local found
  found=$(find "$prefix" "$@" -print -quit)
  [ -n "$found" ] || fail "not installed: $what"
  echo "installed: $what (${found#"$prefix"/})"
}
expect_file "surface headers" -path '*/include/carpus/surface/manifold_surface.h'
expect_file "surface error header" -path '*/include/carpus/surface/error.h'
expect_file "kinematics headers" -path '*/include/carpus/kinematics/helical_axis.h'
expect_file "carpus::surface library" -name 'libcarpus_surface.*'
expect_file "carpus::kinematics library" -name 'libcarpus_kinematics.*'
expect_file "package config" -name carpusConfig.cmake
expect_file "package version file" -name carpusConfigVersion.cmake
expect_file "exported targets" -name carpusTargets.cmake
for g in cube genus1 genus2 tube octahedron capsule scaphoid lunate capitate radius; do
  expect_file "generator $g.obj" -path "*/share/carpus/generators/$g.obj"
done
if [ -f "$build_dir/libcarpus_fit.a" ] || compgen -G "$build_dir/libcarpus_fit.so*" >/dev/null; then
  expect_file "carpus::fit library" -name 'libcarpus_fit.*'
fi
cube_obj=$(find "$prefix" -path '*/share/carpus/generators/cube.obj' -print -quit)

# --- consumer project ------------------------------------------------------------------------------
echo "== configure and build the consumer"
# shellcheck disable=SC2086
"$cmake" -S "$source_dir" -B "$work/build" -G "$generator" -DCMAKE_BUILD_TYPE=Release \
  -DCMAKE_CXX_COMPILER="$cxx" -DCMAKE_PREFIX_PATH="$prefix" -DCMAKE_FIND_USE_PACKAGE_REGISTRY=OFF \
  ${CARPUS_CONSUMER_CMAKE_ARGS:-} >"$work/configure.log" 2>&1 || { cat "$work/configure.log" >&2; fail "configuring the consumer failed"; }
carpus_dir=$(sed -n 's/^carpus_DIR:PATH=//p' "$work/build/CMakeCache.txt")
case "$carpus_dir" in
  "$prefix"/*) echo "find_package(carpus): $carpus_dir" ;;
  *) fail "find_package(carpus) found '$carpus_dir', not the package installed in $prefix" ;;
esac
"$cmake" --build "$work/build" -j2 >"$work/build.log" 2>&1 || { tail -n 40 "$work/build.log" >&2; fail "building the consumer failed"; }

echo "== run the consumer"
consumer=$(find "$work/build" -type f -name carpus_consumer -perm -u+x -print -quit)
[ -n "$consumer" ] || fail "consumer executable not found"
"$consumer" "$cube_obj" | tee "$work/consumer.out" || fail "the consumer failed"
value() { sed -n "s/^$1 //p" "$work/consumer.out"; }
grep -qx 'consumer ok' "$work/consumer.out" || fail "consumer output lacks 'consumer ok'"
grep -qx 'installed_generator same' "$work/consumer.out" || fail "installed cube.obj gives a different surface"
[ "$(value quads)" = 24 ] || fail "expected 24 quads, got '$(value quads)'"
pou=$(value partition_of_unity_error)
distance=$(value closest_distance)
awk -v p="$pou" -v d="$distance" 'BEGIN { exit !(p <= 1e-13 && d > 11.5 && d < 11.7) }' ||
  fail "partition of unity error $pou or closest distance $distance out of range"

# --- installed CLI -------------------------------------------------------------------------------
if [ -x "$build_dir/apps/carpus" ]; then
  echo "== installed CLI"
  cli=$(find "$prefix" -path '*/bin/carpus' -type f -print -quit)
  [ -n "$cli" ] || fail "not installed: the carpus CLI"
  "$cli" --version
  "$cli" surface "$cube_obj" -o "$work/cube.surface" >"$work/cli.out" || fail "installed CLI: carpus surface failed"
  [ -s "$work/cube.surface" ] || fail "installed CLI wrote no surface file"
  grep -q '"quads":24' "$work/cli.out" || fail "installed CLI: unexpected output $(cat "$work/cli.out")"
fi

# --- installed Python module ------------------------------------------------------------------------
if [ -n "$python" ] && compgen -G "$build_dir/python/module/carpus*.so" >/dev/null; then
  echo "== installed Python module"
  module=$(find "$prefix" -name 'carpus*.so' -path '*-packages/*' -print -quit)
  [ -n "$module" ] || fail "not installed: the carpus Python module"
  PYTHONPATH=$(dirname "$module") PYTHONDONTWRITEBYTECODE=1 PYTHONNOUSERSITE=1 "$python" - "$module" "$cube_obj" "$pou" "$distance" <<'PY' ||
import os
import sys
import carpus
module, cube, pou, distance = sys.argv[1], sys.argv[2], float(sys.argv[3]), float(sys.argv[4])
assert os.path.samefile(carpus.__file__, module), f"imported {carpus.__file__}, not the installed {module}"
S = carpus.ManifoldSurface.from_generator(cube)
d = carpus.SurfaceQuery(S).closest_point([30.0, 10.0, 10.0])["distance"]
print(f"python: {carpus.__file__}: partition_of_unity_error {S.partition_of_unity_error(1000, 1)!r} "
      f"closest_distance {d!r}")
assert S.partition_of_unity_error(1000, 1) == pou, "partition of unity differs from the C++ consumer"
assert d == distance, "closest distance differs from the C++ consumer"
PY
    fail "the installed Python module disagrees with the C++ consumer"
fi
echo "packaging ok"
