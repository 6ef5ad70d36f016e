"""Multistart IPOPT on the gain NLP, the derivative-free baseline, and true-loop verification.

:func:`optimise` builds the :class:`~eha_design.optimise.problem.Problem`, compiles it
(:mod:`eha_design.optimise.compile`), runs IPOPT from the design's gains and from seeded random
points, and re-simulates the best design with the *true* closed loop (:func:`resimulate`:
:func:`eha_design.simulate.simulate`, compiled C backend, its default RK4 substeps, no
smoothing anywhere) and re-checks it over three horizons (:func:`recheck`), taking the best
start that passes both; a result that no start passes is returned with its ``failures`` (and
``passed`` False). It reports the stated cost before and after both in the NLP's smoothed form
and exactly on the re-simulation, each scenario's overshoot and settling time, the design checks
(:func:`eha_design.checks.check_design`) and, on request, a derivative-free baseline
(:func:`run_baseline`: SciPy differential evolution or Nelder-Mead on the same compiled cost).
For the cascade law (the default design's) :func:`optimise` hands over to
:func:`eha_design.optimise.cascade.optimise_cascade`, which uses the same verification.
"""

from __future__ import annotations

import contextlib
import math
import signal
import threading
import time
import warnings
from dataclasses import asdict, dataclass, field
from typing import Any

import casadi as ca
import numpy as np

from ..controller.design import Design
from ..errors import DesignError
from ..model.params import Model
from ..sim import engine
from ..sim.graph import OUT
from ..sim.results import jsonable
from ..sim.run import EndStopWarning, simulate, substeps_for
from ..tuning.defaults import paper_design
from ..tuning.resolve import design_for
from ..verify.checks import check_design
from .compile import Compiled, build
from .config import OptimiseConfig, config_for
from .problem import TERM_NAMES, ExactOps, Problem, run_terms

__all__ = [
    "BASELINE_PENALTY",
    "FEASIBILITY_TOL",
    "SCREEN_FACTOR",
    "BaselineResult",
    "OptimisationResult",
    "optimise",
    "prepare_problem",
    "resimulate",
    "run_baseline",
    "run_starts",
    "smoothing_gap",
    "StartResult",
    "TrueEvaluation",
]

#: A start counts as feasible when its summed constraint violation is below this (the rows are
#: normalised by their limits, so 1e-4 is 0.01 % of a limit; IPOPT's constr_viol_tol is 1e-4).
FEASIBILITY_TOL = 1e-4
#: Penalty on the summed violation in the derivative-free baseline's objective.
BASELINE_PENALTY = 1e3


@dataclass
class StartResult:
    """One IPOPT start: scaled initial and final points, objective, status, iterations, time."""

    index: int
    origin: str
    u0: list
    u: list
    objective: float
    violation: float
    status: str
    iterations: int
    wall_s: float

    @property
    def feasible(self) -> bool:
        return self.violation <= FEASIBILITY_TOL and math.isfinite(self.objective)


@dataclass
class TrueEvaluation:
    """A design re-simulated with the true closed loop (see :func:`resimulate`)."""

    objective: float
    J: list
    runs: list[dict]
    violations: list[str]
    #: Positions after samples 1..K of each run [m] (None if it diverged); not in the JSON.
    positions: list = field(default_factory=list, repr=False)

    @property
    def ok(self) -> bool:
        return not self.violations


@dataclass
class BaselineResult:
    """The derivative-free baseline on the same (smoothed, compiled) cost."""

    method: str
    gains: dict
    objective: float
    violation: float
    evaluations: int
    wall_s: float
    true: TrueEvaluation | None = None


