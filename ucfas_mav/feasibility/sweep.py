"""Sweeps: grids and seeded random draws of scenarios, gains, initial errors and controllers.

A sweep spec (TOML, :func:`load_spec`)::

    reference = "hover"            # a make_trajectory name; [reference_options] its keyword arguments
    vehicle = "paper"              # "paper", "bundled", or a VehicleParams TOML file
    duration_s = 4.0
    rate_hz = 250.0
    settle_s = 2.0                 # metrics after this time
    seed = 0
    draws = 1000                   # random draws per grid point (0: the grid alone)
    chunk = 250                    # cases per task
    [bounds]                       # derive_bounds options for the analytic verdict (roea column)
    tilt_max_deg = 35.0
    [grid]                         # lists; their Cartesian product
    controller = ["ucfas", "geometric"]
    mass_scale = [1.0, 1.1]
    pole_scale = [1.0, 1.5]        # every closed-loop pole of the paper's gains times this
    [random]                       # [low, high]: uniform per draw
    "initial_position_error_ned_m.0" = [-2.0, 2.0]

Keys of ``grid`` and ``random``: ``controller``, ``pole_scale``, any numeric
:class:`~ucfas_mav.simulation.Scenario` field, or a component ``field.i`` of a vector field.

Each case is a pure function of its spec (:func:`run_chunk`): the draw of case ``(g, d)``
comes from ``default_rng([seed, g, d])`` and the scenario's own seed (gusts) from the same
triple, so results do not depend on chunking, scheduling or machine. UC-FAS cases run
batched (:func:`~ucfas_mav.feasibility.batch.simulate_batch`), the others one by one
(:func:`~ucfas_mav.simulation.simulate`). Each UC-FAS-family case also gets the analytic
verdict of its start (``roea``: 0 inside R, 1 violated, 2 unproven) for the empirical
region-of-attraction comparison.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable, Iterable
from dataclasses import dataclass, fields, replace
from pathlib import Path
from typing import Any

import numpy as np

from ucfas_mav.core.errors import UcfasError
from ucfas_mav.core.gains import UCFASGains
from ucfas_mav.core.params import VehicleParams
from ucfas_mav.core.toml_file import read_toml
from ucfas_mav.simulation import Scenario

__all__ = [
    "BUNDLED_VEHICLE",
    "DASK_WORKER_CONFIG",
    "SweepError",
    "SweepSpec",
    "cases_of",
    "chunks_of",
    "load_spec",
    "run_chunk",
]

#: The bundled vehicle's controller parameters (sim_vehicle/profiles/default.toml: 4 rotors of
#: 3e-6 N s^2 up to 1100 rad/s, arm 0.17 m, moment coefficient 4.8e-8 N m s^2).
BUNDLED_VEHICLE = VehicleParams(
    mass_kg=0.625,
    gravity_mps2=9.8,
    inertia_kgm2=(0.0019005, 0.0019536, 0.0036894),
    thrust_min_n=0.0,
    thrust_max_n=14.52,
    torque_max_nm=(0.736, 0.736, 0.098),
)
#: dask.distributed settings for sweep workers (``dask.config.set`` before starting them, or the
#: environment, e.g. ``DASK_DISTRIBUTED__WORKER__PROFILE__ENABLED=False``). With the defaults a worker's
#: background threads (the statistical profiler every 10 ms, the event-loop tick every 20 ms, the system
#: monitor every 500 ms, the memory monitor every 100 ms) took about 20 % on top of a CPU-bound chunk's
#: own CPU time (and GIL hand-offs from it); with these about 3 % (a 100-case chunk, 3 times, one
#: worker). ``scheduler="local"`` starts its workers with them; start remote workers with them too.
DASK_WORKER_CONFIG = {
    "distributed.worker.profile.enabled": False,
    "distributed.admin.tick.interval": "1s",
    "distributed.admin.system-monitor.interval": "5s",
    "distributed.worker.memory.monitor-interval": "2s",
}
_UCFAS = ("ucfas",)
_CONTROLLERS = ("ucfas", "ucfas-integral", "geometric", "cascade")
_SPEC_KEYS = {
    "reference",
    "reference_options",
    "vehicle",
    "duration_s",
    "rate_hz",
    "settle_s",
    "seed",
    "draws",
    "chunk",
    "bounds",
    "grid",
    "random",
    "name",
}
_SCENARIO_FIELDS = {f.name for f in fields(Scenario)}
#: Metric columns of every case, after the case's own parameters.
METRICS = (
    "position_rms_m",
    "position_max_m",
    "final_error_m",
    "tilt_max_deg",
    "saturated_fraction",
    "guarded_fraction",
    "diverged",
    "divergence_time_s",
    "converged",
    "roea",
)


class SweepError(UcfasError, ValueError):
    """A malformed sweep spec: a clear message naming the key."""


@dataclass(frozen=True)
class SweepSpec:
    """A parsed sweep spec (see the module docstring)."""

    reference: str
    reference_options: dict[str, Any]
    vehicle: VehicleParams
    duration_s: float
    rate_hz: float
    settle_s: float
    seed: int
    draws: int
    chunk: int
    bounds: dict[str, float]
    grid: dict[str, list[Any]]
    random: dict[str, tuple[float, float]]

    @property
    def grid_points(self) -> list[dict[str, Any]]:
        """Every combination of the grid values (one empty point without a grid)."""
        keys = list(self.grid)
        return [dict(zip(keys, combo)) for combo in itertools.product(*(self.grid[k] for k in keys))]

    @property
    def total_cases(self) -> int:
        return len(self.grid_points) * max(self.draws, 1)


def _check_key(key: str, where: str) -> None:
    if key in ("controller", "pole_scale"):
        return
    name, _, idx = key.partition(".")
    if name not in _SCENARIO_FIELDS or name in ("start", "seed"):
        raise SweepError(
            f"[{where}] {key!r} is not a sweep parameter (controller, pole_scale, or a numeric "
            "Scenario field such as mass_scale or initial_position_error_ned_m.0)"
        )
    vec = isinstance(getattr(Scenario(), name), tuple)
    if vec and idx not in ("0", "1", "2"):
        raise SweepError(f"[{where}] {key!r}: {name} is a vector; name a component, e.g. {name}.0")
    if not vec and idx:
        raise SweepError(f"[{where}] {key!r}: {name} is a number, it has no components")


def spec_from_dict(data: dict[str, Any], base_dir: Path | None = None) -> SweepSpec:
    """Validate a spec mapping (as read from TOML)."""
    unknown = set(data) - _SPEC_KEYS
    if unknown:
        raise SweepError(f"unknown sweep key(s): {', '.join(sorted(unknown))}")
    vehicle = data.get("vehicle", "paper")
    if vehicle == "paper":
        params = VehicleParams.paper()
    elif vehicle == "bundled":
        params = BUNDLED_VEHICLE
    else:
        path = Path(vehicle)
        if base_dir is not None and not path.is_absolute():
            path = base_dir / path
        params = VehicleParams.load_toml(path)

    def num(key: str, default: float, positive: bool = True) -> float:
        v = data.get(key, default)
        if (
            isinstance(v, bool)
            or not isinstance(v, (int, float))
            or not math.isfinite(v)
            or (positive and v <= 0)
        ):
            raise SweepError(f"{key} must be a {'positive ' if positive else ''}number, got {v!r}")
        return float(v)

    def integer(key: str, default: int, low: int) -> int:
        v = data.get(key, default)
        if isinstance(v, bool) or not isinstance(v, int) or v < low:
            raise SweepError(f"{key} must be an integer >= {low}, got {v!r}")
        return v

    grid = data.get("grid", {})
    rnd = data.get("random", {})
    if not isinstance(grid, dict) or not isinstance(rnd, dict):
        raise SweepError("[grid] and [random] must be tables")
    for k, v in grid.items():
        _check_key(k, "grid")
        if not isinstance(v, list) or not v:
            raise SweepError(f"[grid] {k} must be a non-empty list, got {v!r}")
        if k == "controller":
            bad = [c for c in v if c not in _CONTROLLERS]
            if bad:
                raise SweepError(f"[grid] controller: unknown {bad}; choose from {', '.join(_CONTROLLERS)}")
        elif not all(isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) for x in v):
            raise SweepError(f"[grid] {k} must be a list of numbers, got {v!r}")
    ranges: dict[str, tuple[float, float]] = {}
    for k, v in rnd.items():
        _check_key(k, "random")
        if k == "controller":
            raise SweepError("[random] controller: controllers are swept on the [grid]")
        ok = (
            isinstance(v, list)
            and len(v) == 2
            and all(isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) for x in v)
        )
        if not ok or v[0] > v[1]:
            raise SweepError(f"[random] {k} must be [low, high] with low <= high, got {v!r}")
        ranges[k] = (float(v[0]), float(v[1]))
    overlap = set(grid) & set(ranges)
    if overlap:
        raise SweepError(f"{', '.join(sorted(overlap))} is both on the [grid] and in [random]")
    bounds = data.get("bounds", {})
    if not isinstance(bounds, dict):
        raise SweepError("[bounds] must be a table")
    opts = data.get("reference_options", {})
    if not isinstance(opts, dict):
        raise SweepError("[reference_options] must be a table")
    spec = SweepSpec(
        reference=str(data.get("reference", "hover")),
        reference_options=dict(opts),
        vehicle=params,
        duration_s=num("duration_s", 4.0),
        rate_hz=num("rate_hz", 250.0),
        settle_s=num("settle_s", 2.0, False),
        seed=integer("seed", 0, 0),
        draws=integer("draws", 0, 0),
        chunk=integer("chunk", 250, 1),
        bounds=dict(bounds),
        grid={k: list(v) for k, v in grid.items()},
        random=ranges,
    )
    if spec.draws > 0 and not spec.random:
        raise SweepError("draws > 0 needs a [random] table")
    _trajectory(spec)  # the reference must build
    return spec


def load_spec(path: str | Path) -> SweepSpec:
    """Read and validate a sweep spec TOML file."""
    p = Path(path)
    return spec_from_dict(read_toml(p, SweepError, "sweep spec"), p.parent)


def _trajectory(spec: SweepSpec) -> Any:
    from ucfas_mav.reference.trajectories import make_trajectory

    opts = dict(spec.reference_options)
    opts.setdefault("duration_s", spec.duration_s)
    try:
        return make_trajectory(spec.reference, **opts)
    except (TypeError, ValueError) as exc:
        raise SweepError(f"reference {spec.reference!r}: {exc}") from None


def cases_of(spec: SweepSpec, grid_index: int, draws: Iterable[int]) -> list[dict[str, Any]]:
    """The cases ``(grid_index, d)`` for the draws ``d``: the grid point's values plus the seeded draw."""
    point = spec.grid_points[grid_index]
    out = []
    for d in draws:
        case: dict[str, Any] = {
            "case": grid_index * max(spec.draws, 1) + d,
            "grid_index": grid_index,
            "draw": d,
        }
        case.update(point)
        if spec.random:
            rng = np.random.default_rng([spec.seed, grid_index, d])
            for k, (lo, hi) in spec.random.items():
                case[k] = float(rng.uniform(lo, hi))
        out.append(case)
    return out


