"""A 10,000-case Monte-Carlo sweep: wall time on a local process pool and on a local Dask cluster.

The spec is ``docs/sweeps/empirical_roa.toml`` (UC-FAS, bundled vehicle, 4 s per case at 250 Hz,
batched 500 cases per task). Both runs use ``--jobs``/``n_workers`` = the CPU count and start
from an empty results directory; the Dask run goes through a ``distributed.LocalCluster`` with
worker processes. Target: the Dask run within 20 % of the process pool. Also reports the
empirical-vs-analytic comparison of the region of attraction.

Prints a human summary and one JSON object on a line of its own.
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from pathlib import Path

import numpy as np

from ucfas_mav.feasibility.sweep import load_spec, read_table, run_sweep

SPEC = Path(__file__).resolve().parent.parent / "docs" / "sweeps" / "empirical_roa.toml"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    ap.add_argument("--draws", type=int, default=None, help="override the spec's case count")
    args = ap.parse_args()
    spec = load_spec(SPEC)
    if args.draws:
        from dataclasses import replace

        spec = replace(spec, draws=args.draws)
    load0 = os.getloadavg()[0]
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        res = run_sweep(spec, Path(tmp) / "pool", jobs=args.workers, plots=False)
        pool_s = time.perf_counter() - t0
        tab = read_table(res.table)
        from distributed import LocalCluster

        with LocalCluster(
            n_workers=args.workers, threads_per_worker=1, processes=True, dashboard_address=None
        ) as cluster:
            t0 = time.perf_counter()
            run_sweep(spec, Path(tmp) / "dask", scheduler=cluster.scheduler_address, plots=False)
            dask_s = time.perf_counter() - t0
    conv = tab["converged"].astype(bool)
    inside = tab["roea"] == 0
    summary = {
        "bench": "sweep",
        "cases": int(res.cases),
        "workers": args.workers,
        "process_pool_s": round(pool_s, 2),
        "dask_local_cluster_s": round(dask_s, 2),
        "dask_over_pool": round(dask_s / pool_s, 3),
        "load_average_1min_at_start": round(load0, 2),
        "converged_fraction": round(float(conv.mean()), 4),
        "analytic_inside_fraction": round(float(inside.mean()), 4),
        "inside_but_not_converged": int(np.sum(inside & ~conv)),
    }
    print(
        f"sweep of {res.cases} cases on {args.workers} workers: process pool {pool_s:.1f} s, "
        f"Dask LocalCluster {dask_s:.1f} s ({dask_s / pool_s:.2f}x; target <= 1.2x); "
        f"load average {load0:.1f}; converged {conv.mean():.1%}, analytic RoEA {inside.mean():.1%}, "
        f"inside but not converged: {summary['inside_but_not_converged']}"
    )
    print(json.dumps(summary))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