@dataclass
class OptimisationResult:
    """Everything :func:`optimise` found; :meth:`to_dict` is the ``--json`` output."""

    model: str
    config: OptimiseConfig
    names: tuple[str, ...]
    design_before: Design
    design_after: Design
    gains_before: dict
    gains_after: dict
    cost_before: dict
    cost_after: dict
    true_before: TrueEvaluation
    true_after: TrueEvaluation
    starts: list[StartResult]
    checks: list
    smoothing: dict
    timing: dict
    baseline: BaselineResult | None = None
    notes: list[str] = field(default_factory=list)
    #: The plant variations (label, parameter changes); one entry without --robust.
    variations: list = field(default_factory=list)
    #: With the robust set: nominal / mean / worst true cost of the default design, the
    #: nominal optimum and the robust optimum over the set.
    tradeoff: dict | None = None
    #: The default and the optimised design over RECHECK_FACTOR horizons (:func:`recheck`).
    recheck_before: Recheck | None = None
    recheck_after: Recheck | None = None
    #: Why the result may not be used as the design (empty: it passed).
    failures: list[str] = field(default_factory=list)
    #: The scenarios actually run: step sizes [m], horizon [s], NLP substeps.
    scenario: dict = field(default_factory=dict)
    #: Cascade law only: the IPOPT stage at the start's disturbance rate (NLP and true cost,
    #: wall time; what the derivative-free baseline is compared with).
    stage1: dict | None = None
    #: Cascade law only: the linear loop's Ms and delay small-gain value before and after,
    #: their NLP bounds and the disturbance rates screened.
    loop: dict | None = None

    @property
    def passed(self) -> bool:
        """The optimised design passed every re-check (:attr:`failures` is empty)."""
        return not self.failures

    @property
    def improved(self) -> bool:
        """True cost after < before and the true loop after respects every limit."""
        return self.true_after.objective < self.true_before.objective and self.true_after.ok

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict (infinite values written as the string "inf")."""
        scen = []
        for b, a in zip(self.true_before.runs, self.true_after.runs, strict=True):
            scen.append({"label": b["label"], "variation": b["variation"],
                         "before": b["metrics"], "after": a["metrics"],
                         "limits_before": b["limits"], "limits_after": a["limits"]})
        out = {
            "model": self.model,
            "controller": self.config.controller,
            "variables": list(self.names),
            "gains_before": self.gains_before,
            "gains_after": self.gains_after,
            "cost_before": self.cost_before,
            "cost_after": self.cost_after,
            "ok": self.passed,
            "failures": self.failures,
            "improved": self.improved,
            "scenario": self.scenario,
            "recheck_before": None if self.recheck_before is None
            else self.recheck_before.to_dict(),
            "recheck_after": None if self.recheck_after is None
            else self.recheck_after.to_dict(),
            "limits_violated_after": self.true_after.violations,
            "limits_violated_before": self.true_before.violations,
            "scenarios": scen,
            "checks": {"passed": not [c for c in self.checks if c.required and not c.passed],
                       "failed": [c.name for c in self.checks if c.required and not c.passed]},
            "smoothing": self.smoothing,
            "starts": [asdict(s) | {"feasible": s.feasible} for s in self.starts],
            "baseline": None if self.baseline is None else {
                "method": self.baseline.method, "gains": self.baseline.gains,
                "objective_nlp": self.baseline.objective, "violation": self.baseline.violation,
                "evaluations": self.baseline.evaluations, "wall_s": self.baseline.wall_s,
                "objective_true": None if self.baseline.true is None
                else self.baseline.true.objective},
            "variations": self.variations,
            "tradeoff": self.tradeoff,
            "stage1": self.stage1,
            "loop": self.loop,
            "timing": self.timing,
            "notes": self.notes,
            "config": self.config.to_dict(),
            "design": self.design_after.to_dict(),
        }
        return jsonable(out)


# --------------------------------------------------------------------------- true loop



def _law(config: OptimiseConfig, design: Design | None) -> str:
    """The law to optimise: ``config.law``, else the starting design's ("cascade" for the
    default design; a paper-law design keeps its law)."""
    if config.law is not None:
        return config.law
    if design is None or design.law == "cascade":
        return "cascade"
    return design.law if design.law in ("continuous", "sampled") else "continuous"


def _start_design(model, design, law: str = "continuous"):
    """The design the optimiser starts from. The cascade law: ``design`` (default
    :func:`eha_design.tuning.resolve.design_for`). The paper's laws with the ESO: a
    cascade-law design is replaced by the paper design of the same model (the same tuned inner
    loops, :func:`eha_design.tuning.defaults.paper_design`)."""
    if design is None:
        design = design_for(model)
    if law == "cascade":
        if design.law != "cascade":
            raise DesignError(f"optimise law 'cascade' needs a cascade-law design; the design's "
                              f"law is {design.law!r} (set optimise.law to it, or start from "
                              "the default design)")
        return design
    if design.law == "cascade":
        base = paper_design(model)
        design = base.replace(position_loop=design.position_loop,
                              speed_loop=design.speed_loop, current_loop=design.current_loop)
    return design

def resimulate(problem: Problem, design: Design) -> TrueEvaluation:
    """Re-simulate every run of ``problem`` with ``design`` on the true closed loop.

    :func:`eha_design.simulate.simulate` with its default substeps
    (:func:`eha_design.sim.run.substeps_for`: the fastest continuous mode at ``|lambda| h <=
    1``) and backend, the law and structure
    of the NLP, no smoothing; the cost is the NLP's formula with exact ``|e|`` and ``max``.
    Limits: the drive never saturated the bus voltage nor limited the current reference at
    any substep, ``|i| <= current_limit``, ``|dp| <= pressure limit``, no end stop, no
    divergence.
    """
    c = problem.config
    # the cascade law drives the motor at the limits it predicts: the drive's clips of the
    # voltage and the current reference are part of the design there, not violations
    clips = getattr(problem, "law", None) != "cascade"
    runs, violations, positions = [], [], []
    costs = [[] for _ in problem.variations]
    w = np.array([c.weights.itae, c.weights.overshoot, c.weights.effort, c.weights.tracking])
    for r in problem.runs:
        var = problem.variations[r.variation]
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", EndStopWarning)
            res = simulate(var.model, c.controller, r.reference, r.duration, design, x0=r.x0,
                           law=c.law, controller_model=problem.variations[0].model,
                           on_divergence="return")
        K = r.K
        bus, ilim = var.model.motor.bus_voltage, var.model.motor.current_limit
        plim = problem._pressure(r)
        bad = []
        if "diverged" in res.meta or len(res.time) < K + 1:
            terms = [math.inf] * 4
            bad.append("diverged")
            positions.append(None)
        else:
            positions.append(np.asarray(res.x[1:K + 1], dtype=float))
            terms = run_terms(r.kind, res.x[1:K + 1], res.reference[1:K + 1],
                              res.outputs["voltage"][:K], Ts=problem.Ts, size=r.size,
                              target=r.target, direction=r.direction,
                              bus=bus, ops=ExactOps, itae_time=_itae_time(problem))
        lim = {"max_voltage_V": float(np.max(res.outputs["voltage_peak"])),
               "max_current_A": float(np.max(np.abs(res.i))),
               "max_current_ref_A": float(np.max(res.outputs["current_ref_peak"])),
               "max_pressure_Pa": float(np.max(np.abs(res.dp))),
               "voltage_saturated": bool(res.flags["voltage_saturated"].any()),
               "current_limited": bool(res.flags["current_limited"].any())}
        if clips and lim["voltage_saturated"]:
            bad.append(f"voltage saturated at the {bus:g} V bus")
        if (clips and lim["current_limited"]) or lim["max_current_A"] > ilim:
            bad.append(f"current beyond the {ilim:g} A limit")
        if lim["max_pressure_Pa"] > plim:
            bad.append(f"pressure beyond {plim:g} Pa")
        if any(issubclass(x.category, EndStopWarning) for x in caught):
            bad.append("left the stroke")
        metrics = _metrics(res, r)
        runs.append({"label": r.label, "variation": problem.variations[r.variation].label,
                     "terms": dict(zip(TERM_NAMES, map(float, terms), strict=True)),
                     "metrics": metrics, "limits": lim, "violations": bad})
        violations += [f"{r.label} ({runs[-1]['variation']}): {b}" for b in bad]
        costs[r.variation].append(_weighted(w, terms))
    J = [float(np.mean(cs)) for cs in costs]
    worst = problem.config.robust.mode == "worst" and len(J) > 1
    obj = max(J) if worst else float(np.mean(J))
    return TrueEvaluation(obj, J, runs, violations, positions)


# --------------------------------------------------------------------------- re-check

#: The re-check runs every step scenario for this many times the optimisation horizon.
RECHECK_FACTOR = 3.0


@dataclass
class Recheck:
    """A design on the true loop over ``factor`` times the horizon (see :func:`recheck`)."""

    factor: float
    duration: float
    objective: float
    runs: list[dict]
    failures: list[str]

    @property
    def ok(self) -> bool:
        return not self.failures

    def to_dict(self) -> dict:
        return {"factor": self.factor, "duration_s": self.duration, "objective": self.objective,
                "ok": self.ok, "failures": self.failures, "runs": self.runs}


def _itae_time(problem) -> float | None:
    """The ITAE normalisation time of ``problem``'s horizon cost (None: the run's length)."""
    return getattr(problem, "itae_time", None)


def _weighted(w: np.ndarray, terms) -> float:
    """``w . terms``; infinite if any term is (a diverged run: 0 * inf would read as NaN)."""
    t = np.asarray(terms, dtype=float)
    return float(np.dot(w, t)) if np.isfinite(t).all() else math.inf


def recheck(problem: Problem, design: Design, factor: float = RECHECK_FACTOR) -> Recheck:
    """Run every step scenario of ``problem`` (every plant variation) for ``factor`` times the
    horizon on the true closed loop and say what fails.

    The loop is :func:`eha_design.simulate.simulate` (compiled C, nothing smoothed, substeps
    as :func:`resimulate`). A run fails if it diverges, leaves the stroke (an end-stop event),
    does not settle (its last entry into the +-1 % band of the step, ``settling_time_s``, is
    infinite: it is outside the band at the end), or ends at a limit (the bus voltage, the
    current limit or the speed-command limit active at the last sample). The objective is
    the NLP's cost formula, exact, over the long runs (mean over runs, then as the problem
    aggregates the variations), so designs can be compared on it.
    """
    c = problem.config
    w = np.array([c.weights.itae, c.weights.overshoot, c.weights.effort, c.weights.tracking])
    runs, failures = [], []
    costs = [[] for _ in problem.variations]
    duration = factor * problem.horizon
    for r in problem.runs:
        if r.kind != "step":
            continue
        var = problem.variations[r.variation]
        label = f"{r.label} ({var.label})"
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", EndStopWarning)
            res = simulate(var.model, c.controller, r.reference, duration, design, x0=r.x0,
                           law=c.law, controller_model=problem.variations[0].model,
                           on_divergence="return")
        K = int(round(duration / problem.Ts))
        bad = []
        if "diverged" in res.meta or len(res.time) < K + 1:
            bad.append(f"diverged at t = {res.meta.get('diverged', {}).get('t', math.nan):.4g} s")
            terms = [math.inf] * 4
        else:
            terms = run_terms("step", res.x[1:K + 1], res.reference[1:K + 1],
                              res.outputs["voltage"][:K], Ts=problem.Ts, size=r.size,
                              target=r.target, direction=r.direction,
                              bus=var.model.motor.bus_voltage, ops=ExactOps)
        if any(issubclass(x.category, EndStopWarning) for x in caught):
            ev = next(e for e in res.events if e["kind"] == "end_stop")
            bad.append(f"left the stroke at t = {ev['t']:.4g} s (x = {ev['position']:.4g} m)")
        m = _metrics(res, r)
        ts = m.get("settling_time_s", math.inf)
        if not bad and not math.isfinite(ts):
            bad.append(f"does not settle within +-1 % of the step in {duration:.4g} s "
                       f"(final error {abs(res.x[-1] - r.target):.3g} m)")
        ends = [name for name in ("voltage_saturated", "current_limited", "speed_limited")
                if name in res.flags and len(res.flags[name]) and bool(res.flags[name][-1])]
        if ends and "diverged" not in res.meta:
            bad.append("ends at a limit (" + ", ".join(n.replace("_", " ") for n in ends) + ")")
        cost = _weighted(w, terms)
        costs[r.variation].append(cost)
        runs.append({"label": r.label, "variation": var.label, "cost": cost,
                     "settling_time_s": ts, "overshoot_m": m.get("overshoot_m"),
                     "final_error_m": float(abs(res.x[-1] - r.target)), "failures": bad})
        failures += [f"{label}: {b}" for b in bad]
    J = [float(np.mean(cs)) for cs in costs if cs]
    if not J:
        return Recheck(factor, duration, math.nan, runs, failures)
    worst = problem.config.robust.mode == "worst" and len(J) > 1
    obj = max(J) if worst else float(np.mean(J))
    return Recheck(factor, duration, obj, runs, failures)


def _metrics(res, run) -> dict:
    keys_step = ("overshoot_m", "overshoot_pct", "settling_time_s",
                 "settling_time_first_entry_s", "rise_time_s", "itae_m_s2", "max_voltage_V",
                 "max_current_A", "max_pressure_Pa", "effort_V2_s")
    try:
        if run.kind == "step":
            d = res.metrics(step=True).to_dict()
            return {k: float(d[k]) for k in keys_step if k in d}
        return {k: float(v) for k, v in res.metrics(step=False).to_dict().items()}
    except Exception as exc:  # a diverged run has no meaningful metrics
        return {"error": str(exc)}


# --------------------------------------------------------------------------- progress


class _Progress(ca.Callback):
    """IPOPT iteration callback: forwards (iteration, objective) to ``report`` and keeps the
    best feasible iterate (IPOPT returns its last iterate, which on this piecewise-smooth
    problem is not always its best)."""

    def __init__(self, nx: int, lbg: np.ndarray, ubg: np.ndarray, npar: int):
        ca.Callback.__init__(self)
        self.nx, self.ng, self.npar = nx, len(lbg), npar
        self.lbg, self.ubg = np.asarray(lbg), np.asarray(ubg)
        self.report = None
        self.reset()
        self.construct("eha_opt_progress", {})

    def reset(self) -> None:
        self.iteration = 0
        self.best_f, self.best_x = math.inf, None
        self.interrupted = False

    def get_n_in(self):
        return ca.nlpsol_n_out()

    def get_n_out(self):
        return 1

    def get_name_in(self, i):
        return ca.nlpsol_out(i)

    def get_name_out(self, i):
        return "ret"

    def get_sparsity_in(self, i):
        n = ca.nlpsol_out(i)
        if n == "f":
            return ca.Sparsity.scalar()
        if n in ("x", "lam_x"):
            return ca.Sparsity.dense(self.nx)
        if n in ("g", "lam_g"):
            return ca.Sparsity.dense(self.ng)
        return ca.Sparsity.dense(self.npar) if n == "lam_p" else ca.Sparsity(0, 0)

    def eval(self, arg):
        if self.interrupted:  # Ctrl-C: a non-zero return stops IPOPT (User_Requested_Stop)
            return [1]
        self.iteration += 1
        names = ca.nlpsol_out()
        f = float(arg[names.index("f")])
        g = np.asarray(arg[names.index("g")]).ravel()
        with np.errstate(invalid="ignore"):
            viol = float(np.sum(np.maximum(0, self.lbg - g) + np.maximum(0, g - self.ubg)))
        if viol <= FEASIBILITY_TOL and f < self.best_f:
            self.best_f, self.best_x = f, np.asarray(arg[names.index("x")]).ravel().copy()
        if self.report is not None:
            self.report(self.iteration, f)
        return [0]


@contextlib.contextmanager
def _interruptible(cb: _Progress):
    """Ctrl-C during an IPOPT solve stops it and raises KeyboardInterrupt afterwards. An
    exception raised inside CasADi's iteration callback is swallowed (and can leave the
    interpreter to re-kill itself with SIGINT at exit), so during the solve the SIGINT handler
    only flags ``cb``, whose next call stops IPOPT; the flag becomes the interrupt here."""
    if threading.current_thread() is not threading.main_thread():
        yield  # signal handlers can only be set from the main thread
        return

    def handler(signum, frame):
        cb.interrupted = True
    previous = signal.signal(signal.SIGINT, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)
    if cb.interrupted:
        raise KeyboardInterrupt


def _say(progress, msg: str, final: bool = True) -> None:
    if progress is not None:
        progress(msg, final)


# --------------------------------------------------------------------------- optimise


def prepare_problem(model: Model, config: OptimiseConfig | None = None,
                    design: Design | None = None, *, compile: bool | None = None,
                    progress=None) -> tuple[Problem, Compiled, _Progress]:
    """Build and compile the problem (see :func:`optimise`)."""
    config = config_for(model) if config is None else config
    law = _law(config, design)
    design = _start_design(model, design, law)
    t0 = time.perf_counter()
    if law == "cascade":
        from .cascade import CascadeProblem

        problem = CascadeProblem(model, config, design)
    else:
        problem = Problem(model, config.replace(law=law), design)
    nx = len(problem.names) + (1 if problem.epigraph else 0)
    cb = _Progress(nx, problem.lbg, problem.ubg, problem.P.size)
    _say(progress, f"problem: {len(problem.names)} gains, {len(problem.runs)} runs, "
         f"{len(problem.lbg)} constraints ({time.perf_counter() - t0:.1f} s); compiling ...")
    built = build(problem, compile=compile, callback=cb)
    _say(progress, f"solver ready ({'compiled C' if built.compiled else 'CasADi VM'}, "
         f"{built.build_s:.1f} s)")
    return problem, built, cb


#: Random candidates screened per random start (cheap: one compiled cost evaluation each).
SCREEN_FACTOR = 10


def _draw_starts(problem: Problem, built: Compiled, n: int, seed: int,
                 first: tuple | None = None) -> list[tuple]:
    """``first`` (default: the design's point), then the ``n - 1`` best of ``SCREEN_FACTOR
    (n - 1)`` seeded Latin hypercube points in [0, 1]^n, ranked by violation, then cost."""
    starts = [first or ("design", problem.start())]
    if n <= 1:
        return starts
    cand = _lhs(SCREEN_FACTOR * (n - 1), len(problem.names), seed)
    scored = []
    for u in cand:
        r = built.eval_theta(u, problem.P)
        f, v = float(r[0]), float(r[1])
        if math.isfinite(f) and math.isfinite(v):
            scored.append((v > FEASIBILITY_TOL, v, f, u))
    scored.sort(key=lambda t: t[:3])
    starts += [(f"screened {k + 1}", t[3]) for k, t in enumerate(scored[: n - 1])]
    return starts


def _solve_start(problem: Problem, built: Compiled, cb: _Progress, k: int, origin: str, u0,
                 total: int, progress=None) -> StartResult:
    """One IPOPT solve from the scaled point ``u0`` (start ``k`` of ``total``)."""
    n = len(problem.names)
    x0, lbx, ubx = list(u0), [0.0] * n, [1.0] * n
    if problem.epigraph:
        t0 = float(built.eval_theta(u0, problem.P)[0])  # the start's objective
        x0, lbx, ubx = x0 + [t0 if math.isfinite(t0) else 1e3], lbx + [0.0], ubx + [np.inf]
    cb.reset()

    def report(it, f):
        _say(progress, f"start {k + 1}/{total}: iteration {it:3d}  cost {f:.6g}", final=False)

    cb.report = report
    t = time.perf_counter()
    with _interruptible(cb):
        sol = built.solver(x0=x0, p=problem.P, lbx=lbx, ubx=ubx, lbg=problem.lbg,
                           ubg=problem.ubg)
    wall = time.perf_counter() - t
    st = built.solver.stats()
    u = np.clip(np.asarray(sol["x"]).ravel()[:n], 0.0, 1.0)
    ev = built.eval_theta(u, problem.P)
    status = str(st["return_status"])
    if cb.best_x is not None:
        ub = np.clip(cb.best_x[:n], 0.0, 1.0)
        eb = built.eval_theta(ub, problem.P)
        if float(eb[1]) <= FEASIBILITY_TOL and (float(eb[0]) < float(ev[0])
                                               or float(ev[1]) > FEASIBILITY_TOL):
            u, ev, status = ub, eb, status + " (best feasible iterate)"
    res = StartResult(k, origin, [float(v) for v in u0], [float(v) for v in u],
                      float(ev[0]), float(ev[1]), status, int(st["iter_count"]), wall)
    _say(progress, f"start {k + 1}/{total} ({origin}): cost {res.objective:.6g}, violation "
         f"{res.violation:.2g}, {res.iterations} iterations, {wall:.1f} s, {res.status}")
    return res


def run_starts(problem: Problem, built: Compiled, cb: _Progress, *, progress=None,
               first: tuple | None = None, count: int | None = None) -> list[StartResult]:
    """IPOPT from each multistart point: ``first`` = ``(label, u)`` (default the design's
    gains), then seeded screened draws, ``count`` in all (default ``config.starts``)."""
    c = problem.config
    starts = _draw_starts(problem, built, c.starts if count is None else count, c.seed, first)
    return [_solve_start(problem, built, cb, k, origin, u0, len(starts), progress)
            for k, (origin, u0) in enumerate(starts)]


def optimise(model: Model, config: OptimiseConfig | None = None, design: Design | None = None,
             *, compile: bool | None = None, progress=None) -> OptimisationResult:
    """Optimise the DV-SMC (or SMC) gains of ``design`` for ``model``.

    The law is ``config.law``, else the design's: the cascade law (the default design) goes to
    :func:`eha_design.optimise.cascade.optimise_cascade`; the paper's laws (``"continuous"``,
    ``"sampled"``) are optimised here with their ESO gains, from the paper design.

    Parameters
    ----------
    model : Model
    config : OptimiseConfig, optional
        Default :func:`eha_design.optimise.config.config_for(model)` (the model file's
        ``[optimise]`` section, else the defaults).
    design : Design, optional
        Starting design (default :func:`eha_design.design.design_for(model)`); its inner
        loops, ``k_exp``, reaching law and observer variant are kept.
    compile : bool, optional
        Compile the NLP to C (default: if a C compiler is available).
    progress : callable, optional
        ``progress(message, final)``; ``final=False`` for transient per-iteration lines.

    Returns
    -------
    OptimisationResult
        The first start (in order: the design's gains, then the screened points; at most
        ``config.starts``) whose result passes every re-check (limits on the true loop over
        the horizon, :func:`recheck`, the design checks); if none does, the feasible start of
        lowest NLP cost with its ``failures``. With costs and metrics before and after. With
        ``config.robust.enabled`` the nominal problem is optimised first; its optimum is the
        first of ``robust.starts`` starts of the robust problem, and ``result.tradeoff``
        holds the nominal, mean and worst true cost over the plant set of the default design,
        the nominal and the robust optimum.

    Raises
    ------
    DesignError
        If the design's reaching law is "sign" (discontinuous). A result that no start makes
        pass (no feasible start, limits, the re-check, worse than the default design) is
        returned with ``passed`` False and its ``failures``, not raised.

    Examples
    --------
    >>> from eha_design.params import load_model
    >>> from eha_design.optimise import OptimiseConfig, optimise
    >>> cfg = OptimiseConfig(steps=(0.015,), horizon=0.4, starts=1, max_iter=5)
    >>> res = optimise(load_model("wang2021"), cfg)  # doctest: +SKIP
    >>> res.improved  # doctest: +SKIP
    True
    """
    t_all = time.perf_counter()
    config = config_for(model) if config is None else config
    law = _law(config, design)
    design = _start_design(model, design, law)
    if law == "cascade":
        from .cascade import optimise_cascade

        if config.robust.enabled:
            raise DesignError("optimise: the robust set is implemented for the paper laws "
                              "only (law = 'continuous' or 'sampled'); the cascade law's "
                              "optimiser is nominal")
        return optimise_cascade(model, config.replace(law="cascade"), design,
                                compile=compile, progress=progress)
    config = config.replace(law=law)
    nominal = None
    first = None
    if config.robust.enabled:
        # The nominal optimum first: it warm-starts the robust problem and is the other
        # side of the nominal-vs-robust trade-off.
        _say(progress, "robust: nominal optimisation first")
        nominal = optimise(model, config.replace(robust={"enabled": False}, baseline="none"),
                           design, compile=compile, progress=progress)
    problem, built, cb = prepare_problem(model, config, design, compile=compile,
                                         progress=progress)
    c = problem.config
    if nominal is not None:
        first = ("nominal optimum", problem.unit(nominal.gains_after))
        _say(progress, f"robust ({c.robust.mode} of {len(problem.variations)} plants): "
             f"{c.robust.starts} starts")
    t_ver = time.perf_counter()
    before = resimulate(problem, problem.design)
    rc_before = recheck(problem, problem.design)
    notes, failures = [], []
    if not rc_before.ok:
        notes.append(f"the default design fails the re-check too: {rc_before.failures[0]}")
    t_screen = time.perf_counter()
    points = _draw_starts(problem, built, c.robust.starts if nominal is not None else c.starts,
                          c.seed, first)
    # Starts in order until one passes every re-check: the first start is the design's gains
    # (or the nominal optimum), the others the best screened random points. The search time
    # (solve_s) is the screening plus the IPOPT solves; the rest is verification.
    solve_s = time.perf_counter() - t_screen
    starts, chosen, default_checks, why_after = [], None, [], []
    for k, (origin, u0) in enumerate(points):
        s = _solve_start(problem, built, cb, k, origin, u0, len(points), progress)
        starts.append(s)
        solve_s += s.wall_s
        if not s.feasible:
            notes.append(f"start {k + 1} ({origin}) ended infeasible (violation "
                         f"{s.violation:.3g})")
            continue
        d = problem.to_design(np.array(s.u), source=_source(problem, s))
        ev = resimulate(problem, d)
        rc = recheck(problem, d)
        why = _verdict(problem, d, ev, rc, rc_before)
        checks, shared = None, []
        if not why:
            if not default_checks:
                default_checks = _design_checks(problem, problem.design)
            checks = _design_checks(problem, d)
            why, shared = _check_verdict(checks, default_checks)
        if chosen is None or not why or s.objective < chosen.objective and why_after:
            chosen, design_after, after, rc_after, why_after = s, d, ev, rc, why
            checks_after, shared_after = checks, shared
        if not why:
            break
        notes.append(f"start {k + 1} (NLP cost {s.objective:.6g}) rejected: {why[0]}")
    if chosen is None:
        failures.append("no IPOPT start reached a feasible point (constraint violation <= "
                        f"{FEASIBILITY_TOL:g}); violations: "
                        f"{[round(s.violation, 4) for s in starts]}; widen the bounds, raise "
                        "max_iter or add starts")
        s = min(starts, key=lambda s: s.violation)
        chosen, design_after = s, problem.to_design(np.array(s.u), source=_source(problem, s))
        after, rc_after = resimulate(problem, design_after), recheck(problem, design_after)
        why_after = _verdict(problem, design_after, after, rc_after, rc_before)
        checks_after, shared_after = None, []
    if why_after and len(starts) > 1:
        notes.append("no start passes the re-check; the best feasible NLP point is reported")
    failures += why_after
    notes += shared_after
    if checks_after is None:
        checks_after = _design_checks(problem, design_after)
    tradeoff = None
    if nominal is not None:
        nom_on_set = resimulate(problem, nominal.design_after)
        tradeoff = {name: _spread(ev) for name, ev in (("default design", before),
                                                       ("nominal optimum", nom_on_set),
                                                       ("robust optimum", after))}
    verify_s = time.perf_counter() - t_ver - solve_s
    notes = problem.notes + notes
    checks = checks_after
    cost_before = {"nlp": float(built.eval_gains(problem.base_gains, problem.P)[0]),
                   "true": before.objective}
    cost_after = {"nlp": chosen.objective, "true": after.objective}
    baseline, baseline_s = None, 0.0
    if c.baseline != "none":
        t_b = time.perf_counter()
        baseline = run_baseline(problem, built, c.baseline, c.baseline_evaluations, c.seed,
                                progress=progress)
        baseline.true = resimulate(problem, problem.to_design(problem.unit(baseline.gains)))
        baseline_s = time.perf_counter() - t_b
    smoothing = smoothing_gap(problem, np.array(chosen.u), chosen.objective, after)
    total = time.perf_counter() - t_all
    timing = {"build_s": built.build_s, "solve_s": solve_s, "verify_s": verify_s,
              "baseline_s": baseline_s, "total_s": total,
              "optimiser_s": total - baseline_s, "compiled": built.compiled}
    return OptimisationResult(
        model=model.name, config=c, names=problem.names, design_before=problem.design,
        design_after=design_after, gains_before=problem.design_values(),
        gains_after=problem.gains(chosen.u), cost_before=cost_before, cost_after=cost_after,
        true_before=before, true_after=after, starts=starts, checks=checks,
        smoothing=smoothing, timing=timing, baseline=baseline, notes=notes,
        variations=[{"label": v.label, "changes": v.changes} for v in problem.variations],
        tradeoff=tradeoff, recheck_before=rc_before, recheck_after=rc_after,
        failures=failures, scenario={"steps_m": list(problem.steps), "horizon_s":
                                     problem.horizon, "nlp_substeps": problem.n_sub})


def _design_checks(problem: Problem, design: Design) -> list:
    """:func:`eha_design.verify.checks.check_design` of ``design``: the algebraic checks and
    the closed-loop check (linearised sampled loop, stroke-relative verification runs) of the
    optimised controller, with the NLP's law."""
    c = problem.config
    return check_design(problem.variations[0].model, design, controllers=(c.controller,),
                        law=c.law)


