"""Running a sweep on Dask: chunks of runs through the compiled batch, metrics back.

:func:`run_sweep` prepares, in this process, one template of the compiled inputs per scenario
(:func:`eha_design.simulate.prepare` on the nominal plant) and the gain vector of every
design point, and checks that the grid changes only gains (one compiled structure serves the
whole sweep). The runs ``i = d * runs + j`` (design point ``d``, plant sample ``j``) are cut
into chunks; each chunk is one Dask task (:func:`run_chunk`) that draws its samples
(:func:`eha_design.sweep.spec.sample_values`), validates them and builds the per-plant inputs
of all of them at once as arrays (:class:`eha_design.model.params.ModelArrays`,
:func:`eha_design.simulate.prepare_variant`), rolls each scenario through the compiled batch
in blocks of :data:`BLOCK` runs and returns only the metrics. The compiled library travels as
its path plus its C source (:class:`eha_design.sim.engine.CompiledRollout`), so a worker never
rebuilds the CasADi graph.

Execution: a ``dask.distributed`` ``Client`` (given), or one connected to ``scheduler``
(an address such as ``tcp://10.0.0.5:8786``), or by default a ``LocalCluster`` with one
single-threaded worker process per CPU this process may use (:func:`local_cluster`: dask's
background work that a batch sweep does not need made rare, :data:`CLUSTER_CONFIG`).
``inline=True`` runs the same
chunks in this process, one after the other (no Dask; for debugging and small robust sets).

Determinism: a run's plant values and noise come from its sample index alone
(:func:`eha_design.sweep.spec.sample_index_rng`), its gains from its design index, and the
batch treats each run independently, so the table is bit-identical for any chunk size and
any number of workers (``tests/test_sweep.py`` checks it).
"""

from __future__ import annotations

import contextlib
import math
import os
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import ParameterError, SimulationError
from ..model.params import ModelArrays
from ..sanitize import one_line
from ..sim.backend import rollout_runner
from ..sim.engine import N_OUT, default_threads
from ..sim.graph import OUT
from ..sim.metrics import trapezoid
from ..sim.references import Sine
from ..sim.run import divergence_limits, prepare, prepare_variant
from . import metrics as bm
from .spec import METRICS, Scenario, SweepSpec, apply_grid_point, sample_values, vary_model
from .stats import YieldEstimate, binomial_interval, rank_drivers

__all__ = ["CLUSTER_CONFIG", "METRICS", "SweepResult", "default_duration", "local_cluster",
           "run_chunk", "run_sweep"]

#: Settling band of the step metrics, as a fraction of the step (the paper's ±1 %).
BAND = 0.01
#: Band of a load step's recovery time, as a fraction of the stroke.
LOAD_BAND = 0.01


def default_duration(design, controller: str, scenario: Scenario) -> float:
    """Simulated time of a scenario [s] from the design's own time scale.

    Three 1 % settling times ``ln(100) / (xi omega_n)`` of the sliding surface (the SMC
    block's xi; the controller's omega_n, the SMC block's for PID), and for a sine at least
    two periods.
    """
    wn = design.dvsmc.omega_n if controller == "dvsmc" else design.smc.omega_n
    t = 3.0 * math.log(100.0) / (design.smc.xi * wn)
    if scenario.kind == "sine":
        t = max(t, 2.0 / scenario.frequency_hz)
    return design.sample_time * math.ceil(t / design.sample_time)


@dataclass
class _ScenarioJob:
    scenario: Scenario
    template: Any            # simulate.Prepared on the nominal plant
    load_step: float         # N, added from load_time on (load-step scenarios)
    load_time: float         # s
    index: int


@dataclass
class _Job:
    """What every task needs (sent once per worker)."""

    model: Any
    distributions: tuple
    seed: int
    runs: int
    gains: np.ndarray        # (design points, ng)
    scenarios: list
    runner: Any
    noise_std: float
    limits: dict
    stroke: float


