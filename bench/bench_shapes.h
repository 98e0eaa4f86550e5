// Shapes for benchmarks (shared with the tests' generators).
#pragma once
#include "../tests/surface/test_shapes.h"
