#!/usr/bin/python3
"""Cohort throughput: one machine (run_cohort, 1 and 2 threads) against Dask distributed (a
LocalCluster of 2 single-threaded worker processes), on the same phantom cohort in one script, and
Dask's scheduling overhead per task (issue #9: under 5% of a subject's work).

    PYTHONPATH=build/python/module /usr/bin/python3 bench/cohort_dask_bench.py [--subjects 8] [--levels 3]

Every run uses force=True (no subject skipped) and its own output folder; the files of all runs are
checked to be identical, so the timings compare the same work. Prints one JSON object.

Overhead per task is measured two ways: (a) round trips of no-op tasks through the same cluster
(submit + run + gather of a task that does nothing: what scheduling costs), and (b) from the cohort
run itself: the Dask wall time minus the subjects' own work divided by the workers, per task.
"""
import argparse
import filecmp
import json
import os
import shutil
import tempfile
import time

from carpus import cohort


def _noop(i):
    return i


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--subjects", type=int, default=8)
    ap.add_argument("--bones", default="sca,lun,cap")
    ap.add_argument("--positions", default="neutral,flex20,ext20")
    ap.add_argument("--levels", type=int, default=3, help="fit levels of the point-cloud bones")
    ap.add_argument("--keep", action="store_true", help="keep the temporary folder")
    args = ap.parse_args()

    from distributed import Client, LocalCluster

    root = tempfile.mkdtemp(prefix="carpus-cohort-bench-")
    try:
        path = cohort.write_phantom_cohort(os.path.join(root, "input"), subjects=args.subjects,
                                           bones=args.bones.split(","), positions=args.positions.split(","))
        with open(path) as f:
            doc = json.load(f)
        doc["fit_levels"] = args.levels
        with open(path, "w") as f:
            json.dump(doc, f, indent=1)

        runs = {}
        for threads in (1, 2):
            out = os.path.join(root, f"single{threads}")
            t = time.perf_counter()
            s = cohort.run_cohort(path, out, threads=threads, force=True)
            runs[f"one_machine_{threads}_threads"] = (time.perf_counter() - t, s, out)

        with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster, \
                Client(cluster) as client:
            client.gather(client.map(_noop, range(4)))  # workers warm
            # (a) no-op round trips
            n_noop = 200
            t = time.perf_counter()
            client.gather(client.map(_noop, range(n_noop), pure=False))
            noop_per_task = (time.perf_counter() - t) / n_noop
            # warm the workers' carpus import
            out = os.path.join(root, "dask")
            t = time.perf_counter()
            s = cohort.run_dask(path, out, client=client, force=True)
            runs["dask_2_workers"] = (time.perf_counter() - t, s, out)

        ref = runs["one_machine_1_threads"][2]
        identical = all(filecmp.cmp(os.path.join(ref, f), os.path.join(r[2], f), shallow=False)
                        for r in runs.values() for f in ("cohort_results.csv", "cohort_summary.csv", "cohort.json"))
        subjects = runs["dask_2_workers"][1]["subjects"]
        work = sum(x["seconds"] for x in subjects)
        per_subject = work / len(subjects)
        dask_wall = runs["dask_2_workers"][0]
        # (b) overhead from the run: wall beyond the subjects' work spread over 2 workers (the
        # summary step is excluded: it is the same in every engine).
        summary_seconds = runs["dask_2_workers"][1]["seconds"]
        overhead_b = max(0.0, (dask_wall - summary_seconds - work / 2.0)) / len(subjects)
        result = {
            "subjects": len(subjects),
            "bones": args.bones.split(","),
            "positions": args.positions.split(","),
            "fit_levels": args.levels,
            "seconds_per_subject": round(per_subject, 3),
            "runs": {k: {"wall_s": round(v[0], 2), "subjects_per_minute": round(60.0 * len(subjects) / v[0], 2),
                         "done": v[1]["done"], "failed": v[1]["failed"]} for k, v in runs.items()},
            "noop_task_round_trip_ms": round(1000 * noop_per_task, 3),
            "overhead_per_task_from_run_s": round(overhead_b, 3),
            "overhead_share_noop": round(noop_per_task / per_subject, 5),
            "overhead_share_from_run": round(overhead_b / per_subject, 4),
            "goal_share": 0.05,
            "identical_outputs": identical,
        }
        print(json.dumps(result, indent=1))
        if not identical:
            raise SystemExit("cohort_dask_bench: the runs' tables differ")
    finally:
        if not args.keep:
            shutil.rmtree(root, ignore_errors=True)


if __name__ == "__main__":
    main()