def _check_verdict(checks: list, default_checks: list) -> tuple[list[str], list[str]]:
    """``(failures, notes)`` of the design checks against the default design's.

    A failed required check fails the result, unless the default design fails the same check
    (then it is a note: the optimiser is not asked to repair what the starting design lacks,
    e.g. a sensitivity peak the cost does not contain); a loop whose spectral radius is not
    below 1 (unstable) always fails.
    """
    failed_before = {r.name for r in default_checks if r.required and not r.passed}
    why, notes = [], []
    for r in checks:
        if not r.required or r.passed:
            continue
        text = f"design check failed: {r.name}: value {r.value:.4g} ({r.detail})"
        if r.name in failed_before and "spectral radius" not in r.name:
            before = next(b for b in default_checks if b.name == r.name)
            notes.append(f"{text}; the default design fails it too (value {before.value:.4g})")
        else:
            why.append(text)
    return why, notes


def _verdict(problem: Problem, design: Design, ev: TrueEvaluation, rc: Recheck,
             rc_before: Recheck) -> list[str]:
    """Why ``design`` may not be written (empty: it passes): limits over the horizon, the
    re-check over :data:`RECHECK_FACTOR` horizons, and its cost there against the default's."""
    why = [f"true loop over the horizon: {v}" for v in ev.violations]
    why += [f"re-check over {rc.duration:.4g} s: {f}" for f in rc.failures]
    if not why and not rc.objective <= rc_before.objective:
        why.append(f"worse than the default design over {rc.duration:.4g} s on the true loop: "
                   f"cost {rc.objective:.6g} > {rc_before.objective:.6g}")
    return why