def chunks_of(spec: SweepSpec) -> list[tuple[int, int, int]]:
    """Tasks as ``(grid_index, first draw, end draw)``; a task never spans two grid points."""
    n = max(spec.draws, 1)
    return [
        (g, a, min(a + spec.chunk, n)) for g in range(len(spec.grid_points)) for a in range(0, n, spec.chunk)
    ]


def _scenario(case: dict[str, Any], seed: int) -> Scenario:
    changes: dict[str, Any] = {"seed": seed}
    vecs: dict[str, list[float]] = {}
    for k, v in case.items():
        name, _, idx = k.partition(".")
        if name not in _SCENARIO_FIELDS:
            continue
        if idx:
            vecs.setdefault(name, list(getattr(Scenario(), name)))[int(idx)] = v
        else:
            changes[name] = v
    for name, vec in vecs.items():
        changes[name] = tuple(vec)
    if ("wind_ned_mps" in changes or changes.get("gust_std_mps", 0) > 0) and changes.get("drag_nspm", 0) <= 0:
        changes["drag_nspm"] = 0.1
    return replace(Scenario(), **changes)


def _gains(case: dict[str, Any]) -> UCFASGains:
    s = float(case.get("pole_scale", 1.0))
    if s == 1.0:
        return UCFASGains.paper()
    return UCFASGains.from_poles(z=[-4 * s, -5 * s], yaw=[-4 * s, -5 * s], x=[-5 * s, -6 * s, -7 * s, -8 * s])


