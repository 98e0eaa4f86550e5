// Shape statistics of one bone type: generalised Procrustes alignment of correspondence samples,
// mean surface, PCA in the surface metric, distance maps to the mean and the report files.
// Method and conventions: docs/shape_statistics.md.
#include "carpus/analysis/shape_stats.h"


#include <Eigen/Eigenvalues>
#include <Eigen/QR>
#include <Eigen/SVD>
#include <Eigen/SparseCore>
#include <nlohmann/json.hpp>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <iomanip>
#include <limits>
#include <set>
#include <sstream>

#include "carpus/analysis/render.h"
#include "carpus/surface/atomic_file.h"
#include "carpus/surface/error.h"
#include "carpus/surface/mesh_io.h"
#include "carpus/surface/surface_io.h"
#include "carpus/surface/tessellation.h"
#include "parallel_range.h"

namespace carpus::analysis {

namespace {

using Json = nlohmann::ordered_json;
using RowSparse = Eigen::SparseMatrix<double, Eigen::RowMajor>;

using internal::parallelRange;

// x -> rotation * (scale * x) + translation.
struct Similarity {
  Eigen::Matrix3d rotation = Eigen::Matrix3d::Identity();
  Eigen::Vector3d translation = Eigen::Vector3d::Zero();
  double scale = 1;