def _spread(ev: TrueEvaluation) -> dict:
    """Nominal, mean and worst true cost over the plant variations, and the limit verdict."""
    return {"nominal": ev.J[0], "mean": float(np.mean(ev.J)), "worst": float(np.max(ev.J)),
            "limits_ok": ev.ok}


def _source(problem: Problem, s: StartResult) -> str:
    c = problem.config
    return (f"eha_design.optimise: {c.controller} gains by IPOPT (start {s.index + 1}, "
            f"{s.origin}) on steps {[f'{v * 1e3:g} mm' for v in problem.steps]}"
            f"{' + sine' if c.sine else ''}, horizon {problem.horizon:g} s, weights "
            f"itae={c.weights.itae:g} overshoot={c.weights.overshoot:g} "
            f"effort={c.weights.effort:g} tracking={c.weights.tracking:g}"
            f"{', robust ' + c.robust.mode if c.robust.enabled else ''}; "
            f"NLP cost {s.objective:.6g}")


def smoothing_gap(problem: Problem, u: np.ndarray, nlp_objective: float,
                  true: TrueEvaluation) -> dict:
    """How the NLP's smoothed closed loop differs from the true one at ``u``.

    Three costs: the NLP objective (smoothed |e| and max, ``n_sub`` substeps), the exact cost
    on the NLP's own rollout (the difference isolates the cost smoothing) and the exact cost of
    the true re-simulation (the simulator's substeps; the difference isolates the
    integration), plus the
    largest position difference between the NLP rollout and the true loop over every run [m].
    """
    g = problem.full_gains(u)
    c = problem.config
    w = np.array([c.weights.itae, c.weights.overshoot, c.weights.effort, c.weights.tracking])
    costs = [[] for _ in problem.variations]
    dx = 0.0
    for r, xt in zip(problem.runs, true.positions, strict=True):
        p = r.prep
        X, O = engine.casadi_rollout(p.step(), p.xc0, p.ref[: r.K], p.F_L[: r.K],
                                     p.noise[: r.K], p.p, g, p.cm, p.aux)
        x = X[:, 0]
        if np.isfinite(x).all():
            terms = run_terms(r.kind, x, p.ref[1:r.K + 1, 0], O[:, OUT["voltage"]],
                              Ts=problem.Ts, size=r.size, target=r.target,
                              direction=r.direction, bus=p.aux[0],
                              ops=ExactOps, itae_time=_itae_time(problem))
        else:
            terms = [math.inf] * 4
        costs[r.variation].append(_weighted(w, terms))
        if xt is not None and len(xt) == len(x):
            dx = max(dx, float(np.max(np.abs(xt - x))))
    J = [float(np.mean(cs)) for cs in costs]
    exact_nlp = max(J) if problem.worst else float(np.mean(J))
    return {"nlp_objective_smoothed": nlp_objective,
            "nlp_rollout_exact_cost": exact_nlp,
            "true_loop_exact_cost": true.objective,
            "cost_smoothing_effect": nlp_objective - exact_nlp,
            "integration_effect": exact_nlp - true.objective,
            "max_position_difference_m": dx,
            "nlp_substeps": problem.n_sub,
            "true_substeps": max(substeps_for(v.model, problem.design)
                                 for v in problem.variations)}