def run_chunk(spec: SweepSpec, task: tuple[int, int, int]) -> list[dict[str, Any]]:
    """Evaluate one task's cases; a pure function of ``(spec, task)`` returning one small row per case."""
    from ucfas_mav.control.ucfas import UCFASController
    from ucfas_mav.core.types import VehicleState
    from ucfas_mav.feasibility.batch import simulate_batch
    from ucfas_mav.feasibility.bounds import derive_bounds
    from ucfas_mav.feasibility.membership import FeasibilityProblem, error_of_state
    from ucfas_mav.simulation import reference_attitude, simulate

    g_idx, a, b = task
    cases = cases_of(spec, g_idx, range(a, b))
    traj = _trajectory(spec)
    params = spec.vehicle
    seeds = [int(np.random.SeedSequence([spec.seed, g_idx, c["draw"]]).generate_state(1)[0]) for c in cases]
    scs = [_scenario(c, s) for c, s in zip(cases, seeds)]
    controller = cases[0].get("controller", "ucfas")
    gains = _gains(cases[0])
    rows: list[dict[str, Any]] = [dict(c) for c in cases]
    if controller in _UCFAS:
        res = simulate_batch(
            traj,
            [params] * len(cases),
            scs,
            gains=gains,
            duration_s=spec.duration_s,
            rate_hz=spec.rate_hz,
            settle_s=spec.settle_s,
        )
        cols = {
            "position_rms_m": res.position_rms_m,
            "position_max_m": res.position_max_m,
            "final_error_m": res.final_error_m,
            "tilt_max_deg": res.tilt_max_deg,
            "saturated_fraction": res.saturated_fraction,
            "guarded_fraction": res.guarded_fraction,
            "diverged": res.diverged,
            "divergence_time_s": res.divergence_time_s,
        }
        for i, row in enumerate(rows):
            for k, v in cols.items():
                row[k] = bool(v[i]) if k == "diverged" else float(v[i])
    else:
        from ucfas_mav.control.factory import make_controller

        for row, sc in zip(rows, scs):
            ctrl = make_controller(controller, params, rate_hz=spec.rate_hz)
            r = simulate(ctrl, traj, params, duration_s=spec.duration_s, rate_hz=spec.rate_hz, scenario=sc)
            err = np.linalg.norm(r.position_error_ned_m, axis=1)
            late = r.time_s >= spec.settle_s
            tilt = np.degrees(
                np.arccos(np.clip(np.cos(r.euler_rad[:, 0]) * np.cos(r.euler_rad[:, 1]), -1, 1))
            )
            row.update(
                position_rms_m=float(np.sqrt(np.mean(err[late] ** 2))) if late.any() else math.nan,
                position_max_m=float(err[late].max()) if late.any() else math.nan,
                final_error_m=float(err[-1]),
                tilt_max_deg=float(tilt.max()),
                saturated_fraction=float(r.saturated.mean()),
                guarded_fraction=float(((r.limits & 0b11100000) != 0).mean()),
                diverged=bool(r.divergence),
                divergence_time_s=math.nan if r.divergence_time_s is None else float(r.divergence_time_s),
            )
    for row in rows:
        row["converged"] = bool(not row["diverged"] and row["final_error_m"] < 0.1)
        row["controller"] = controller
        row["pole_scale"] = float(cases[0].get("pole_scale", 1.0))
    # the analytic verdict of each start (the linear design's region of exponential attraction)
    opts = dict(spec.bounds)
    if "tilt_max_deg" in opts:
        opts["tilt_max_rad"] = math.radians(opts.pop("tilt_max_deg"))
    try:
        bounds = derive_bounds(params, **opts)
    except (TypeError, ValueError) as exc:
        raise SweepError(f"[bounds]: {exc}") from None
    ref0 = traj.sample(0.0)
    reference = None if spec.reference == "hover" else traj
    problem = FeasibilityProblem(bounds, gains, params.gravity_mps2, reference, yaw_rad=ref0.yaw_rad)
    ctrl = UCFASController(params, gains)
    e0 = np.empty((len(cases), 12))
    for i, sc in enumerate(scs):
        if sc.start == "reference":
            euler0, rates0 = reference_attitude(ref0, params.gravity_mps2)
            vel0 = ref0.velocity_ned_mps
        else:
            euler0, rates0, vel0 = (0.0, 0.0, ref0.yaw_rad), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)
        st = VehicleState(
            0.0,
            tuple(p + e for p, e in zip(ref0.position_ned_m, sc.initial_position_error_ned_m)),
            tuple(v + e for v, e in zip(vel0, sc.initial_velocity_error_ned_mps)),
            tuple(v + e for v, e in zip(euler0, sc.initial_euler_error_rad)),
            tuple(v + e for v, e in zip(rates0, sc.initial_rates_error_frd_radps)),
        )
        e0[i] = error_of_state(ctrl, st, ref0)
    verdict = problem.decide(np.where(np.isfinite(e0), e0, 1e9))
    for row, s in zip(rows, verdict.status.tolist()):
        row["roea"] = int(s)
    return rows


