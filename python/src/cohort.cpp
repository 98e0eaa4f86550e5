// Python bindings of the cohort layer (submodule carpus.cohort): cohort files, one subject as the
// unit of work (run_subject: what a distributed task runs), the gathering step (summarize_cohort),
// the one-machine run (run_cohort), phantom cohorts, and the Dask runner (run_dask, Python code in
// cohort_dask.py, embedded at build time). Results cross process boundaries as plain dicts, so Dask
// can pickle them. docs/cohort.md, docs/python.md.
#include <memory>

#include <pybind11/eval.h>

#include "bindings.h"
#include "carpus/cohort/cohort.h"
#include "cohort_dask_source.h"

namespace carpus::python {

namespace {

using namespace pybind11::literals;
using namespace carpus::cohort;

const char* statusName(SubjectStatus s) {
  switch (s) {
    case SubjectStatus::Done: return "done";
    case SubjectStatus::Skipped: return "skipped";
    case SubjectStatus::Failed: return "failed";
  }
  return "failed";
}

SubjectStatus statusFromName(const std::string& s, const std::string& id) {
  if (s == "done") return SubjectStatus::Done;
  if (s == "skipped") return SubjectStatus::Skipped;
  if (s == "failed") return SubjectStatus::Failed;
  CARPUS_THROW_INPUT("results: subject '", id, "' has status '", s, "'; expected done, skipped or failed");
}

py::dict subjectDict(const SubjectResult& r) {
  return py::dict("id"_a = r.id, "status"_a = statusName(r.status), "error"_a = r.error, "seconds"_a = r.seconds,
                  "folder"_a = r.folder);
}

SubjectResult subjectFromDict(const py::handle& h) {
  if (!py::isinstance<py::dict>(h))
    CARPUS_THROW_INPUT("results: expected dicts as returned by run_subject, got ",
                       std::string(py::str(py::type::of(h).attr("__name__"))));
  const py::dict d = py::reinterpret_borrow<py::dict>(h);
  for (const char* key : {"id", "status"})
    if (!d.contains(key)) CARPUS_THROW_INPUT("results: a subject result has no '", key, "'");
  SubjectResult r;
  r.id = py::cast<std::string>(d["id"]);
  r.status = statusFromName(py::cast<std::string>(d["status"]), r.id);
  if (d.contains("error")) r.error = py::cast<std::string>(d["error"]);
  if (d.contains("seconds")) r.seconds = py::cast<double>(d["seconds"]);
  if (d.contains("folder")) r.folder = py::cast<std::string>(d["folder"]);
  return r;
}

py::dict summaryDict(const CohortSummary& s) {
  py::list subjects;
  for (const SubjectResult& r : s.subjects) subjects.append(subjectDict(r));
  return py::dict("subjects"_a = subjects, "done"_a = s.done, "skipped"_a = s.skipped, "failed"_a = s.failed,
                  "shape_types"_a = s.shapeTypes, "files"_a = s.files, "seconds"_a = s.seconds);
}

RunOptions runOptions(int threads, bool force, bool pictures, bool meshes) {
  RunOptions o;
  o.threads = threads;
  o.force = force;
  o.pictures = pictures;
  o.meshes = meshes;
  return o;
}

}  // namespace

void bindCohort(py::module_& m) {
  py::class_<Cohort>(m, "Cohort",
                     "A cohort description read by read_cohort(): subjects (a scene file each, or raw inputs: bones "
                     "as surfaces, meshes or point clouds with a generator; positions with Motion or pose files) and "
                     "the analysis settings. Paths are absolute. Layout: docs/cohort.md.")
      .def_property_readonly("source", [](const Cohort& c) { return c.source; }, "The file it was read from.")
      .def_property_readonly(
          "subjects",
          [](const Cohort& c) {
            std::vector<std::string> ids;
            for (const SubjectInput& s : c.subjects) ids.push_back(s.id);
            return ids;
          },
          "Subject ids, in file order.")
      .def_property_readonly("n_subjects", [](const Cohort& c) { return static_cast<int>(c.subjects.size()); },
                             "Number of subjects.")
      .def_property_readonly("thresholds_mm", [](const Cohort& c) { return c.thresholds; },
                             "Contact thresholds (mm) of raw-input subjects.")
      .def("__len__", [](const Cohort& c) { return c.subjects.size(); }, "Number of subjects.")
      .def("__repr__", [](const Cohort& c) {
        return "<carpus.cohort.Cohort " + c.source + ": " + std::to_string(c.subjects.size()) + " subjects>";
      });

  m.def(
      "read_cohort", [](const std::filesystem::path& path) { return readCohort(pathString(path)); }, "path"_a,
      "Reads a cohort description (JSON, or CSV with the header subject,scene). Raises carpus.InvalidInput naming "
      "the file and the subject / JSON path / line. Does not open the subjects' own input files.");

  m.def(
      "run_subject",
      [](const std::filesystem::path& cohortPath, int subject, const std::filesystem::path& dir, bool force,
         bool pictures, bool meshes) {
        const Cohort c = readCohort(pathString(cohortPath));
        if (subject < 0 || subject >= static_cast<int>(c.subjects.size()))
          CARPUS_THROW_INPUT("run_subject: subject index ", subject, " out of range; the cohort has ", c.subjects.size(),
                             " subjects");
        SubjectResult r;
        {
          py::gil_scoped_release release;
          r = runSubject(c, subject, pathString(dir), runOptions(1, force, pictures, meshes));
        }
        return subjectDict(r);
      },
      "cohort"_a, "subject"_a, "dir"_a, "force"_a = false, "pictures"_a = false, "meshes"_a = false,
      "Runs subject number `subject` (0-based, file order) of the cohort file into dir/subjects/<id>/: the unit of "
      "work of a distributed run. Returns a dict {id, status ('done', 'skipped' or 'failed'), error, seconds, "
      "folder}. A finished subject with unchanged inputs is skipped unless force; the subject's own bad input comes "
      "back as status 'failed' with the message (never raised). Single-threaded; deterministic.");

  m.def(
      "summarize_cohort",
      [](const std::filesystem::path& cohortPath, const std::filesystem::path& dir, const py::object& results,
         bool pictures) {
        const Cohort c = readCohort(pathString(cohortPath));
        std::vector<SubjectResult> rs;
        if (!results.is_none())
          for (const py::handle& h : results) rs.push_back(subjectFromDict(h));
        CohortSummary s;
        {
          py::gil_scoped_release release;
          s = summarizeCohort(c, pathString(dir), rs, runOptions(0, false, pictures, false));
        }
        return summaryDict(s);
      },
      "cohort"_a, "dir"_a, "results"_a = py::none(), "pictures"_a = false,
      "Gathers the finished subjects in dir into the cohort tables (cohort_results.csv, cohort_summary.csv, "
      "cohort.json), the shape statistics per bone type (dir/shape/<type>/) and report.html. `results`: the dicts "
      "run_subject returned in this run (subjects absent are read from dir). Returns a dict {subjects, done, "
      "skipped, failed, shape_types, files, seconds}.");

  m.def(
      "run_cohort",
      [](const std::filesystem::path& cohortPath, const std::filesystem::path& dir, int threads, bool force,
         bool pictures, bool meshes) {
        const Cohort c = readCohort(pathString(cohortPath));
        CohortSummary s;
        {
          py::gil_scoped_release release;
          s = runCohort(c, pathString(dir), runOptions(threads, force, pictures, meshes));
        }
        return summaryDict(s);
      },
      "cohort"_a, "dir"_a, "threads"_a = 0, "force"_a = false, "pictures"_a = false, "meshes"_a = false,
      "The whole cohort on this machine (what `carpus cohort` does): run_subject for every subject, `threads` "
      "subjects at a time (0 = all cores), then summarize_cohort. Returns the summary dict.");

  m.def(
      "write_phantom_cohort",
      [](const std::filesystem::path& dir, int subjects, const std::vector<std::string>& bones,
         const std::vector<std::string>& positions, double sliceMm, double spacingMm, double noiseMm,
         double modeAmount, std::uint64_t seed, const std::vector<int>& broken) {
        PhantomCohortOptions o;
        o.subjects = subjects;
        o.bones = bones;
        o.positions = positions;
        o.sliceMm = sliceMm;
        o.spacingMm = spacingMm;
        o.noiseMm = noiseMm;
        o.modeAmount = modeAmount;
        o.seed = seed;
        o.brokenSubjects = broken;
        py::gil_scoped_release release;
        return writePhantomCohort(pathString(dir), o);
      },
      "dir"_a, "subjects"_a = 12, "bones"_a = PhantomCohortOptions{}.bones,
      "positions"_a = PhantomCohortOptions{}.positions, "slice_mm"_a = 1.0, "spacing_mm"_a = 0.2, "noise_mm"_a = 0.02,
      "mode_amount"_a = 0.06, "seed"_a = 1, "broken_subjects"_a = std::vector<int>{},
      "Writes a phantom cohort into dir (phantom wrists whose bones vary along two known modes, CT-style point "
      "clouds, generators, Motion files, truth.csv, cohort.json) and returns the path of cohort.json. "
      "broken_subjects: subject indices whose first point cloud is written corrupt (to try failures).");

  // The Dask runner, in Python (python/src/cohort_dask.py): its functions live in this module, so
  // workers unpickle the task by reference (`carpus.cohort._subject_task`).
  py::exec(kCohortDaskSource, m.attr("__dict__"));
}

}  // namespace carpus::python