# --------------------------------------------------------------------------- baseline


def run_baseline(problem: Problem, built: Compiled, method: str, evaluations: int, seed: int,
                 *, progress=None) -> BaselineResult:
    """A derivative-free optimiser on the same compiled, smoothed cost.

    The objective is the NLP's (for the worst case: ``max_v J_v`` directly) plus
    :data:`BASELINE_PENALTY` times the summed violation of the path and stability rows; the
    search space is the same ``[0, 1]^n``. ``"differential-evolution"``:
    :func:`scipy.optimize.differential_evolution` (population 10 n, Latin hypercube, seeded,
    the design's gains in the initial population, no gradient polish);
    ``"nelder-mead"``: :func:`scipy.optimize.minimize` from the design's gains, with bounds.
    Both stop after ``evaluations`` cost evaluations.
    """
    from scipy.optimize import differential_evolution, minimize

    n = len(problem.names)
    count = [0]
    best = [math.inf, None]

    def phi(u):
        count[0] += 1
        r = built.eval_theta(u, problem.P)
        f, v = float(r[0]), float(r[1])
        val = f + BASELINE_PENALTY * v if math.isfinite(f) else 1e6
        if val < best[0]:
            best[0], best[1] = val, np.array(u)
            if progress is not None and count[0] % 50 == 0:
                _say(progress, f"baseline {method}: {count[0]} evaluations, best {val:.6g}",
                     final=False)
        return val

    t = time.perf_counter()
    u0 = problem.start()
    if method == "differential-evolution":
        pop = 10
        maxiter = max(1, evaluations // (pop * n) - 1)
        init = _lhs(pop * n, n, seed)
        init[0] = u0
        differential_evolution(phi, [(0.0, 1.0)] * n, maxiter=maxiter, popsize=pop, tol=0.0,
                               atol=0.0, seed=seed, polish=False, init=init)
    elif method == "nelder-mead":
        minimize(phi, u0, method="Nelder-Mead", bounds=[(0.0, 1.0)] * n,
                 options={"maxfev": evaluations, "xatol": 1e-8, "fatol": 1e-10})
    else:
        raise DesignError(f"baseline must be 'differential-evolution' or 'nelder-mead'; "
                          f"received {method!r}")
    wall = time.perf_counter() - t
    u = best[1] if best[1] is not None else u0
    r = built.eval_theta(u, problem.P)
    _say(progress, f"baseline {method}: cost {float(r[0]):.6g}, violation {float(r[1]):.2g}, "
         f"{count[0]} evaluations, {wall:.1f} s")
    return BaselineResult(method, problem.gains(u), float(r[0]), float(r[1]), count[0], wall)


def _lhs(m: int, n: int, seed: int) -> np.ndarray:
    from scipy.stats import qmc

    return qmc.LatinHypercube(d=n, seed=seed).random(m)