ProgressFn = Callable[[int, int, int], None]


# --- running: resumable, on a local process pool or a Dask cluster -------------------------


def _part_path(out_dir: Path, task: tuple[int, int, int], fmt: str) -> Path:
    return out_dir / "parts" / f"part-{task[0]:05d}-{task[1]:08d}.{fmt}"


def _write_rows(path: Path, rows: list[dict[str, Any]], fmt: str) -> None:
    """Write atomically (temporary file, then rename): an interrupt never leaves half a part."""
    tmp = path.with_suffix(path.suffix + ".tmp")
    if fmt == "parquet":
        import pyarrow as pa
        import pyarrow.parquet as pq

        pq.write_table(pa.Table.from_pylist(rows), tmp)
    else:
        import csv

        with tmp.open("w", newline="") as fh:
            w = csv.DictWriter(fh, fieldnames=list(rows[0]))
            w.writeheader()
            w.writerows(rows)
    tmp.replace(path)


def read_table(path: str | Path) -> dict[str, np.ndarray]:
    """A results table (Parquet or CSV) as columns."""
    p = Path(path)
    if p.suffix == ".parquet":
        import pyarrow.parquet as pq

        t = pq.read_table(p)
        return {name: t.column(name).to_numpy(zero_copy_only=False) for name in t.column_names}
    import csv

    with p.open(newline="") as fh:
        rows = list(csv.DictReader(fh))
    out: dict[str, np.ndarray] = {}
    for k in rows[0] if rows else []:
        vals = [r[k] for r in rows]
        try:
            out[k] = np.array([float(v) if v not in ("True", "False") else v == "True" for v in vals])
        except ValueError:
            out[k] = np.array(vals)
    return out