def _reference(model, scenario: Scenario):
    s = model.cylinder.stroke
    if scenario.kind == "step":
        return (scenario.start + scenario.amplitude) * s, scenario.start * s
    if scenario.kind == "sine":
        return Sine(scenario.amplitude * s, scenario.frequency_hz,
                    center=(scenario.start + scenario.amplitude) * s), scenario.start * s
    return scenario.start * s, scenario.start * s


def _build_job(spec: SweepSpec, backend: str | None = None) -> _Job:

    model, design = spec.model, spec.design
    scen_jobs = []
    runner = None
    for k, sc in enumerate(spec.scenarios):
        ref, x0 = _reference(model, sc)
        duration = spec.duration or default_duration(design, spec.controller, sc)
        tpl = prepare(model, spec.controller, ref, duration, design, x0=x0, law=spec.law,
                      controller_model=model, **spec.options)
        r = rollout_runner(tpl, backend)
        if runner is None:
            runner = r
        elif r is not runner:
            raise SimulationError("scenarios need different compiled structures")
        dF, tl = 0.0, 0.0
        if sc.kind == "load-step":
            rated = model.ratings.pressure * model.cylinder.area
            dF = sc.amplitude * rated
            tl = design.sample_time * math.ceil(sc.load_time_fraction * duration /
                                                design.sample_time)
        scen_jobs.append(_ScenarioJob(sc, tpl, dF, tl, k))
    base = scen_jobs[0].template
    gains = []
    for point in spec.grid_points:
        d = apply_grid_point(design, point) if point else design
        if point:
            sc0 = spec.scenarios[0]
            ref, x0 = _reference(model, sc0)
            p = prepare(model, spec.controller, ref, float(base.time[-1]), d, x0=x0,
                        law=spec.law, controller_model=model, **spec.options)
            same = (p.structure == base.structure and p.sample_time == base.sample_time
                    and np.array_equal(p.xc0, base.xc0) and np.array_equal(p.cm, base.cm)
                    and np.array_equal(p.aux, base.aux))
            if not same:
                raise ParameterError(f"design grid point {point}: it changes more than the "
                                     "controller gains (structure, sample time, controller "
                                     "model, limits or initial state); a sweep grids gains "
                                     "only")
            gains.append(p.gains)
        else:
            gains.append(base.gains.copy())  # prepare's gains (the cascade law's data too)
    return _Job(model, tuple(spec.parameters), spec.seed, spec.runs, np.array(gains),
                scen_jobs, runner, spec.noise_std, divergence_limits(model),
                model.cylinder.stroke)


def _noise(job: _Job, j: np.ndarray, k: int, n: int) -> np.ndarray:
    out = np.empty((j.size, n))
    for r, jj in enumerate(j):
        ss = np.random.SeedSequence(job.seed, spawn_key=(int(jj), 1 + k))
        out[r] = np.random.default_rng(ss).normal(0.0, job.noise_std, n)
    return out


#: Runs per compiled call inside a task: a block's states, outputs and metric temporaries
#: stay in the CPU cache and reuse their memory (``python benchmarks/bench_sweep.py --blocks``
#: measures the CPU per run against the block size).
BLOCK = 64


