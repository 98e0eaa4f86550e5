// Which build of the surface evaluation runs (internal): the baseline ISA, or on x86-64 CPUs with
// AVX2 a build for AVX2 without FMA that gives the same bits (manifold_surface.cpp; the closest point's
// triangle tests too, closest_point.cpp). For tests and benchmarks that compare the two.
#pragma once

#if defined(__GNUC__) && defined(__x86_64__) && !defined(__AVX2__)
#define CARPUS_AVX2_DISPATCH 1
#else
#define CARPUS_AVX2_DISPATCH 0
#endif

namespace carpus::detail {

/// Whether this CPU can run the AVX2 build (false where it is not built).
bool avx2EvaluationSupported();

/// Chooses the AVX2 build (when supported) or the baseline one for the whole process; returns whether
/// the AVX2 build is now in use. The default is the AVX2 build wherever the CPU supports it. The
/// closest point's cluster triangle tests (closest_point.cpp) follow the same choice.
bool useAvx2Evaluation(bool on);

/// Whether the AVX2 build is in use now.
bool avx2EvaluationInUse();

}  // namespace carpus::detail