def _ignore_sigint() -> None:
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent handles Ctrl-C and stops the pool


@dataclass(frozen=True)
class SweepOutcome:
    """What a run did: tasks in all, already done before it, run now; the table and plot paths."""

    tasks: int
    resumed: int
    ran: int
    cases: int
    table: Path
    plots: tuple[Path, ...]
    wall_s: float


class _Progress:
    def __init__(self, total: int, done: int, cases_per: float, stream: Any) -> None:
        self.total, self.done, self.stream = total, done, stream
        self.cases_per = cases_per
        import time

        self.t0 = time.monotonic()
        self.start_done = done
        self.tty = bool(getattr(stream, "isatty", lambda: False)())
        self.last_pct = -1

    def step(self) -> None:
        import time

        self.done += 1
        frac = self.done / self.total if self.total else 1.0
        el = time.monotonic() - self.t0
        ran = self.done - self.start_done
        eta = el / ran * (self.total - self.done) if ran else math.nan
        width = 30
        bar = "#" * int(width * frac) + "." * (width - int(width * frac))
        line = f"[{bar}] {self.done}/{self.total} tasks  {frac:6.1%}  {el:6.1f} s" + (
            f"  eta {eta:5.0f} s" if math.isfinite(eta) else ""
        )
        pct = int(frac * 10)
        if self.tty:
            self.stream.write("\r" + line)
            if self.done == self.total:
                self.stream.write("\n")
        elif pct != self.last_pct or self.done == self.total:
            self.stream.write(line + "\n")
        self.last_pct = pct
        self.stream.flush()