def run_chunk(job: _Job, start: int, stop: int, *, block: int = BLOCK
              ) -> dict[str, np.ndarray]:
    """Metrics of runs ``start .. stop - 1`` (the body of one Dask task).

    The plant samples of the chunk are drawn, validated and turned into the compiled inputs
    as arrays (:class:`eha_design.model.params.ModelArrays`,
    :func:`eha_design.sim.run.prepare_variant`), then rolled and measured in blocks of
    ``block`` runs; each run's numbers depend on its own index only.
    """
    idx = np.arange(start, stop, dtype=np.int64)
    d_idx, j_idx = idx // job.runs, idx % job.runs
    uniq, inverse = np.unique(j_idx, return_inverse=True)
    out: dict[str, np.ndarray] = {"run": idx, "design": d_idx, "sample": j_idx}
    plants = job.model
    if job.distributions:
        vals = sample_values(job.model, job.distributions, job.seed, uniq)
        plants = ModelArrays(job.model, vals)
        bad = plants.first_invalid()
        if bad is not None:  # the field's own message, naming the sample
            vary_model(job.model, {k: float(v[bad]) for k, v in vals.items()}, int(uniq[bad]))
            raise AssertionError(f"ModelArrays.first_invalid flagged sample {uniq[bad]}, "
                                 "which the model accepts")
        for key, v in vals.items():
            out[key] = v[inverse]
    gains = job.gains[d_idx] if len(job.gains) > 1 else job.gains[0]
    for sj in job.scenarios:
        tpl = sj.template
        var = prepare_variant(tpl, plants)
        # per-run rows (a shared 1-D input stays shared: stride 0 in the compiled call)
        xc0, p, aux, fl = (a[inverse] if a.ndim == 2 else a
                           for a in (var.xc0, var.p, var.aux, var.F_L))
        if sj.load_step:
            fl = fl + sj.load_step * (tpl.time >= sj.load_time)
        parts = []
        n_block = min(block, idx.size)
        bufs = (np.empty((n_block, tpl.time.size, xc0.shape[-1])),
                np.empty((n_block, tpl.time.size, N_OUT)))
        for a in range(0, idx.size, block):
            rows = slice(a, min(a + block, idx.size))

            def rows_of(arr, ndim=1, rows=rows):
                return arr[rows] if arr.ndim > ndim else arr

            noise = (_noise(job, j_idx[rows], sj.index, tpl.time.size) if job.noise_std > 0
                     else tpl.noise)
            x0 = np.broadcast_to(rows_of(xc0), (rows.stop - rows.start, xc0.shape[-1]))
            X, O, done = job.runner.run(x0, tpl.ref, rows_of(fl), noise, rows_of(p),
                                        rows_of(gains), tpl.cm, rows_of(aux), threads=1,
                                        out=bufs)
            parts.append(_metrics(job, sj, tpl.time, x0, X, O, done, tpl.ref[:, 0]))
        for name in parts[0]:
            out[f"{sj.scenario.name}/{name}"] = np.concatenate([q[name] for q in parts])
    return out


def _metrics(job: _Job, sj: _ScenarioJob, t, xc0, X, O, done, ref) -> dict[str, np.ndarray]:
    """Metrics of one block: ``X`` the states after each sample, so the state at ``t_k`` is
    ``xc0`` for k = 0 and ``X[:, k - 1]`` after; only the plant states are read."""
    K = X.shape[1]
    states = np.concatenate([xc0[:, None, :5], X[:, :-1, :5]], axis=1)
    x = states[:, :, 0]
    B = x.shape[0]
    # a run whose state became non-finite stopped there (NaN after): done < K exactly when
    # a non-finite state falls at one of t_1 .. t_K-1 (the compiled loop checks every state)
    diverged = done < K
    with np.errstate(invalid="ignore"):
        for j, lim in job.limits.items():
            diverged |= (np.abs(states[:, :, j]) > lim).any(axis=1)
    stroke = job.stroke
    with np.errstate(invalid="ignore"):
        outside = ((x < -1e-6) | (x > stroke + 1e-6)).any(axis=1)
    e = ref[None, :] - x
    m: dict[str, np.ndarray] = {}
    if sj.scenario.kind == "step":
        y0 = x[:, 0]
        target = np.full(B, ref[-1])
        step = target - y0
        m["overshoot_m"], m["overshoot_pct"] = bm.overshoot(x, y0, target)
        m["settling_time_s"] = bm.last_entry(t, x, target, BAND, step)
        m["settling_time_first_entry_s"] = bm.first_entry(t, x, target, BAND, step)
        m["rise_time_s"] = bm.rise_time(t, x, y0, target)
        m["steady_state_error_m"] = bm.steady_state_error(t, x, target, 0.1 * (t[-1] - t[0]))
    if sj.scenario.kind == "load-step":
        after = t >= sj.load_time
        ta = t[after]
        tol = np.full(B, LOAD_BAND * stroke / BAND)  # band * step = LOAD_BAND * stroke
        rec = bm.last_entry(ta, x[:, after], np.full(B, ref[-1]), BAND, tol)
        m["recovery_time_s"] = rec
    m["max_error_m"] = np.max(np.abs(e), axis=1)
    m["iae_m_s"] = trapezoid(np.abs(e), t, axis=1)
    m["rmse_m"] = np.sqrt(bm.time_average(t, e * e))
    m["final_error_m"] = np.abs(e[:, -1])
    m["max_current_A"] = np.max(np.abs(states[:, :, 4]), axis=1)
    m["max_voltage_V"] = np.max(np.abs(O[:, :, OUT["voltage"]]), axis=1)
    m["max_pressure_Pa"] = np.max(np.abs(states[:, :, 2]), axis=1)
    for k in m:
        m[k] = np.where(diverged, np.nan, m[k])
    m["diverged"] = diverged.astype(float)
    m["outside_stroke"] = outside.astype(float)
    return m


