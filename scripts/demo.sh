#!/usr/bin/env bash
# Quick start, part 1: installs what carpus needs (scripts/setup.sh), configures build/ (Release) if
# needed, builds the `carpus` tool and runs its demo into ./carpus-demo.
# Idempotent; a second run only rebuilds what changed. Extra arguments go to `carpus demo`.
# Environment: CARPUS_BUILD_DIR (default build), CARPUS_JOBS (default 2).
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
# Configure and build helpers: carpus_setup, carpus_configure, carpus_build TARGET.
source scripts/build_common.sh

carpus_setup
carpus_configure
carpus_build carpus
"$CARPUS_BUILD_DIR/apps/carpus" demo -o carpus-demo "$@"
