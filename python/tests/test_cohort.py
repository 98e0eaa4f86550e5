"""carpus.cohort: the one-machine run and the same cohort on Dask distributed (a LocalCluster with 2
worker processes), which must give the same files bit for bit; failures recorded per subject;
resumed runs. The phantom cohort is small and fitted coarsely (fit level 1, resolution 4) to keep
the suite fast: the numbers compared are the cohort's own, whatever their accuracy."""
import filecmp
import json
import os

import pytest

import carpus
from carpus import cohort

distributed = pytest.importorskip("distributed", reason="python3-distributed (Debian) is needed for run_dask")

TABLES = ["cohort_results.csv", "cohort_summary.csv", "cohort.json"]


def small_cohort(folder, broken=()):
    """A 4-subject phantom cohort of two bones in two positions, fitted coarsely."""
    path = cohort.write_phantom_cohort(str(folder), subjects=4, bones=["lun", "cap"],
                                       positions=["neutral", "flex20"], spacing_mm=0.5, seed=3,
                                       broken_subjects=list(broken))
    with open(path) as f:
        doc = json.load(f)
    doc["fit_levels"] = 1
    doc["resolution"] = 4
    with open(path, "w") as f:
        json.dump(doc, f, indent=1)
    return path


@pytest.fixture(scope="module")
def cluster():
    from distributed import Client, LocalCluster

    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as c:
        with Client(c) as client:
            yield client


@pytest.fixture(scope="module")
def single(tmp_path_factory):
    """The cohort and its one-machine run (the reference)."""
    root = tmp_path_factory.mktemp("cohort")
    path = small_cohort(root / "input")
    summary = cohort.run_cohort(path, str(root / "single"), threads=2)
    return path, root, summary


def test_single_machine_run_completes(single):
    path, root, summary = single
    assert summary["done"] == 4 and summary["failed"] == 0 and summary["skipped"] == 0
    assert [s["id"] for s in summary["subjects"]] == cohort.read_cohort(path).subjects
    rows = list(open(root / "single" / "cohort_results.csv"))
    # header + subjects x positions x pairs (every pair found in both positions)
    assert len(rows) >= 1 + 4 * 2


def test_dask_run_equals_single_machine_bit_for_bit(single, cluster):
    path, root, _ = single
    out = root / "dask"
    summary = cohort.run_dask(path, str(out), client=cluster)
    assert summary["done"] == 4 and summary["failed"] == 0
    assert summary["tasks"] == 4
    # The gathered table is the CSV, row for row.
    assert len(summary["table"]) == len(list(open(out / "cohort_results.csv"))) - 1
    assert all(r["subject"] in cohort.read_cohort(path).subjects for r in summary["table"])
    for name in TABLES:
        assert filecmp.cmp(root / "single" / name, out / name, shallow=False), name
    for sid in cohort.read_cohort(path).subjects:
        a = root / "single" / "subjects" / sid / "results.csv"
        b = out / "subjects" / sid / "results.csv"
        assert filecmp.cmp(a, b, shallow=False), sid


def test_dask_rerun_skips_finished_subjects(single, cluster):
    path, root, _ = single
    out = root / "dask-rerun"
    first = cohort.run_dask(path, str(out), client=cluster)
    assert first["done"] == 4
    again = cohort.run_dask(path, str(out), client=cluster)
    assert again["skipped"] == 4 and again["done"] == 0
    for name in TABLES:
        assert filecmp.cmp(out / name, root / "single" / name, shallow=False), name
    forced = cohort.run_dask(path, str(out), client=cluster, force=True)
    assert forced["done"] == 4


def test_a_broken_subject_is_recorded_and_the_others_complete(tmp_path, cluster):
    path = small_cohort(tmp_path / "input", broken=[1])
    summary = cohort.run_dask(path, str(tmp_path / "out"), client=cluster)
    assert summary["failed"] == 1 and summary["done"] == 3
    failed = [s for s in summary["subjects"] if s["status"] == "failed"]
    assert len(failed) == 1
    ids = cohort.read_cohort(path).subjects
    assert failed[0]["id"] == ids[1]
    assert failed[0]["error"]  # the message names the broken file
    assert any(part in failed[0]["error"] for part in (".xyz", ".ply", ".txt", ".csv")), failed[0]["error"]
    assert os.path.exists(tmp_path / "out" / "subjects" / (ids[1] + ".failed.json"))
    assert all(r["subject"] != ids[1] for r in summary["table"])


def test_a_bad_cohort_file_fails_before_any_task(tmp_path, cluster):
    bad = tmp_path / "bad.json"
    bad.write_text('{"subjects": [{"id": "a", "scene": "a.json"}, {"id": "a", "scene": "b.json"}]}')
    with pytest.raises(carpus.InvalidInput, match="bad.json"):
        cohort.run_dask(str(bad), str(tmp_path / "out"), client=cluster)
    assert not (tmp_path / "out").exists()


def test_run_subject_and_summarize_check_their_arguments(single, tmp_path):
    path, _, _ = single
    with pytest.raises(carpus.InvalidInput, match="out of range"):
        cohort.run_subject(path, 99, str(tmp_path))
    with pytest.raises(carpus.InvalidInput, match="status"):
        cohort.summarize_cohort(path, str(tmp_path), [{"id": "x", "status": "maybe"}])


def test_the_task_pickles_by_reference():
    import pickle

    assert pickle.loads(pickle.dumps(cohort._subject_task)) is cohort._subject_task