# --------------------------------------------------------------------------- execution


def _chunks(n: int, size: int) -> list[tuple[int, int]]:
    return [(a, min(a + size, n)) for a in range(0, n, size)]


class _Progress:
    """A one-line text progress bar on stderr."""

    def __init__(self, total: int, enabled: bool, stream=None):
        self.total, self.done, self.enabled = total, 0, enabled
        self.stream = stream or sys.stderr
        self.t0 = time.perf_counter()
        self.tty = getattr(self.stream, "isatty", lambda: False)()
        self.last_tenth = -1

    def update(self, n: int) -> None:
        self.done += n
        if not self.enabled:
            return
        frac = self.done / self.total
        tenth = int(10 * frac)
        if not self.tty and tenth == self.last_tenth and self.done < self.total:
            return
        self.last_tenth = tenth
        bar = "#" * int(30 * frac) + "." * (30 - int(30 * frac))
        line = (f"sweep [{bar}] {100 * frac:5.1f} % {self.done}/{self.total} runs "
                f"{time.perf_counter() - self.t0:6.1f} s")
        self.stream.write(("\r" + line) if self.tty else line + "\n")
        if self.tty and self.done >= self.total:
            self.stream.write("\n")
        self.stream.flush()


def _default_workers() -> int:
    return default_threads()


#: ``dask`` settings of the sweep's own ``LocalCluster`` (:func:`local_cluster`): the periodic
#: background work of the scheduler, the nannies and the workers made rare. With dask's
#: defaults a warmed, idle 2-worker cluster took 0.15-0.16 of a core (each worker's
#: statistical profiler sampling its task thread at 100 Hz, the nannies' memory monitor at
#: 10 Hz, every event loop's tick at 50 Hz, the system monitor at 2 Hz), with these
#: 0.026-0.034 (``benchmarks/bench_sweep.py``, benchmarks/README.md): on a machine with one
#: core per worker that share is taken from the workers, while one worker has it for free on
#: an idle core. Work stealing stays on.
CLUSTER_CONFIG = {
    "distributed.worker.profile.enabled": False,
    "distributed.worker.memory.monitor-interval": "1s",
    "distributed.admin.system-monitor.interval": "2s",
    "distributed.admin.tick.interval": "500ms",
}