def run_sweep(
    spec: SweepSpec,
    out_dir: str | Path,
    *,
    scheduler: str | None = None,
    jobs: int | None = None,
    fmt: str = "parquet",
    plots: bool = True,
    progress: Any = None,
) -> SweepOutcome:
    """Run every task of ``spec`` not already on disk under ``out_dir``, then write the table and plots.

    Args:
        spec: the sweep.
        out_dir: results directory (``parts/`` holds one file per finished task; a rerun
            skips them, so an interrupted sweep resumes where it stopped).
        scheduler: ``tcp://HOST:PORT`` of a Dask scheduler (``dask.distributed``); ``"local"``: a
            ``LocalCluster`` of ``jobs`` single-threaded worker processes started for this run with
            :data:`DASK_WORKER_CONFIG` (its start-up counted in ``wall_s``); None: a local process
            pool of ``jobs`` workers (default: the CPU count).
        fmt: "parquet" (pyarrow) or "csv".
        progress: a text stream for the progress bar (None: none).

    Raises:
        KeyboardInterrupt: passed on after the pool is stopped (finished parts stay).
    """
    import os
    import time

    if fmt not in ("parquet", "csv"):
        raise SweepError(f"format must be parquet or csv, got {fmt!r}")
    out = Path(out_dir)
    (out / "parts").mkdir(parents=True, exist_ok=True)
    for stale in (out / "parts").glob("*.tmp"):
        stale.unlink()
    tasks = chunks_of(spec)
    todo = [t for t in tasks if not _part_path(out, t, fmt).exists()]
    resumed = len(tasks) - len(todo)
    bar = (
        _Progress(len(tasks), resumed, spec.total_cases / max(len(tasks), 1), progress) if progress else None
    )
    t0 = time.perf_counter()
    if todo:
        if scheduler is not None:
            import contextlib

            import dask
            from distributed import Client, LocalCluster, as_completed

            with contextlib.ExitStack() as stack:
                if scheduler == "local":
                    stack.enter_context(dask.config.set(DASK_WORKER_CONFIG))
                    cluster = stack.enter_context(LocalCluster(
                        n_workers=jobs or os.cpu_count() or 1, threads_per_worker=1, processes=True,
                        dashboard_address=None))
                    scheduler = cluster.scheduler_address
                client = stack.enter_context(Client(scheduler, timeout="20s"))
                futures = {client.submit(run_chunk, spec, t, pure=False): t for t in todo}
                for fut in as_completed(futures):
                    _write_rows(_part_path(out, futures[fut], fmt), fut.result(), fmt)
                    if bar:
                        bar.step()
        else:
            from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait

            workers = jobs or os.cpu_count() or 1
            with ProcessPoolExecutor(max_workers=workers, initializer=_ignore_sigint) as pool:
                pending = {pool.submit(run_chunk, spec, t): t for t in todo}
                try:
                    while pending:
                        done, _ = wait(pending, return_when=FIRST_COMPLETED)
                        for fut in done:
                            task = pending.pop(fut)
                            _write_rows(_part_path(out, task, fmt), fut.result(), fmt)
                            if bar:
                                bar.step()
                except BaseException:
                    for fut in pending:
                        fut.cancel()
                    pool.shutdown(wait=True, cancel_futures=True)
                    raise
    wall = time.perf_counter() - t0
    # the table: every part in task order
    rows: list[dict[str, Any]] = []
    for t in tasks:
        tab = read_table(_part_path(out, t, fmt))
        keys = list(tab)
        rows.extend(dict(zip(keys, vals)) for vals in zip(*(tab[k].tolist() for k in keys)))
    table = out / f"results.{fmt}"
    _write_rows(table, rows, fmt)
    pngs = write_plots(spec, rows, out) if plots else ()
    return SweepOutcome(len(tasks), resumed, len(todo), len(rows), table, pngs, wall)


