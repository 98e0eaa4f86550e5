# Shared by scripts/demo.sh and scripts/test.sh (sourced, not run): set-up, configure and build.
# Environment: CARPUS_BUILD_DIR (default build), CARPUS_JOBS (default 2).
CARPUS_BUILD_DIR="${CARPUS_BUILD_DIR:-build}"
CARPUS_JOBS="${CARPUS_JOBS:-2}"

carpus_setup() {
  ./scripts/setup.sh
}

# Configures $CARPUS_BUILD_DIR as a Release build, or refreshes an existing Release configuration
# (cheap; picks up layers whose folders gained sources).
carpus_configure() {
  local cache="$CARPUS_BUILD_DIR/CMakeCache.txt" args=()
  if [ -f "$cache" ] && grep -q '^CMAKE_BUILD_TYPE:STRING=Release$' "$cache"; then
    args=()
  else
    args=(-DCMAKE_BUILD_TYPE=Release)
    echo "carpus: configuring $CARPUS_BUILD_DIR (Release)"
  fi
  mkdir -p "$CARPUS_BUILD_DIR"
  if ! cmake -S . -B "$CARPUS_BUILD_DIR" "${args[@]}" >"$CARPUS_BUILD_DIR/configure.log" 2>&1; then
    tail -n 40 "$CARPUS_BUILD_DIR/configure.log" >&2
    echo "carpus: configuring failed (log: $CARPUS_BUILD_DIR/configure.log)" >&2
    return 1
  fi
}

# Configures $CARPUS_BUILD_DIR as the sanitizer build of scripts/test.sh (once): ASan + UBSan
# (-DCARPUS_SANITIZE=ON) with every UBSan check fatal (-fno-sanitize-recover=all), -O1 with line
# tables (readable reports, quicker to build than -O2), no benchmarks and no Python module (an
# instrumented extension cannot load into the uninstrumented interpreter).
carpus_configure_sanitize() {
  local cache="$CARPUS_BUILD_DIR/CMakeCache.txt" args=()
  if [ ! -f "$cache" ] || ! grep -q '^CARPUS_SANITIZE:BOOL=ON$' "$cache"; then
    args=(-DCARPUS_SANITIZE=ON -DCMAKE_BUILD_TYPE=RelWithDebInfo
          "-DCMAKE_CXX_FLAGS_RELWITHDEBINFO=-O1 -g1 -DNDEBUG" "-DCMAKE_CXX_FLAGS=-fno-sanitize-recover=all"
          -DCARPUS_BUILD_BENCH=OFF -DCARPUS_BUILD_PYTHON=OFF)
    echo "carpus: configuring $CARPUS_BUILD_DIR (ASan + UBSan)"
  fi
  mkdir -p "$CARPUS_BUILD_DIR"
  if ! cmake -S . -B "$CARPUS_BUILD_DIR" "${args[@]}" >"$CARPUS_BUILD_DIR/configure.log" 2>&1; then
    tail -n 40 "$CARPUS_BUILD_DIR/configure.log" >&2
    echo "carpus: configuring failed (log: $CARPUS_BUILD_DIR/configure.log)" >&2
    return 1
  fi
}

# carpus_build TARGET: builds one target (or "all") with $CARPUS_JOBS jobs; the output goes to a
# log, of which only errors (or a count of warnings) are shown.
carpus_build() {
  local target="$1" log="$CARPUS_BUILD_DIR/build-$1.log"
  echo "carpus: building $target with $CARPUS_JOBS jobs (log: $log)"
  if ! cmake --build "$CARPUS_BUILD_DIR" --target "$target" -j"$CARPUS_JOBS" >"$log" 2>&1; then
    grep -E -A5 '(error|fatal error):|Error [0-9]+|undefined reference' "$log" | head -n 60 >&2 || tail -n 40 "$log" >&2
    echo "carpus: building $target failed (log: $log)" >&2
    return 1
  fi
  local warnings
  warnings=$(grep -c 'warning:' "$log" || true)
  if [ "$warnings" -gt 0 ]; then
    echo "carpus: $warnings compiler warnings (see $log)"
  fi
}