def local_cluster(n_workers: int | None = None):
    """The ``distributed.LocalCluster`` that :func:`run_sweep` starts when given neither a
    client nor a scheduler: ``n_workers`` single-threaded worker processes (default: the CPUs
    this process may use), a dashboard on any free port, :data:`CLUSTER_CONFIG`. The caller
    closes it (it is a context manager)."""
    import dask
    from dask.distributed import LocalCluster

    nw = _default_workers() if n_workers is None else n_workers
    if isinstance(nw, bool) or not isinstance(nw, int) or nw < 1:
        raise ParameterError(f"n_workers must be >= 1 (a whole number); received {n_workers!r}")
    saved = dict(os.environ)
    try:
        with dask.config.set(CLUSTER_CONFIG):  # the nannies hand it to their worker processes
            return LocalCluster(n_workers=nw, threads_per_worker=1, processes=True,
                                dashboard_address=":0")  # any free port: shared hosts
    finally:
        _restore_environment(saved)


def _restore_environment(saved: dict[str, str]) -> None:
    """Put ``os.environ`` back as ``saved``. A ``distributed`` nanny writes its
    ``pre-spawn-environ`` (``OMP_NUM_THREADS=1``, ``MALLOC_TRIM_THRESHOLD_``,
    ``PYTHONHASHSEED``, ...) into this process's environment before it spawns its worker, and
    leaves it there: every process this one starts later would run with one BLAS thread. The
    worker processes have inherited it by the time ``LocalCluster`` returns; a nanny that
    restarts its worker applies its own copy again, not ``os.environ``."""
    for k in set(os.environ) - set(saved):
        del os.environ[k]
    for k, v in saved.items():
        if os.environ.get(k) != v:
            os.environ[k] = v


def _stop_heartbeat(dask_worker) -> bool:
    """Stop this worker's heartbeat to the scheduler; True if it had one running."""
    pc = dask_worker.periodic_callbacks.get("heartbeat")
    running = pc is not None and pc.is_running()
    if pc is not None:
        pc.stop()
    return running


def stop_heartbeats(client) -> None:
    """Stop the heartbeat of every worker of ``client``'s cluster before closing that cluster.

    Only for a cluster this process started and is about to close (the workers of a scheduler
    given by address must keep theirs). A ``distributed`` worker stops its periodic heartbeat
    late in its own ``close``. A heartbeat that starts in that window connects to a scheduler
    that is already terminating, is cancelled when the worker's connection pool closes, and is
    logged as an ERROR with a 40-line traceback on stderr ("Failed to communicate with
    scheduler during heartbeat"). Seen once on CI in the sweep of ``test_no_compiler.py``
    (1 in the runs on record; not reproduced in 18 repeats here). Stopped first, while the
    scheduler still answers, no heartbeat can start in that window. Best effort: a worker that
    is already gone is not an error at this point (every result has arrived or the sweep has
    already raised), so a failure to reach one is ignored and the close goes on."""
    with contextlib.suppress(Exception):  # closing goes on; the sweep's outcome is decided
        client.run(_stop_heartbeat)


def close_cluster(client) -> None:
    """Close ``client`` and the cluster it was started on (``Client(local_cluster(...))``),
    quietly: the workers' heartbeats are stopped first (:func:`stop_heartbeats`), then the
    client, then the cluster. Use it for a :func:`local_cluster` of your own; a client of a
    scheduler given by address is closed with ``client.close()`` alone."""
    cluster = getattr(client, "cluster", None)
    if cluster is not None:
        stop_heartbeats(client)
    client.close()
    if cluster is not None:
        cluster.close()