  Eigen::MatrixX3d applyToRows(const Eigen::MatrixX3d& P) const {
    Eigen::MatrixX3d out = (scale * P) * rotation.transpose();
    out.rowwise() += translation.transpose();
    return out;
  }
  // this after other.
  Similarity after(const Similarity& other) const {
    Similarity c;
    c.rotation = rotation * other.rotation;
    c.scale = scale * other.scale;
    c.translation = scale * (rotation * other.translation) + translation;
    return c;
  }
};

Eigen::Vector3d weightedCentroid(const Eigen::MatrixX3d& P, const Eigen::VectorXd& w) {
  return (P.transpose() * w) / w.sum();
}

// Weighted least-squares similarity (or rigid, withScale = false) from P onto Q: minimises
// sum_k w_k |s R p_k + t - q_k|^2 with det R = +1 (weighted Kabsch / Umeyama).
Similarity fitSimilarity(const Eigen::MatrixX3d& P, const Eigen::MatrixX3d& Q, const Eigen::VectorXd& w,
                         bool withScale) {
  const Eigen::Vector3d cp = weightedCentroid(P, w), cq = weightedCentroid(Q, w);
  const Eigen::MatrixX3d P0 = P.rowwise() - cp.transpose(), Q0 = Q.rowwise() - cq.transpose();
  const Eigen::Matrix3d H = P0.transpose() * w.asDiagonal() * Q0;  // sum w p q^T
  const Eigen::JacobiSVD<Eigen::Matrix3d> svd(H, Eigen::ComputeFullU | Eigen::ComputeFullV);
  const Eigen::Matrix3d U = svd.matrixU(), V = svd.matrixV();
  Eigen::Vector3d d(1, 1, (V * U.transpose()).determinant() < 0 ? -1 : 1);
  Similarity S;
  S.rotation = V * d.asDiagonal() * U.transpose();
  if (withScale) {
    const double spread = (P0.array().square().rowwise().sum().matrix().transpose() * w)(0);
    const double trace = svd.singularValues().dot(d);
    CARPUS_ASSERT(spread > 0, "a subject's samples coincide");
    S.scale = trace / spread;
  }
  S.translation = cq - S.scale * (S.rotation * cp);
  return S;
}

// Area-weighted RMS of the row-wise difference of two sample sets.
double weightedRms(const Eigen::MatrixX3d& A, const Eigen::MatrixX3d& B, const Eigen::VectorXd& w) {
  return std::sqrt(((A - B).array().square().rowwise().sum().matrix().transpose() * w)(0) / w.sum());
}

// Structural comparison of two topologies: same options, same generator and manifold faces, same
// chart and control-point counts. Returns an empty string when equal, else what differs.
std::string topologyDifference(const SurfaceTopology& a, const SurfaceTopology& b) {
  if (&a == &b) return {};
  const SurfaceOptions &x = a.options, &y = b.options;
  std::ostringstream os;
  os.precision(17);
  if (x.levels != y.levels) os << "options.levels " << y.levels << " instead of " << x.levels;
  else if (x.k != y.k) os << "options.k " << y.k << " instead of " << x.k;
  else if (x.degree != y.degree) os << "options.degree " << y.degree << " instead of " << x.degree;
  else if (x.grid != y.grid) os << "options.grid " << y.grid << " instead of " << x.grid;
  else if (x.blendInner != y.blendInner) os << "options.blendInner " << y.blendInner << " instead of " << x.blendInner;
  else if (x.blendOuter != y.blendOuter) os << "options.blendOuter " << y.blendOuter << " instead of " << x.blendOuter;
  else if (x.limitDepth != y.limitDepth) os << "options.limitDepth " << y.limitDepth << " instead of " << x.limitDepth;
  else if (x.smoothing != y.smoothing) os << "options.smoothing " << y.smoothing << " instead of " << x.smoothing;
  if (!os.str().empty()) return os.str();
  auto polyDiff = [&](const PolyhedronTopology& p, const PolyhedronTopology& q, const char* what) -> std::string {
    if (p.nVertices() != q.nVertices())
      return detail::concat(what, " has ", q.nVertices(), " vertices instead of ", p.nVertices());
    if (p.nFaces() != q.nFaces()) return detail::concat(what, " has ", q.nFaces(), " faces instead of ", p.nFaces());
    for (int f = 0; f < p.nFaces(); ++f)
      if (p.faces()[static_cast<std::size_t>(f)] != q.faces()[static_cast<std::size_t>(f)])
        return detail::concat(what, " face ", f, " has other vertices");
    return {};
  };
  std::string d = polyDiff(a.generator, b.generator, "generator");
  if (d.empty()) d = polyDiff(a.manifold, b.manifold, "manifold polyhedron");
  if (d.empty() && a.nControlPoints() != b.nControlPoints())
    d = detail::concat(b.nControlPoints(), " control points instead of ", a.nControlPoints());
  return d;
}

void checkFinite(const Eigen::Ref<const Eigen::MatrixXd>& M, const std::string& subject, const char* what) {
  for (Eigen::Index r = 0; r < M.rows(); ++r)
    if (!M.row(r).allFinite())
      CARPUS_THROW_INPUT("shape model: subject '", subject, "': ", what, " ", r,
                         " has a non-finite (NaN or infinite) coordinate");
}

void checkSubjectIndex(const ShapeModel& model, int i, const char* what) {
  if (i < 0 || i >= static_cast<int>(model.subjects.size()))
    CARPUS_THROW_INPUT(what, ": subject index ", i, " is out of range; the model has ", model.subjects.size(),
                       " subjects");
}

void checkSameTopology(const ShapeModel& model, const ManifoldSurface& S, const std::string& subject,
                       const char* what) {
  const std::string d = topologyDifference(model.mean.topology(), S.topology());
  if (!d.empty())
    CARPUS_THROW_INPUT(what, ": the surface of subject '", subject,
                       "' has another topology than the model (", d, ")");
}

// The correspondence sites: cell centres of a resolution x resolution grid per quad, quad-major,
// then s, then t.
std::vector<SurfacePoint> correspondenceSites(int nQuads, int resolution) {
  std::vector<SurfacePoint> sites;
  sites.reserve(static_cast<std::size_t>(nQuads) * static_cast<std::size_t>(resolution * resolution));
  for (int q = 0; q < nQuads; ++q)
    for (int i = 0; i < resolution; ++i)
      for (int j = 0; j < resolution; ++j)
        sites.push_back({q, (i + 0.5) / resolution, (j + 0.5) / resolution});
  return sites;
}

// Sparse matrix of the control-point weights of every site (the sample stencil).
RowSparse siteStencil(const ManifoldSurface& S, const std::vector<SurfacePoint>& sites, int threads) {
  const int n = static_cast<int>(sites.size());
  std::vector<SparseWeights> rows(sites.size());
  parallelRange(n, threads, 256, [&](int b, int e) {
    for (int k = b; k < e; ++k) rows[static_cast<std::size_t>(k)] = S.controlPointWeights(sites[static_cast<std::size_t>(k)]);
  });
  std::vector<Eigen::Triplet<double>> trip;
  for (int k = 0; k < n; ++k)
    for (const auto& [index, weight] : rows[static_cast<std::size_t>(k)]) trip.emplace_back(k, index, weight);
  RowSparse A(n, S.topology().nControlPoints());
  A.setFromTriplets(trip.begin(), trip.end());
  return A;
}

// Area element of every site: |S_s x S_t| / resolution^2 (midpoint rule on each grid cell), mm^2.
Eigen::VectorXd siteAreas(const ManifoldSurface& S, const std::vector<SurfacePoint>& sites, int resolution,
                          int threads) {
  const int n = static_cast<int>(sites.size());
  Eigen::VectorXd a(n);
  const double cell = 1.0 / (static_cast<double>(resolution) * resolution);
  parallelRange(n, threads, 256, [&](int b, int e) {
    for (int k = b; k < e; ++k) {
      const SurfaceJet j = S.evaluate(sites[static_cast<std::size_t>(k)], 1);
      a[k] = j.du.cross(j.dv).norm() * cell;
    }
  });
  return a;
}

ManifoldSurface transformed(const ManifoldSurface& S, const Similarity& T) {
  ControlPoints G = T.applyToRows(Eigen::MatrixX3d(S.controlPoints()));
  return ManifoldSurface(S.sharedTopology(), T.applyToRows(S.generatorPositions()),
                         T.applyToRows(S.manifoldPositions()), std::move(G));
}

Similarity similarityOf(const ShapeModel& model, int i) {
  Similarity T;
  T.rotation = model.alignment[static_cast<std::size_t>(i)].rotation;
  T.translation = model.alignment[static_cast<std::size_t>(i)].translation;
  T.scale = model.scale[static_cast<std::size_t>(i)];
  return T;
}

BoneOptions boneOptions(int resolution) {
  BoneOptions o;
  o.resolution = std::clamp(resolution, 1, 64);
  return o;
}

// Distance map of the aligned subject's samples to the mean. Every sample p has its corresponding
// point (same quad, s, t) on the mean, so |subject(p) - mean(p)| bounds its distance: the largest
// bound (padded) is a cut-off that prunes the search and never cuts off a sample.
DistanceMap mapAgainst(const Bone& subjectBone, const Bone& meanBone, int threads) {
  DistanceMapOptions o;
  const ManifoldSurface& mean = *meanBone.surface();
  const Eigen::MatrixX3d& samples = subjectBone.samples();
  const std::vector<SurfacePoint>& sites = subjectBone.sampleSites();
  double bound = 0;
  for (std::size_t k = 0; k < sites.size(); ++k)
    bound = std::max(bound, (samples.row(static_cast<Eigen::Index>(k)).transpose() - mean.position(sites[k])).norm());
  o.maxDistance = 1.01 * bound + 1e-6;
  o.threads = threads;
  return distanceMap(PosedBone{&subjectBone, RigidTransform::identity()},
                     {PosedBone{&meanBone, RigidTransform::identity()}}, o);
}

}  // namespace

// ------------------------------------------------------------------------------------------------

ShapeModel buildShapeModel(const std::vector<std::string>& subjects,
                           const std::vector<const ManifoldSurface*>& surfaces,
                           const ShapeStatisticsOptions& options) {
  // --- validation
  if (subjects.size() != surfaces.size())
    CARPUS_THROW_INPUT("shape model: ", subjects.size(), " subject names but ", surfaces.size(), " surfaces");
  if (subjects.size() < 3)
    CARPUS_THROW_INPUT("shape model: ", subjects.size(), " subjects given; shape statistics need at least 3 subjects");
  if (options.resolution < 1 || options.resolution > 64)
    CARPUS_THROW_INPUT("shape model: options.resolution is ", options.resolution, "; expected a value in [1, 64]");
  if (options.maxModes < 0) CARPUS_THROW_INPUT("shape model: options.maxModes is ", options.maxModes, "; expected >= 0");
  if (!(options.tolerance > 0) || !std::isfinite(options.tolerance))
    CARPUS_THROW_INPUT("shape model: options.tolerance is ", options.tolerance, "; expected a finite value > 0");
  if (options.maxIterations < 1)
    CARPUS_THROW_INPUT("shape model: options.maxIterations is ", options.maxIterations, "; expected >= 1");
  if (options.threads < 0) CARPUS_THROW_INPUT("shape model: options.threads is ", options.threads, "; expected >= 0");
  {
    std::set<std::string> seen;
    for (const std::string& s : subjects) {
      if (s.empty()) CARPUS_THROW_INPUT("shape model: a subject name is empty");
      if (!seen.insert(s).second) CARPUS_THROW_INPUT("shape model: duplicate subject name '", s, "'");
    }
  }
  for (std::size_t i = 0; i < surfaces.size(); ++i)
    if (!surfaces[i]) CARPUS_THROW_INPUT("shape model: subject '", subjects[i], "' has no surface (null)");
  const ManifoldSurface& first = *surfaces[0];
  for (std::size_t i = 0; i < surfaces.size(); ++i) {
    const std::string d = topologyDifference(first.topology(), surfaces[i]->topology());
    if (!d.empty())
      CARPUS_THROW_INPUT("shape model: the surface of subject '", subjects[i], "' has another topology than that of '",
                         subjects[0], "' (", d, "); all subjects need the same generator and surface options");
    checkFinite(surfaces[i]->controlPoints(), subjects[i], "control point");
    checkFinite(surfaces[i]->generatorPositions(), subjects[i], "generator vertex");
    checkFinite(surfaces[i]->manifoldPositions(), subjects[i], "manifold vertex");
  }

  const int n = static_cast<int>(surfaces.size());
  const std::size_t nz = surfaces.size();
  const int r = options.resolution;
  const std::vector<SurfacePoint> sites = correspondenceSites(first.nQuads(), r);
  const RowSparse A = siteStencil(first, sites, options.threads);
  const double nInv = 1.0 / n;

  // Samples of every subject in its own frame, and its area elements (invariant under rigid motion).
  std::vector<Eigen::MatrixX3d> P(nz);
  Eigen::VectorXd w = Eigen::VectorXd::Zero(static_cast<Eigen::Index>(sites.size()));
  for (std::size_t i = 0; i < nz; ++i) {
    P[i] = A * Eigen::MatrixX3d(surfaces[i]->controlPoints());
    const Eigen::VectorXd a = siteAreas(*surfaces[i], sites, r, options.threads);
    if (!(a.sum() > 0) || !a.allFinite())
      CARPUS_THROW_INPUT("shape model: the surface of subject '", subjects[i], "' is degenerate (area ", a.sum(),
                         " mm^2)");
    w += a * nInv;
  }
  for (Eigen::Index k = 0; k < w.size(); ++k)
    if (!(w[k] > 0) || !std::isfinite(w[k]))
      CARPUS_THROW_INPUT("shape model: the surfaces are degenerate at site ", k, " (quad ",
                         sites[static_cast<std::size_t>(k)].quad, "): zero area element");

  // --- generalised Procrustes
  std::vector<Similarity> T(nz);
  auto alignAll = [&](const Eigen::MatrixX3d& target) {
    parallelRange(n, options.threads, 1, [&](int b, int e) {
      for (int i = b; i < e; ++i)
        T[static_cast<std::size_t>(i)] = fitSimilarity(P[static_cast<std::size_t>(i)], target, w, options.scaling);
    });
  };
  auto meanOf = [&]() {
    Eigen::MatrixX3d m = Eigen::MatrixX3d::Zero(P[0].rows(), 3);
    for (std::size_t i = 0; i < nz; ++i) m += T[i].applyToRows(P[i]) * nInv;
    return m;
  };
  auto meanControls = [&](auto getter) {
    Eigen::MatrixX3d m = Eigen::MatrixX3d::Zero(getter(first).rows(), 3);
    for (std::size_t i = 0; i < nz; ++i) m += T[i].applyToRows(Eigen::MatrixX3d(getter(*surfaces[i]))) * nInv;
    return m;
  };
  const auto controlsOf = [](const ManifoldSurface& s) -> const ControlPoints& { return s.controlPoints(); };

  alignAll(P[0]);
  Eigen::MatrixX3d mean = P[0];
  int iterations = 0;
  bool converged = false;
  double change = std::numeric_limits<double>::infinity();
  for (iterations = 1; iterations <= options.maxIterations; ++iterations) {
    if (options.scaling) {  // size gauge: geometric mean of the scales is 1
      double logSum = 0;
      for (const Similarity& s : T) logSum += std::log(s.scale);
      Similarity normalise;
      normalise.scale = std::exp(-logSum * nInv);
      for (Similarity& s : T) s = normalise.after(s);
    }
    Eigen::MatrixX3d next = meanOf();
    // Rotation/translation gauge: the new mean is put rigidly onto the previous one, so the mean
    // frame does not drift between iterations.
    const Similarity gauge = fitSimilarity(next, mean, w, false);
    for (Similarity& s : T) s = gauge.after(s);
    next = gauge.applyToRows(next);
    change = weightedRms(next, mean, w);
    mean = std::move(next);
    // Area weights of the current mean surface.
    const ManifoldSurface meanSurface(first.sharedTopology(), first.generatorPositions(), first.manifoldPositions(),
                                      ControlPoints(meanControls(controlsOf)));
    w = siteAreas(meanSurface, sites, r, options.threads);
    if (change < options.tolerance) {
      converged = true;
      break;
    }
    alignAll(mean);
  }
  if (!converged)
    CARPUS_THROW_INPUT("shape model: Procrustes alignment did not converge in ", options.maxIterations,
                       " iterations (RMS change of the mean ", change, " mm, tolerance ", options.tolerance,
                       " mm)");
  {
    for (Eigen::Index k = 0; k < w.size(); ++k)
      if (!(w[k] > 0) || !std::isfinite(w[k]))
        CARPUS_THROW_INPUT("shape model: the mean surface is degenerate at site ", k, " (quad ",
                           sites[static_cast<std::size_t>(k)].quad, "): zero area element");
  }
  // Final frame: the mean put rigidly onto the first subject (its own frame).
  {
    const Similarity frame = fitSimilarity(mean, P[0], w, false);
    for (Similarity& s : T) s = frame.after(s);
  }

  // --- mean surface and aligned deviations
  std::vector<ControlPoints> aligned(nz);
  for (std::size_t i = 0; i < nz; ++i) aligned[i] = T[i].applyToRows(Eigen::MatrixX3d(surfaces[i]->controlPoints()));
  ControlPoints meanG = ControlPoints::Zero(first.controlPoints().rows(), 3);
  for (std::size_t i = 0; i < nz; ++i) meanG += aligned[i] * nInv;
  ManifoldSurface meanSurface(
      first.sharedTopology(),
      meanControls([](const ManifoldSurface& s) -> const Eigen::MatrixX3d& { return s.generatorPositions(); }),
      meanControls([](const ManifoldSurface& s) -> const Eigen::MatrixX3d& { return s.manifoldPositions(); }), meanG);
  w = siteAreas(meanSurface, sites, r, options.threads);
  const double area = w.sum();
  const Eigen::VectorXd wn = w / area;
  const Eigen::MatrixX3d meanSamples = A * Eigen::MatrixX3d(meanG);

  // Gram matrix of the deviations in the area-weighted metric: K_ij = sum_k wn_k D_i(k) . D_j(k).
  const Eigen::Index nSites = meanSamples.rows();
  Eigen::MatrixXd Y(n, 3 * nSites);
  std::vector<ControlPoints> deviation(nz);
  const Eigen::ArrayXd sw = wn.array().sqrt();
  for (std::size_t i = 0; i < nz; ++i) {
    deviation[i] = aligned[i] - meanG;
    const Eigen::MatrixX3d D = A * Eigen::MatrixX3d(deviation[i]);
    for (int c = 0; c < 3; ++c)
      Y.row(static_cast<Eigen::Index>(i)).segment(c * nSites, nSites) = (D.col(c).array() * sw).matrix().transpose();
  }
  const Eigen::MatrixXd K = Y * Y.transpose();
  Eigen::VectorXd residual(n);
  for (int i = 0; i < n; ++i) residual[i] = std::sqrt(std::max(0.0, K(i, i)));
  const double totalVariance = K.trace() / (n - 1);

  // The deviations sum to zero, so K has the null vector 1: diagonalise K on its complement (an
  // orthonormal basis Q of 1-perp from a Householder reflection), which leaves exactly n - 1 modes.
  Eigen::MatrixXd Q;
  {
    const Eigen::HouseholderQR<Eigen::MatrixXd> qr(Eigen::MatrixXd::Ones(n, 1));
    const Eigen::MatrixXd H = qr.householderQ() * Eigen::MatrixXd::Identity(n, n);
    Q = H.rightCols(n - 1);
  }
  const Eigen::MatrixXd Kc = Q.transpose() * K * Q / (n - 1);
  const Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> eig(0.5 * (Kc + Kc.transpose()));
  if (eig.info() != Eigen::Success) CARPUS_THROW_INPUT("shape model: the eigen-decomposition of the Gram matrix failed");
  // Modes with an SD below 1e-12 of the mean's size are rounding noise (e.g. identical subjects).
  const Eigen::Vector3d centroid = weightedCentroid(meanSamples, w);
  const double size = std::sqrt(
      ((meanSamples.rowwise() - centroid.transpose()).array().square().rowwise().sum().matrix().transpose() * wn)(0));
  const double floorVariance = (1e-12 * size) * (1e-12 * size);
  int nModes = n - 1;
  if (options.maxModes > 0) nModes = std::min(nModes, options.maxModes);
  std::vector<double> lambda;
  std::vector<Eigen::VectorXd> coefficient;
  for (int j = 0; j < nModes; ++j) {
    const Eigen::Index col = n - 2 - j;  // eigenvalues ascending
    const double l = eig.eigenvalues()[col];
    if (!(l > floorVariance)) break;
    Eigen::VectorXd v = Q * eig.eigenvectors().col(col);
    // Sign: the subject coefficient of largest magnitude is positive (first one on ties).
    Eigen::Index big = 0;
    for (Eigen::Index i = 1; i < v.size(); ++i)
      if (std::abs(v[i]) > std::abs(v[big]) * (1 + 1e-12)) big = i;
    if (v[big] < 0) v = -v;
    lambda.push_back(l);
    coefficient.push_back(v);
  }
  const int kept = static_cast<int>(lambda.size());

  // Aggregate initialisation (ManifoldSurface has no default constructor); members filled below.
  ShapeModel model{subjects, std::move(meanSurface), {}, {}, {}, {}, {}, {}, {}, 0.0, {}, {}, {}, 0};
  model.alignment.resize(nz);
  model.scale.resize(nz);
  for (std::size_t i = 0; i < nz; ++i) {
    model.alignment[i].rotation = T[i].rotation;
    model.alignment[i].translation = T[i].translation;
    model.scale[i] = T[i].scale;
  }
  model.sites = sites;
  model.siteWeights = w;
  model.variance.resize(kept);
  model.explained.resize(kept);
  model.cumulative.resize(kept);
  model.scores.resize(n, kept);
  model.modes.resize(static_cast<std::size_t>(kept));
  model.totalVariance = totalVariance;
  const double sqrtN1 = std::sqrt(static_cast<double>(n - 1));
  double cumulative = 0;
  for (int j = 0; j < kept; ++j) {
    const std::size_t jz = static_cast<std::size_t>(j);
    model.variance[j] = lambda[jz];
    model.explained[j] = totalVariance > 0 ? lambda[jz] / totalVariance : 0;
    cumulative += model.explained[j];
    model.cumulative[j] = cumulative;
    // +1 SD mode: sum_i v_i G_i' / sqrt(n - 1) (its RMS is sqrt(lambda)); scores sqrt(n - 1) v_i.
    ControlPoints mode = ControlPoints::Zero(meanG.rows(), 3);
    for (std::size_t i = 0; i < nz; ++i)
      mode += deviation[i] * (coefficient[jz][static_cast<Eigen::Index>(i)] / sqrtN1);
    model.modes[jz] = std::move(mode);
    model.scores.col(j) = coefficient[jz] * sqrtN1;
  }
  model.residualRms = residual;
  model.iterations = iterations;
  return model;
}

ManifoldSurface modeShape(const ShapeModel& model, int mode, double sd) {
  if (mode < 0 || mode >= static_cast<int>(model.modes.size()))
    CARPUS_THROW_INPUT("mode shape: mode ", mode, " is out of range; the model has ", model.modes.size(), " modes");
  if (!std::isfinite(sd)) CARPUS_THROW_INPUT("mode shape: the SD multiple ", sd, " is not finite");
  ControlPoints G = model.mean.controlPoints() + sd * model.modes[static_cast<std::size_t>(mode)];
  return ManifoldSurface(model.mean.sharedTopology(), model.mean.generatorPositions(), model.mean.manifoldPositions(),
                         std::move(G));
}

ManifoldSurface alignedSubject(const ShapeModel& model, const ManifoldSurface& subject, int i) {
  checkSubjectIndex(model, i, "aligned subject");
  checkSameTopology(model, subject, model.subjects[static_cast<std::size_t>(i)], "aligned subject");
  return transformed(subject, similarityOf(model, i));
}

Eigen::MatrixX3d pointAcrossSubjects(const ShapeModel& model, const std::vector<const ManifoldSurface*>& surfaces,
                                     const SurfacePoint& site, bool aligned) {
  if (surfaces.size() != model.subjects.size())
    CARPUS_THROW_INPUT("point across subjects: ", surfaces.size(), " surfaces for a model of ", model.subjects.size(),
                       " subjects");
  if (!site.valid() || site.quad >= model.mean.nQuads())
    CARPUS_THROW_INPUT("point across subjects: site (quad ", site.quad, ", s ", site.s, ", t ", site.t,
                       ") is not a point of the surface (", model.mean.nQuads(), " quads, s and t in [0, 1])");
  Eigen::MatrixX3d out(static_cast<Eigen::Index>(surfaces.size()), 3);
  for (std::size_t i = 0; i < surfaces.size(); ++i) {
    if (!surfaces[i]) CARPUS_THROW_INPUT("point across subjects: subject '", model.subjects[i], "' has no surface (null)");
    checkSameTopology(model, *surfaces[i], model.subjects[i], "point across subjects");
    Eigen::Vector3d x = surfaces[i]->position(site);
    if (aligned) {
      const Similarity T = similarityOf(model, static_cast<int>(i));
      x = T.rotation * (T.scale * x) + T.translation;
    }
    out.row(static_cast<Eigen::Index>(i)) = x.transpose();
  }
  return out;
}

DistanceMap distanceToMean(const ShapeModel& model, const ManifoldSurface& subject, int i,
                           const ShapeStatisticsOptions& options) {
  const ManifoldSurface a = alignedSubject(model, subject, i);
  const Bone meanBone = Bone::fromSurface("mean", model.mean, boneOptions(options.resolution));
  const Bone subjectBone = Bone::fromSurface(model.subjects[static_cast<std::size_t>(i)], a,
                                             boneOptions(options.resolution));
  return mapAgainst(subjectBone, meanBone, options.threads);
}

// ------------------------------------------------------------------------------------------------
// Report

namespace {

std::string fileStem(const std::string& name) {
  std::string stem = name;
  for (char& c : stem)
    if (!(std::isalnum(static_cast<unsigned char>(c)) || c == '-' || c == '_' || c == '.')) c = '_';
  if (stem.empty() || stem[0] == '.') stem = "_" + stem;
  return stem;
}

std::string formatNumber(double x) {
  std::ostringstream os;
  os << std::setprecision(17) << x;
  return os.str();
}

PolygonMesh surfaceMesh(const ManifoldSurface& S, int resolution) {
  return tessellate(S, resolution).mesh;
}

Eigen::MatrixX3i trianglesOf(const PolygonMesh& mesh) {
  Eigen::MatrixX3i F(mesh.nFaces(), 3);
  for (int f = 0; f < mesh.nFaces(); ++f)
    for (int c = 0; c < 3; ++c) F(f, c) = mesh.faces[static_cast<std::size_t>(f)][static_cast<std::size_t>(c)];
  return F;
}

// Viewing direction between the mean's axes of least and middle spread (its broadest side and one
// flank are both seen), up along its axis of largest spread; signs fixed so the view is
// reproducible.
void meanView(const ShapeModel& model, Eigen::Vector3d& view, Eigen::Vector3d& up) {
  const Eigen::MatrixX3d X = tessellate(model.mean, 2).mesh.vertices;
  const Eigen::Vector3d c = X.colwise().mean().transpose();
  const Eigen::MatrixX3d X0 = X.rowwise() - c.transpose();
  const Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> eig(X0.transpose() * X0);
  view = eig.eigenvectors().col(0);
  up = eig.eigenvectors().col(2);
  auto fixSign = [](Eigen::Vector3d& v) {
    Eigen::Index big = 0;
    v.cwiseAbs().maxCoeff(&big);
    if (v[big] > 0) v = -v;
  };
  Eigen::Vector3d middle = eig.eigenvectors().col(1);
  fixSign(view);
  fixSign(middle);
  fixSign(up);
  view = (view + 0.6 * middle).normalized();
  up = -up;
}

double symmetricRange(const Eigen::VectorXd& v) {
  double m = 0;
  for (Eigen::Index k = 0; k < v.size(); ++k)
    if (std::isfinite(v[k])) m = std::max(m, std::abs(v[k]));
  return m > 0 ? m : 1e-3;
}

}  // namespace

std::vector<std::string> writeShapeReport(const std::string& dir, const ShapeModel& model,
                                          const std::vector<const ManifoldSurface*>& surfaces,
                                          const ShapeReportOptions& options) {
  namespace fs = std::filesystem;
  const std::size_t nz = model.subjects.size();
  const int n = static_cast<int>(nz);
  if (surfaces.size() != nz)
    CARPUS_THROW_INPUT("shape report: ", surfaces.size(), " surfaces for a model of ", nz, " subjects");
  for (std::size_t i = 0; i < nz; ++i) {
    if (!surfaces[i]) CARPUS_THROW_INPUT("shape report: subject '", model.subjects[i], "' has no surface (null)");
    checkSameTopology(model, *surfaces[i], model.subjects[i], "shape report");
  }
  if (options.modesWritten < 0) CARPUS_THROW_INPUT("shape report: modesWritten is ", options.modesWritten, "; expected >= 0");
  const int nModes = static_cast<int>(model.modes.size());
  const int written = std::min(options.modesWritten, nModes);
  const int quads = model.mean.nQuads();
  int resolution = 1;
  while ((resolution + 1) * (resolution + 1) * quads <= static_cast<int>(model.sites.size())) ++resolution;
  const int meshResolution = std::max(resolution, 4);

  // --- compute everything first
  struct TextFile {
    std::string name, content;
  };
  std::vector<TextFile> texts;
  {
    std::ostringstream os;
    os << "mode,variance_mm2,sd_mm,explained,cumulative\n";
    for (int j = 0; j < nModes; ++j)
      os << (j + 1) << ',' << formatNumber(model.variance[j]) << ',' << formatNumber(std::sqrt(model.variance[j])) << ','
         << formatNumber(model.explained[j]) << ',' << formatNumber(model.cumulative[j]) << '\n';
    texts.push_back({"modes.csv", os.str()});
  }
  {
    std::ostringstream os;
    os << "subject";
    for (int j = 0; j < nModes; ++j) os << ",mode" << (j + 1);
    os << ",residual_rms_mm\n";
    for (int i = 0; i < n; ++i) {
      os << model.subjects[static_cast<std::size_t>(i)];
      for (int j = 0; j < nModes; ++j) os << ',' << formatNumber(model.scores(i, j));
      os << ',' << formatNumber(model.residualRms[i]) << '\n';
    }
    texts.push_back({"scores.csv", os.str()});
  }
  {
    std::ostringstream os;
    os << "subject";
    for (int a = 0; a < 4; ++a)
      for (int b = 0; b < 4; ++b) os << ",m" << a << b;
    os << ",scale\n";
    for (std::size_t i = 0; i < nz; ++i) {
      const Eigen::Matrix4d M = model.alignment[i].toMatrix4();
      os << model.subjects[i];
      for (int a = 0; a < 4; ++a)
        for (int b = 0; b < 4; ++b) os << ',' << formatNumber(M(a, b));
      os << ',' << formatNumber(model.scale[i]) << '\n';
    }
    texts.push_back({"alignment.csv", os.str()});
  }

  // Mean mesh with the +1 SD displacement of every written mode (normal component, magnitude).
  const Tessellation meanTess = tessellate(model.mean, meshResolution);
  PolygonMesh meanMesh = meanTess.mesh;
  std::vector<Eigen::VectorXd> modeNormal;
  for (int j = 0; j < written; ++j) {
    const ManifoldSurface plus = modeShape(model, j, 1.0);
    Eigen::VectorXd normalPart(meanMesh.nVertices()), magnitude(meanMesh.nVertices());
    for (int v = 0; v < meanMesh.nVertices(); ++v) {
      const Eigen::Vector3d d = plus.position(meanTess.sites[static_cast<std::size_t>(v)]) -
                                meanMesh.vertices.row(v).transpose();
      normalPart[v] = d.dot(meanMesh.normals.row(v).transpose());
      magnitude[v] = d.norm();
    }
    meanMesh.scalars.push_back({"mode" + std::to_string(j + 1) + "_normal_mm", normalPart});
    meanMesh.scalars.push_back({"mode" + std::to_string(j + 1) + "_magnitude_mm", magnitude});
    modeNormal.push_back(normalPart);
  }
  struct ModeOut {
    std::string stem;
    ManifoldSurface surface;
    PolygonMesh mesh;
  };
  std::vector<ModeOut> modeOuts;
  for (int j = 0; j < written; ++j)
    for (const double sd : {-2.0, 2.0}) {
      ManifoldSurface s = modeShape(model, j, sd);
      PolygonMesh mesh = surfaceMesh(s, meshResolution);
      modeOuts.push_back({"mode" + std::to_string(j + 1) + (sd < 0 ? "_minus2sd" : "_plus2sd"), std::move(s),
                          std::move(mesh)});
    }

  // Distance maps of the aligned subjects to the mean (one index of the mean for all).
  const Bone meanBone = Bone::fromSurface("mean", model.mean, boneOptions(meshResolution));
  struct MapOut {
    std::string stem;
    PolygonMesh mesh;
    Eigen::MatrixX3i triangles;
  };
  std::vector<MapOut> maps;
  Json mapSummary = Json::array();
  double mapRange = 0;
  std::set<std::string> stems;
  for (std::size_t i = 0; i < nz; ++i) {
    std::string stem = fileStem(model.subjects[i]);
    if (!stems.insert(stem).second) {
      stem += "_" + std::to_string(i + 1);
      stems.insert(stem);
    }
    const ManifoldSurface a = alignedSubject(model, *surfaces[i], static_cast<int>(i));
    const Bone bone = Bone::fromSurface(model.subjects[i], a, boneOptions(meshResolution));
    const DistanceMap m = mapAgainst(bone, meanBone, 0);
    PolygonMesh mesh;
    mesh.vertices = m.points;
    mesh.normals = m.normals;
    const Eigen::MatrixX3i& F = bone.triangles();
    mesh.faces.reserve(static_cast<std::size_t>(F.rows()));
    for (Eigen::Index f = 0; f < F.rows(); ++f) mesh.faces.push_back({F(f, 0), F(f, 1), F(f, 2)});
    mesh.scalars.push_back({"distance_mm", m.distance});
    mapRange = std::max(mapRange, symmetricRange(m.distance));
    double sum = 0, sq = 0, worst = 0;
    for (Eigen::Index k = 0; k < m.distance.size(); ++k) {
      sum += std::abs(m.distance[k]);
      sq += m.distance[k] * m.distance[k];
      worst = std::max(worst, std::abs(m.distance[k]));
    }
    const double count = static_cast<double>(std::max<Eigen::Index>(1, m.distance.size()));
    mapSummary.push_back({{"subject", model.subjects[i]},
                          {"file", "maps/" + stem + ".ply"},
                          {"mean_abs_mm", sum / count},
                          {"rms_mm", std::sqrt(sq / count)},
                          {"max_abs_mm", worst},
                          {"min_mm", m.distance.size() ? m.distance.minCoeff() : 0.0},
                          {"max_mm", m.distance.size() ? m.distance.maxCoeff() : 0.0}});
    maps.push_back({stem, std::move(mesh), F});
  }

  struct PictureOut {
    std::string name;
    Image image;
  };
  std::vector<PictureOut> pictures;
  if (options.pictures) {
    Eigen::Vector3d view, up;
    meanView(model, view, up);
    RenderOptions ro;
    ro.width = options.pictureWidth;
    ro.height = options.pictureHeight;
    ro.viewDirection = view;
    ro.up = up;
    ro.map = ColorMap::Diverging;
    const Eigen::MatrixX3i meanF = trianglesOf(meanMesh);
    for (int j = 0; j < written; ++j) {
      const double range = symmetricRange(modeNormal[static_cast<std::size_t>(j)]);
      ro.lo = -range;
      ro.hi = range;
      ro.title = "mode " + std::to_string(j + 1) + " (+1 SD)";
      ro.legendLabel = "normal (mm)";
      pictures.push_back({"mean_mode" + std::to_string(j + 1) + ".png",
                          renderDistanceMap(meanMesh.vertices, meanF, modeNormal[static_cast<std::size_t>(j)], ro)});
    }
    ro.lo = -mapRange;
    ro.hi = mapRange;
    ro.legendLabel = "distance (mm)";
    for (std::size_t i = 0; i < nz; ++i) {
      ro.title = model.subjects[i] + " to the mean";
      pictures.push_back({maps[i].stem + ".png", renderDistanceMap(maps[i].mesh.vertices, maps[i].triangles,
                                                                   maps[i].mesh.scalars[0].values, ro)});
    }
  }

  {
    Json j;
    j["subjects"] = model.subjects;
    j["n_subjects"] = n;
    j["n_control_points"] = model.mean.controlPoints().rows();
    j["n_sites"] = model.sites.size();
    j["sites_per_quad_side"] = resolution;
    j["mean_area_mm2"] = model.siteWeights.sum();
    j["procrustes_iterations"] = model.iterations;
    j["total_variance_mm2"] = model.totalVariance;
    Json modes = Json::array();
    for (int k = 0; k < nModes; ++k)
      modes.push_back({{"mode", k + 1},
                       {"variance_mm2", model.variance[k]},
                       {"sd_mm", std::sqrt(model.variance[k])},
                       {"explained", model.explained[k]},
                       {"cumulative", model.cumulative[k]}});
    j["modes"] = modes;
    Json subjects = Json::array();
    for (std::size_t i = 0; i < nz; ++i) {
      Json scores = Json::array();
      for (int k = 0; k < nModes; ++k) scores.push_back(model.scores(static_cast<Eigen::Index>(i), k));
      Json rows = Json::array();
      const Eigen::Matrix4d M = model.alignment[i].toMatrix4();
      for (int a = 0; a < 4; ++a) rows.push_back({M(a, 0), M(a, 1), M(a, 2), M(a, 3)});
      subjects.push_back({{"subject", model.subjects[i]},
                          {"scores_sd", scores},
                          {"residual_rms_mm", model.residualRms[static_cast<Eigen::Index>(i)]},
                          {"alignment", rows},
                          {"scale", model.scale[i]}});
    }
    j["subjects_detail"] = subjects;
    j["distance_to_mean"] = mapSummary;
    texts.push_back({"model.json", j.dump(2) + "\n"});
  }

  // --- write
  std::error_code ec;
  fs::create_directories(fs::path(dir) / "maps", ec);
  if (!ec && options.pictures) fs::create_directories(fs::path(dir) / "pictures", ec);
  if (ec || !fs::is_directory(dir)) CARPUS_THROW_INPUT(dir, ": cannot create the output folder: ", ec.message());
  std::vector<std::string> files;
  auto path = [&](const std::string& name) { return (fs::path(dir) / name).string(); };
  writeSurface(path("mean.surface"), model.mean);
  files.push_back(path("mean.surface"));
  writeMesh(path("mean.ply"), meanMesh);
  files.push_back(path("mean.ply"));
  for (const ModeOut& m : modeOuts) {
    writeSurface(path(m.stem + ".surface"), m.surface);
    files.push_back(path(m.stem + ".surface"));
    writeMesh(path(m.stem + ".ply"), m.mesh);
    files.push_back(path(m.stem + ".ply"));
  }
  for (const TextFile& t : texts) {
    writeFileAtomically(path(t.name), [&](std::ostream& os) { os << t.content; });
    files.push_back(path(t.name));
  }
  for (const MapOut& m : maps)
    for (const char* ext : {".ply", ".vtk"}) {
      const std::string p = path("maps/" + m.stem + ext);
      writeMesh(p, m.mesh);
      files.push_back(p);
    }
  for (const PictureOut& p : pictures) {
    const std::string file = path("pictures/" + p.name);
    writePng(file, p.image);
    files.push_back(file);
  }
  return files;
}

}  // namespace carpus::analysis