def write_plots(spec: SweepSpec, rows: list[dict[str, Any]], out_dir: Path) -> tuple[Path, ...]:
    """Summary figures: converged/diverged over the first two random parameters with the analytic verdict,
    and the RMS error distribution per controller."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    paths = []
    keys = list(spec.random)
    if len(keys) >= 1:
        kx = keys[0]
        ky = keys[1] if len(keys) > 1 else None
        fig, ax = plt.subplots(figsize=(5.5, 4.2), dpi=90)
        x = np.array([r[kx] for r in rows])
        y = np.array([r[ky] for r in rows]) if ky else np.array([r["final_error_m"] for r in rows])
        conv = np.array([bool(r["converged"]) for r in rows])
        roea = np.array([int(r["roea"]) for r in rows])
        ax.scatter(x[~conv], y[~conv], s=6, c="tab:red", label="did not converge (nonlinear sim)")
        ax.scatter(x[conv], y[conv], s=6, c="tab:green", label="converged (nonlinear sim)")
        ax.scatter(
            x[roea == 0],
            y[roea == 0],
            s=14,
            facecolors="none",
            edgecolors="k",
            linewidths=0.5,
            label="inside analytic RoEA",
        )
        ax.set_xlabel(kx)
        ax.set_ylabel(ky or "final error [m]")
        ax.legend(fontsize=7, loc="upper right")
        ax.set_title(f"{spec.reference}: {len(rows)} cases", fontsize=9)
        fig.tight_layout()
        p = out_dir / "sweep_region.png"
        fig.savefig(p)
        plt.close(fig)
        paths.append(p)
    fig, ax = plt.subplots(figsize=(5.5, 3.6), dpi=90)
    for name in sorted({r["controller"] for r in rows}):
        v = np.array([r["position_rms_m"] for r in rows if r["controller"] == name], dtype=float)
        v = v[np.isfinite(v) & (v > 0)]
        if v.size:
            ax.hist(np.log10(v), bins=40, alpha=0.6, label=name)
    ax.set_xlabel("log10 position RMS after settle [m]")
    ax.set_ylabel("cases")
    ax.legend(fontsize=7)
    fig.tight_layout()
    p = out_dir / "sweep_rms.png"
    fig.savefig(p)
    plt.close(fig)
    paths.append(p)
    return tuple(paths)