def run_sweep(spec: SweepSpec, *, client=None, scheduler: str | None = None,
              n_workers: int | None = None, chunk_size: int | None = None,
              progress: bool = False, inline: bool = False,
              backend: str | None = None) -> SweepResult:
    """Run ``spec`` and return a :class:`SweepResult` (see the module docstring).

    Parameters
    ----------
    client : distributed.Client, optional
        Use this client (it is left open).
    scheduler : str, optional
        Address of an existing Dask scheduler (``tcp://host:port``).
    n_workers : int, optional
        Worker processes of the default ``LocalCluster`` (default: the CPUs available).
    chunk_size : int, optional
        Runs per task (default: about four tasks per worker, 16 to 1000 runs each).
    progress : bool
        Show a text progress bar on stderr.
    inline : bool
        Run the chunks in this process without Dask.
    backend : {"c", "casadi"}, optional
        Rollout of the runs (:func:`eha_design.sim.backend.rollout_runner`; default: C if a
        compiler is found, else CasADi's VM with one warning).
    """
    t0 = time.perf_counter()
    job = _build_job(spec, backend)
    n = spec.total_runs
    own = None
    if inline:
        workers = 1
    elif client is None:
        from dask.distributed import Client

        if scheduler:
            try:
                own = Client(scheduler)
            except OSError as exc:  # refused, unreachable, timed out: the address is wrong
                raise ParameterError(f"scheduler {scheduler!r} (--scheduler): cannot connect "
                                     f"to a Dask scheduler there ({one_line(exc, 200)})"
                                     ) from None
        else:
            own = Client(local_cluster(None if n_workers is None else int(n_workers)))
        client = own
    try:
        if not inline:
            workers = max(1, len(client.nthreads()))
        size = chunk_size or int(min(1000, max(16, math.ceil(n / (4 * workers)))))
        if size < 1:
            raise ParameterError(f"chunk_size must be >= 1; received {chunk_size!r}")
        chunks = _chunks(n, size)
        bar = _Progress(n, progress)
        parts: list[dict | None] = [None] * len(chunks)
        if inline:
            for k, (a, b) in enumerate(chunks):
                parts[k] = run_chunk(job, a, b)
                bar.update(b - a)
        else:
            from dask.distributed import as_completed

            [job_f] = client.scatter([job], broadcast=True, hash=False)
            futures = [client.submit(run_chunk, job_f, a, b, pure=False) for a, b in chunks]
            order = {f.key: k for k, f in enumerate(futures)}
            for fut in as_completed(futures):
                k = order[fut.key]
                parts[k] = fut.result()
                bar.update(chunks[k][1] - chunks[k][0])
                fut.release()
    finally:
        if own is not None:  # a scheduler's cluster is not ours: close_cluster leaves it be
            close_cluster(own)
    columns = {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
    return SweepResult(spec, columns, time.perf_counter() - t0, workers,
                       [p for p in spec.grid_points])


# --------------------------------------------------------------------------- results


@dataclass
class SweepResult:
    """The per-run table of a sweep and what follows from it.

    ``columns``: ``run``, ``design`` (grid-point index), ``sample`` (plant-sample index), one
    column per sampled parameter (its ``"section.key"``, SI), and ``"SCENARIO/METRIC"`` for
    every scenario and metric (:data:`METRICS`); :attr:`passed` says which runs met every
    spec. ``wall_s`` is the time of :func:`run_sweep` (preparation, runs, metrics).
    """

    spec: SweepSpec
    columns: dict[str, np.ndarray]
    wall_s: float
    workers: int
    grid_points: list = field(default_factory=list)

    def __len__(self) -> int:
        return int(self.columns["run"].size)

    @property
    def parameter_columns(self) -> list[str]:
        """The sampled parameters' column names."""
        return [d.key for d in self.spec.parameters]

    def metric(self, metric: str, scenario: str | None = None) -> np.ndarray:
        """One metric column (``scenario`` default: the only or first scenario having it)."""
        names = [s.name for s in self.spec.scenarios]
        for sc in ([scenario] if scenario else names):
            key = f"{sc}/{metric}"
            if key in self.columns:
                return self.columns[key]
        raise ParameterError(f"no metric {metric!r} for scenario {scenario or names!r}; "
                             f"columns: {sorted(k for k in self.columns if '/' in k)}")

    def spec_pass(self) -> dict[str, np.ndarray]:
        """``{spec or check: bool per run}``: no divergence, stay in the stroke, each spec."""
        out = {}
        names = [s.name for s in self.spec.scenarios]
        out["no divergence"] = np.all([self.columns[f"{n}/diverged"] == 0 for n in names],
                                      axis=0)
        out["within stroke"] = np.all([self.columns[f"{n}/outside_stroke"] == 0
                                       for n in names], axis=0)
        for s in self.spec.specs:
            scen = [s.scenario] if s.scenario else [n for n in names
                                                    if f"{n}/{s.metric}" in self.columns]
            if not scen:
                raise ParameterError(f"spec {s}: no scenario of the sweep has metric "
                                     f"{s.metric!r}")
            out[str(s)] = np.all([s.passes(self.columns[f"{n}/{s.metric}"]) for n in scen],
                                 axis=0)
        return out

    @property
    def passed(self) -> np.ndarray:
        """Runs that met every spec (and neither diverged nor left the stroke)."""
        return np.all(list(self.spec_pass().values()), axis=0)

    def yield_(self, design: int | None = None, *, confidence: float = 0.95,
               method: str = "clopper-pearson") -> YieldEstimate:
        """Fraction of runs passing, with its confidence interval (over the plant samples of
        grid point ``design``, or over all runs)."""
        ok = self.passed
        if design is not None:
            ok = ok[self.columns["design"] == design]
        return binomial_interval(int(ok.sum()), int(ok.size), confidence=confidence,
                                 method=method)

    def design_yields(self, **kw) -> list[YieldEstimate]:
        """:meth:`yield_` of every grid point, in grid order."""
        return [self.yield_(d, **kw) for d in range(len(self.grid_points))]

    def design_values(self, metric: str, scenario: str | None = None,
                      statistic: str = "median") -> np.ndarray:
        """``statistic`` (median, mean, max, min) of a metric per grid point (NaN-aware)."""
        fn = {"median": np.nanmedian, "mean": np.nanmean, "max": np.nanmax,
              "min": np.nanmin}.get(statistic)
        if fn is None:
            raise ParameterError(f"statistic must be median, mean, max or min; received "
                                 f"{statistic!r}")
        v, d = self.metric(metric, scenario), self.columns["design"]
        with np.errstate(all="ignore"):
            import warnings

            with warnings.catch_warnings(record=True):
                return np.array([fn(v[d == k]) if np.isfinite(v[d == k]).any() else np.nan
                                 for k in range(len(self.grid_points))])

    def drivers(self, metric: str | None = None, scenario: str | None = None):
        """Spearman rank correlation of each sampled parameter with failing (1 = failed)
        or with ``metric``: :class:`~eha_design.sweep.stats.Driver` list, strongest first."""
        resp = (~self.passed).astype(float) if metric is None else self.metric(metric, scenario)
        return rank_drivers({k: self.columns[k] for k in self.parameter_columns}, resp)

    def table_columns(self) -> dict[str, np.ndarray]:
        """The table written by :meth:`to_csv`: the columns, grid values and ``passed``."""
        out = dict(self.columns)
        for key in [a.key for a in self.spec.grid]:
            vals = np.array([p[key] for p in self.grid_points])
            out[key] = vals[self.columns["design"]]
        out["passed"] = self.passed.astype(int)
        return out

    def to_csv(self, path) -> Path:
        """Write the per-run table as CSV (header: column names, SI units in the names)."""
        path = Path(path)
        cols = self.table_columns()
        names = list(cols)
        data = np.column_stack([np.asarray(cols[k], dtype=float) for k in names])
        ints = {"run", "design", "sample", "passed"}
        with path.open("w") as f:
            f.write(",".join(names) + "\n")
            for row in data:
                f.write(",".join(str(int(v)) if k in ints else repr(float(v))
                                 for k, v in zip(names, row, strict=True)) + "\n")
        return path

    def to_parquet(self, path) -> Path:
        """Write the per-run table as Parquet (needs pandas and pyarrow)."""
        try:
            import pandas as pd
        except ImportError:
            raise ParameterError("Parquet output needs pandas and pyarrow (pip install pandas "
                                 "pyarrow); use CSV instead") from None
        path = Path(path)
        pd.DataFrame(self.table_columns()).to_parquet(path)
        return path

    def summary(self, *, confidence: float = 0.95, method: str = "clopper-pearson") -> dict:
        """The sweep's findings as a JSON-ready dict."""
        per_spec = {k: float(v.mean()) for k, v in self.spec_pass().items()}
        out = {"runs": len(self), "samples": self.spec.runs, "seed": self.spec.seed,
               "design_points": len(self.grid_points), "workers": self.workers,
               "wall_s": self.wall_s, "controller": self.spec.controller,
               "model": self.spec.model.name,
               "scenarios": [s.name for s in self.spec.scenarios],
               "specs": [str(s) for s in self.spec.specs],
               "parameters": {d.key: str(d) for d in self.spec.parameters},
               "yield": self.yield_(confidence=confidence, method=method).to_dict(),
               "pass_rate_per_check": per_spec}
        if self.spec.grid:
            out["grid"] = {a.key: list(a.values) for a in self.spec.grid}
            out["design_yields"] = [{"point": p, **y.to_dict()} for p, y in
                                    zip(self.grid_points,
                                        self.design_yields(confidence=confidence,
                                                           method=method), strict=True)]
        if self.spec.parameters:
            out["failure_drivers"] = [d.to_dict() for d in self.drivers()]
        return out

    # ------------------------------------------------------------------ figures

    def plot_histogram(self, metric: str, scenario: str | None = None):
        """Histogram of one metric over the runs, with its spec bound(s) marked."""
        from ..sim import plots  # matplotlib only when drawing (workers never draw)

        v = self.metric(metric, scenario)
        bounds = [s.value for s in self.spec.specs if s.metric == metric
                  and (s.scenario is None or s.scenario == scenario)]
        title = f"{metric} over {len(self)} runs ({scenario or self.spec.scenarios[0].name})"
        return plots.plot_histogram(v, metric, bounds=bounds, title=title)

    def plot_heatmap(self, value: str = "yield", scenario: str | None = None, *,
                     statistic: str = "median", x: str | None = None, y: str | None = None):
        """Heat map over two grid axes of the yield (``value="yield"``) or of a metric's
        ``statistic`` per grid point; a third axis gives one panel per value; a single axis
        gives a line (the paper's Fig. 5: settling time against xi_max)."""
        from ..sim import plots  # matplotlib only when drawing

        axes = [a.key for a in self.spec.grid]
        if not axes:
            raise ParameterError("a heat map needs a design grid (--grid)")
        z = (np.array([y_.estimate for y_ in self.design_yields()]) if value == "yield"
             else self.design_values(value, scenario, statistic))
        label = "yield" if value == "yield" else f"{statistic} {value}"
        vals = [a.values for a in self.spec.grid]
        shape = tuple(len(v) for v in vals)
        z = z.reshape(shape)
        if len(axes) == 1:
            return plots.plot_lines(np.array(vals[0]), {label: z}, axes[0], label,
                                    title=f"{label} against {axes[0]}")
        x = x or axes[0]
        y = y or axes[1]
        if {x, y} - set(axes) or x == y:
            raise ParameterError(f"x and y must be two distinct grid axes of {axes}; received "
                                 f"{x!r}, {y!r}")
        order = [axes.index(x), axes.index(y)] + [k for k in range(len(axes))
                                                   if axes[k] not in (x, y)]
        z = np.transpose(z, order)
        rest = [axes[k] for k in order[2:]]
        if len(rest) > 1:
            raise ParameterError(f"a heat map shows at most three grid axes; the grid has "
                                 f"{axes}")
        panels = {}
        if rest:
            for k, v in enumerate(vals[order[2]]):
                panels[f"{rest[0]} = {v:g}"] = z[:, :, k].T
        else:
            panels[""] = z.T
        return plots.plot_heatmaps(np.array(vals[order[0]]), np.array(vals[order[1]]), panels,
                                   xlabel=x, ylabel=y, zlabel=label,
                                   title=f"{label} over the design grid")
