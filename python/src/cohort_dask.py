# The Dask runner of carpus.cohort. Executed into the carpus.cohort module when carpus is imported
# (embedded at build time by python/CMakeLists.txt), so `_subject_task` pickles by reference as
# carpus.cohort._subject_task and every worker imports carpus itself. One task per subject; the
# client gathers the subjects' statuses and writes the cohort tables (summarize_cohort). Needs
# python3-distributed (Debian); imported only when run_dask is called.


def _subject_task(cohort_path, index, out_dir, force, pictures, meshes):
    """One Dask task: run_subject on the worker (single-threaded; its result is a plain dict)."""
    from carpus import cohort as _cohort

    return _cohort.run_subject(cohort_path, index, out_dir, force=force, pictures=pictures, meshes=meshes)


def _read_table(path):
    import csv

    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def run_dask(cohort, dir, client=None, address=None, force=False, pictures=False, meshes=False):
    """Runs the cohort file `cohort` into folder `dir` on Dask distributed: one task per subject
    (run_subject on a worker), then summarize_cohort here. The outputs equal those of run_cohort /
    `carpus cohort` bit for bit (the tables hold no timings).

    client: a distributed.Client to use (left open). address: a scheduler address
    ("tcp://host:8786") to connect to when no client is given. Neither: a LocalCluster on this
    machine (one single-threaded worker per core), closed at the end. Every worker must see the
    cohort's input files and `dir` under the same paths (a shared file system).

    Returns the summary dict of summarize_cohort, plus "table": the rows of cohort_results.csv as
    dicts of strings, and "tasks": the number of tasks run.
    """
    import os

    from carpus import cohort as _cohort

    cohort = os.path.abspath(os.fspath(cohort))
    dir = os.path.abspath(os.fspath(dir))
    n = _cohort.read_cohort(cohort).n_subjects  # a bad cohort file fails here, before any task
    os.makedirs(dir, exist_ok=True)

    own = None
    if client is None:
        from distributed import Client, LocalCluster

        if address:
            own = client = Client(address)
        else:
            cluster = LocalCluster(threads_per_worker=1, processes=True, dashboard_address=None)
            own = client = Client(cluster)
    try:
        futures = client.map(_subject_task, [cohort] * n, list(range(n)), [dir] * n, [force] * n,
                             [pictures] * n, [meshes] * n, pure=False)
        results = client.gather(futures)
    finally:
        if own is not None:
            cluster = own.cluster
            own.close()
            if cluster is not None and not address:
                cluster.close()
    summary = _cohort.summarize_cohort(cohort, dir, results, pictures=pictures)
    table = os.path.join(dir, "cohort_results.csv")
    summary["table"] = _read_table(table) if os.path.exists(table) else []
    summary["tasks"] = n
    return summary
