"""The gain-optimisation NLP: decision variables, cost, path and stability constraints.

Decision variables ``theta`` in ``[0, 1]^n``: each gain ``g`` is ``lo + theta (hi - lo)`` (linear
scale: the damping ratios) or ``lo (hi/lo)^theta`` (log scale: omega_n, delta, epsilon, phi,
omega0), so gains spanning decades (delta 1e2 .. 1e8 1/m^2) are equally well conditioned. The
ESO gains follow from the bandwidth omega0 as ``design.observer.placement`` says
(:func:`eso_gain_expressions`: "base" ``[4, 6, 4, 1] omega0^i``, "error" every error pole at
``-omega0``), the same mapping as :func:`eha_design.observer.observer_gains`; the inner PI
loops, ``k_exp``, the reaching law and the observer variant stay at the design's values.

The closed loop is the engine's one-sample graph (:func:`eha_design.sim.graph.build_step`),
rolled over each scenario by ``mapaccum`` (:func:`eha_design.sim.engine.rollout_function`); every
number (initial states, references, loads, plant parameters, model coefficients, limits,
weights) is an NLP *parameter*, so one compiled solver serves every model of the same structure.

Cost of one run (x_k the position after sample k, t_k = k Ts, T = K Ts, S the step size):

- step: ``w_itae * Ts sum t_k |x_k - r| / (S T^2/2)`` (1: never moves; 0: perfect)
  ``+ w_overshoot * max(0, max_k sgn (x_k - r)/S) + w_effort * Ts sum U_k^2 / (bus^2 T)``;
- sine: ``w_tracking * Ts sum |x_k - r_k| / (A T) + w_effort * (same)``;

the cost of a plant variation is the mean over its runs; the objective is the nominal cost,
or over the robust set the mean or the worst case (epigraph variable ``t >= J_v``).
In the NLP ``|e|`` is ``sqrt(e^2 + (eps S)^2) - eps S`` and ``max(0, y_1..y_K)`` the KS
aggregate ``ln(1 + sum exp(rho y_k)) / rho`` (an upper bound, by at most ``ln(K+1)/rho``); the
closed loop itself is NOT smoothed: its saturations (fmin/fmax) and ``sat(sigma/phi)`` are
continuous and piecewise smooth in the gains, so the AD gradient is exact wherever it exists
(the path constraints keep every clip inactive at a feasible point, leaving the kinks of
``sat`` as samples of sigma cross the boundary layer). The engine has no smoothing option;
smoothing sat and the clips (softplus, widths 5-20 %) in an experiment outside the package made
the cost smooth but moved the optimum, and a continuation through it ended worse than IPOPT on
the exact graph. :func:`run_terms` with :class:`ExactOps` evaluates the same cost without
smoothing on a re-simulation (:func:`eha_design.optimise.solve.resimulate`).

Path constraints of every run, each normalised by its limit and kept within ``[-margin,
margin]``: the voltage demand ``v_c / bus`` and speed-loop output ``v_s / i_max`` at the sample
instant (the unsaturated PI outputs, computed from the state, so their gradient is not cut by
the clip), the engine's substep peaks of ``|U|`` and ``|i_ref|``, the speed command
``u*_raw / speed_limit`` (so that no clip of the graph is active at a feasible point), the
current ``i / i_max`` and the pressure ``dp / p_rated`` after the sample. With
``limits.aggregate = "ks"`` (default) each quantity of each run is one KS aggregate of
``(+row, -row)`` over the samples (above the max by at most ``ln(2K)/ks_rho``: conservative);
``"samples"`` keeps one row per sample. Measured on the default problem (wang2021, 4 starts,
seed 0): with the 31 KS rows IPOPT converged from the design's gains in 33 iterations to the
NLP cost 0.0442; with the 2530 per-sample rows no start converged within 60 iterations and the
best was 0.0683.

Stability constraints (:class:`~eha_design.optimise.config.Stability`): ``xi_min + xi_max >=
min_damping`` (with ``omega_n > 0`` and ``xi >= 0`` from the bounds: the surface polynomial
``s^2 + 2 xi omega_n s + omega_n^2`` is Hurwitz at ``e = 0`` and as ``|e| -> oo``);
``(k_exp + epsilon/phi) Ts <= max_reaching_Ts``; ``omega0 >= min_observer_ratio * omega_n``;
``omega0 Ts <= max_omega0_Ts``; and every Routh-Hurwitz condition of the ESO error polynomial
(:func:`eha_design.observer.error_polynomial` at the placement's gains, each divided by its
power of omega0; :func:`eso_hurwitz_conditions`). With "error" placement they reduce to
positive multiples of powers of omega0, so they hold for omega0 > 0 and are stated and checked
anyway; with "base" placement and the model variant they hold the model coefficients and are
real constraints.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cache

import casadi as ca
import numpy as np
import sympy as sp

from ..controller import laws, observer
from ..controller.design import Design, DVSMCGains, ObserverGains, SMCGains, bandwidth_gains
from ..controller.laws import controller_coefficients
from ..errors import DesignError, ParameterError
from ..model.params import Model
from ..model.symbolic import to_casadi
from ..sim import engine
from ..sim.graph import IDX, OUT, gain_names
from ..sim.run import gain_vector, prepare
from ..verify.stability import hurwitz_conditions
from .config import SCALE, UNITS, OptimiseConfig
from .scenarios import horizon_for, nlp_substeps, step_sizes

__all__ = [
    "CONSTRAINT_NAMES",
    "N_TERMS",
    "TERM_NAMES",
    "eso_gain_expressions",
    "eso_hurwitz_conditions",
    "ExactOps",
    "GainScaling",
    "Problem",
    "Run",
    "run_terms",
    "SmoothOps",
    "Variation",
]

N_TERMS = 4
TERM_NAMES = ("itae", "overshoot", "effort", "tracking")
CONSTRAINT_NAMES = ("voltage demand", "speed-loop output", "voltage peak", "current-reference peak",
                    "speed command", "current", "pressure")


@dataclass
class Run:
    """One simulated scenario on one plant variation."""

    label: str
    kind: str          # "step" | "sine"
    variation: int
    reference: object  # what simulate() takes: a number (step target) or "sine:A:f"
    duration: float    # s
    K: int
    size: float        # m, step size S or sine amplitude A
    target: float      # m, final position of a step (sine: centre)
    prep: object       # eha_design.simulate.Prepared
    x0: float = 0.0    # m, initial position (at rest holding the load)

    @property
    def direction(self) -> float:
        """+1 for an extending step (or a sine), -1 for a retracting one."""
        return 1.0 if self.target >= self.x0 else -1.0


@dataclass
class Variation:
    """A plant variation of the robust set (``changes``: parameter key -> value)."""

    label: str
    model: Model
    changes: dict = field(default_factory=dict)


class _Pack:
    """Numbers packed into the NLP parameter vector P, with symbolic views."""

    def __init__(self):
        self.values: list[np.ndarray] = []
        self.slices: list[tuple[int, int, tuple[int, int]]] = []
        self.n = 0

    def add(self, value) -> int:
        v = np.atleast_1d(np.asarray(value, dtype=float))
        shape = (v.shape[0], v.shape[1]) if v.ndim == 2 else (v.size, 1)
        self.values.append(v.reshape(-1, order="F"))
        self.slices.append((self.n, self.n + v.size, shape))
        self.n += v.size
        return len(self.slices) - 1

    def numeric(self) -> np.ndarray:
        return np.concatenate(self.values) if self.values else np.zeros(0)

    def view(self, P, handle):
        a, b, shape = self.slices[handle]
        return ca.reshape(P[a:b], *shape)


# --------------------------------------------------------------------------- cost terms


class SmoothOps:
    """CasADi operations of the smoothed cost."""

    def __init__(self, abs_eps: float, rho: float):
        self.eps, self.rho = abs_eps, rho

    sum = staticmethod(ca.sum2)

    def abs(self, e, scale):
        d = self.eps * scale
        return ca.sqrt(e**2 + d**2) - d

    def pos_max(self, y):
        # KS aggregate of (0, y_1..y_K): smooth, above max(0, max y) by at most ln(K+1)/rho
        # (each sample within ~1/rho of the max adds to it). Shifted by m = max(0, max y) so
        # the exponentials cannot overflow; the shift cancels analytically, so its kinks do
        # not reach the gradient.
        r = self.rho
        m = ca.fmax(0, ca.mmax(y))
        return m + ca.log(ca.exp(-r * m) + ca.sum2(ca.exp(r * (y - m)))) / r


class ExactOps:
    """NumPy operations of the unsmoothed cost."""

    sum = staticmethod(np.sum)

    @staticmethod
    def abs(e, scale):
        return np.abs(e)

    @staticmethod
    def pos_max(y):
        return max(0.0, float(np.max(y)))


def run_terms(kind, x, ref, U, *, Ts, size, target, direction, bus, ops, itae_time=None):
    """``[itae, overshoot, effort, tracking]`` of one run (normalised, see the module docstring).

    ``x`` positions after samples 1..K [m], ``ref`` the reference at those samples [m], ``U``
    the voltage at samples 0..K-1 [V]; ``ops`` :class:`SmoothOps` or :class:`ExactOps`;
    ``itae_time`` [s] the ``T`` of the ITAE normalisation ``S T^2 / 2`` (default the run's
    length ``K Ts``; the cascade optimiser uses the re-check's, so that its cost over the
    horizon is the re-check's cost without the settled tail).
    """
    K = x.shape[1] if hasattr(x, "shape") and len(x.shape) == 2 else len(x)
    T = K * Ts
    tk = Ts * np.arange(1, K + 1)
    if ops is ExactOps:
        tk = tk.ravel()
    else:
        tk = tk[None, :]
    effort = Ts * ops.sum(U**2) / (bus**2 * T)
    if kind == "step":
        Tn = T if itae_time is None else itae_time
        itae = Ts * ops.sum(tk * ops.abs(x - target, size)) / (size * Tn**2 / 2)
        overshoot = ops.pos_max(direction * (x - target) / size)
        return [itae, overshoot, effort, 0 * effort]
    tracking = Ts * ops.sum(ops.abs(x - ref, size)) / (size * T)
    return [0 * effort, 0 * effort, effort, tracking]


# --------------------------------------------------------------------------- gain mapping


def eso_gain_expressions(variant: str, mode: str) -> tuple[sp.Expr, ...]:
    """Scaled ESO gains ``L1..L4`` in ``omega0`` (and ``g3, A1..A3``) for a placement ``mode``,
    as :func:`eha_design.observer.observer_gains` reads ``design.observer.placement``.

    "base": :func:`eha_design.stability.bandwidth_gains` ``[4 w0, 6 w0^2, 4 w0^3, w0^4]`` (the
    roots of the base polynomial at ``-w0``; the error poles too for the integrator variant
    only); "error": :func:`eha_design.observer.bandwidth_L` of the variant (every error pole
    at ``-w0``).
    """
    if mode == "base":
        return tuple(bandwidth_gains(observer.omega0))
    return tuple(observer.bandwidth_L(variant))


@cache
def _bandwidth_function(variant: str, mode: str) -> ca.Function:
    """``L(omega0, cm) -> [L1..L4]`` generated from :func:`eso_gain_expressions`."""
    w = ca.SX.sym("omega0")
    cm = ca.SX.sym("cm", 4)
    subs = {observer.omega0: w, **dict(zip(laws.MODEL_COEFFS, [cm[i] for i in range(4)],
                                           strict=True))}
    L = to_casadi(eso_gain_expressions(variant, mode), subs)
    return ca.Function(f"eso_bandwidth_{variant}_{mode}", [w, cm], [ca.vertcat(*L)])


@cache
def eso_hurwitz_conditions(variant: str, mode: str) -> tuple[tuple[str, sp.Expr, int], ...]:
    """Routh-Hurwitz conditions of the ESO error polynomial at the gains of ``mode``, as
    ``(name, expression in omega0 and the model coefficients, degree in omega0)``.

    Examples
    --------
    >>> [c[1] for c in eso_hurwitz_conditions("integrator", "base")][:2]
    [4*omega_0, 6*omega_0**2]
    """
    L = eso_gain_expressions(variant, mode)
    coeffs = [sp.expand(c.subs(dict(zip(observer.LG, L, strict=True))))
              for c in observer.error_polynomial(variant)]
    out = []
    for cond in hurwitz_conditions(coeffs):
        expr = sp.expand(cond.expr)
        deg = sp.Poly(expr, observer.omega0).degree()
        out.append((cond.name, sp.factor(expr), int(deg)))
    return tuple(out)


def _to_gain(name, u, lo, hi):
    if SCALE[name] == "log":
        return lo * (hi / lo) ** u
    return lo + u * (hi - lo)


def _to_unit(name, g, lo, hi):
    if SCALE[name] == "log":
        return math.log(g / lo) / math.log(hi / lo)
    return (g - lo) / (hi - lo)


# --------------------------------------------------------------------------- the problem


class GainScaling:
    """What both NLPs share: the scaled decision variables ``u`` in ``[0, 1]^n`` (``names``,
    ``lower``, ``upper``), the start, the compiled evaluation and the pressure limit of a run
    (``self.eval_theta``, ``self.P``, ``self.design_values``, ``self.config``,
    ``self.variations`` are the subclass's)."""

    def gains(self, u) -> dict[str, float]:
        """Decision variables in SI units at the scaled point ``u``."""
        u = np.asarray(u, dtype=float).ravel()[: len(self.names)]
        return {n: float(_to_gain(n, u[k], self.lower[k], self.upper[k]))
                for k, n in enumerate(self.names)}

    #: Decision variables that are not entries of the gain vector (:meth:`_derived_gains`
    #: places what they determine).
    DERIVED: tuple[str, ...] = ()

    def gains_expr(self, u, base):
        """The full gain vector (MX) from the scaled variables ``u`` and the base gains."""
        idx = {n: i for i, n in enumerate(self.gain_order)}
        g = [base[i] for i in range(len(self.gain_order))]
        val = {}
        for k, n in enumerate(self.names):
            val[n] = _to_gain(n, u[k], self.lower[k], self.upper[k])
            if n not in self.DERIVED:
                g[idx[n]] = val[n]
        self._derived_gains(g, idx, val)
        return ca.vertcat(*g), val

    def _derived_gains(self, g, idx, val) -> None:
        """Place the entries the :data:`DERIVED` variables determine (none here)."""

    def unit(self, values: dict[str, float]) -> np.ndarray:
        """The scaled point of gains in SI units (each clipped into its bounds: a start only)."""
        out = []
        for k, n in enumerate(self.names):
            g = min(max(values[n], self.lower[k]), self.upper[k])
            out.append(_to_unit(n, g, self.lower[k], self.upper[k]))
        return np.array(out)

    def start(self) -> np.ndarray:
        """The scaled point of the design's gains (clipped into the bounds)."""
        return self.unit(self.design_values())

    def evaluate(self, u) -> dict:
        """Smoothed objective, constraint violation, cost per variation and terms per run."""
        r = self.eval_theta(np.asarray(u)[: len(self.names)], self.P)
        return {"objective": float(r[0]), "violation": float(r[1]),
                "J": np.asarray(r[2]).ravel(), "terms": np.asarray(r[3])}

    def _pressure(self, run: Run) -> float:
        lim = self.config.limits.pressure
        return self.variations[run.variation].model.ratings.pressure if lim is None else lim


class Problem(GainScaling):
    """The NLP for ``model`` under ``config``, starting from ``design`` (see the module doc).

    Attributes
    ----------
    names, lower, upper : decision variables and their bounds [SI]
    steps : tuple, the step scenarios [m] (:func:`~eha_design.optimise.scenarios.step_sizes`)
    horizon : float, simulated time of each step scenario [s]
    n_sub : int, RK4 substeps per sample in the NLP
    runs : list of :class:`Run`
    variations : list of :class:`Variation` (index 0 is the nominal plant)
    P : ndarray, the numeric NLP parameters
    nlp : dict, the symbolic NLP (``x``, ``p``, ``f``, ``g``) for :func:`casadi.nlpsol`
    lbg, ubg : bounds of ``g``
    """

    def __init__(self, model: Model, config: OptimiseConfig, design: Design):
        if config.law is None:  # the starting design's paper law
            config = config.replace(law=design.law if design.law in ("continuous", "sampled")
                                    else "continuous")
        if config.starts is None:
            config = config.replace(starts=PAPER_STARTS)
        if config.max_iter is None:
            config = config.replace(max_iter=PAPER_MAX_ITER)
        if config.law == "cascade":
            raise DesignError("Problem is the paper laws' NLP; the cascade law's is "
                              "eha_design.optimise.cascade.CascadeProblem")
        self.model, self.config, self.design = model, config, design
        c = config
        self.controller = c.controller
        block = getattr(design, c.controller)
        if block.reaching == "sign":
            raise DesignError(f"design.{c.controller}.reaching = 'sign' is discontinuous in "
                              "sigma: gradient optimisation needs 'sat' or 'exponential'")
        self.Ts = design.sample_time
        self.gain_order = gain_names(c.controller)
        self.cm = _nominal_cm(model, design)  # the controller's model: the nominal plant
        self.base_gains = gain_vector(design, c.controller, self.cm)
        self.names = c.variables
        self.lower = np.array([c.bound(n)[0] for n in self.names])
        self.upper = np.array([c.bound(n)[1] for n in self.names])
        self.variant = design.observer.variant
        self.placement = (design.observer.placement if c.eso_placement == "design"
                          else c.eso_placement)
        self.variations = _variations(model, c)
        self.steps = step_sizes(model, c)
        self.horizon = (horizon_for(model, design, c.controller, self.steps)
                        if c.horizon is None else c.horizon)
        self.n_sub = nlp_substeps([v.model for v in self.variations], design, c.n_sub)
        self.runs = self._runs()
        self.worst = c.robust.enabled and c.robust.mode == "worst" and len(self.variations) > 1
        self.epigraph = EPIGRAPH or self.worst
        self.loop_row_names: list[str] = []
        self._build()
        self.notes = self._start_notes()

    def _start_notes(self) -> list[str]:
        """Why the first start is not exactly the design's gain vector, if it is not."""
        notes = []
        vals = self.design_values()
        for k, n in enumerate(self.names):
            if not self.lower[k] <= vals[n] <= self.upper[k]:
                notes.append(f"the design's {n} = {vals[n]:g} {UNITS[n]} lies outside the bounds "
                             f"[{self.lower[k]:g}, {self.upper[k]:g}]; the first start is clipped")
        g = self.full_gains(self.start())
        rel = np.abs(g - self.base_gains) / np.maximum(np.abs(self.base_gains), 1e-300)
        if not notes and np.max(rel) > 1e-9:
            obs = self.design.observer
            why = ("it has explicit l" if obs.l is not None else
                   f"its placement is {obs.placement!r}, the optimiser's {self.placement!r}")
            notes.append(f"the design's ESO gains are not the optimiser's omega0 mapping ({why});"
                         " the first start uses omega0 = omega0/tau of the design")
        return notes

    # ------------------------------------------------------------------ scenarios
    def _runs(self) -> list[Run]:
        c = self.config
        runs = []
        scen = [("step", s) for s in self.steps] + ([("sine", c.sine)] if c.sine else [])
        stroke = self.model.cylinder.stroke
        for kind, s in scen:
            x0 = c.x0 if kind == "step" else (c.x0 if s.x0 is None else s.x0)
            top = x0 + (max(s, 0.0) if kind == "step" else 2 * s.amplitude)
            low = x0 + (min(s, 0.0) if kind == "step" else 0.0)
            if not (0.0 <= low and top <= stroke):
                what = f"step {s!r} m" if kind == "step" else f"sine amplitude {s.amplitude!r} m"
                raise ParameterError(f"optimise scenario {what} from x0 = {x0!r} m leaves the "
                                     f"stroke [0, {stroke:g}] m")
        for v, var in enumerate(self.variations):
            for kind, s in scen:
                if kind == "step":
                    x0 = c.x0
                    target = x0 + s
                    ref, dur, size = target, self.horizon, abs(s)
                    label = f"step {s * 1e3:g} mm"
                else:
                    x0 = c.x0 if s.x0 is None else s.x0
                    ref = f"sine:{s.amplitude!r}:{s.frequency_hz!r}"
                    dur, size, target = s.duration, s.amplitude, x0 + s.amplitude
                    label = f"sine {s.amplitude * 1e3:g} mm {s.frequency_hz:g} Hz"
                prep = prepare(var.model, c.controller, ref, dur, self.design, x0=x0,
                               n_sub=self.n_sub, law=c.law,
                               controller_model=self.variations[0].model)
                K = len(prep.time) - 1
                runs.append(Run(label, kind, v, ref, K * self.Ts, K, size, target, prep, x0))
        return runs

    # ------------------------------------------------------------------ gains
    #: omega0 is no entry of the gain vector: it sets the observer gains L1..L4
    DERIVED = ("omega0",)

    def _derived_gains(self, g, idx, val) -> None:
        if "omega0" in val:
            L = _bandwidth_function(self.variant, self.placement)(val["omega0"],
                                                                  self._cm_sym)
            for j in range(4):
                g[idx[f"L{j + 1}"]] = L[j]

    def design_values(self, design: Design | None = None) -> dict[str, float]:
        """The decision variables' values in a design (omega0 / tau from its observer block)."""
        design = self.design if design is None else design
        block = getattr(design, self.controller)
        w0 = design.observer.omega0 / design.observer.tau
        return {n: (w0 if n == "omega0" else float(getattr(block, n))) for n in self.names}

    def full_gains(self, u) -> np.ndarray:
        """The step function's gain vector at the scaled point ``u``."""
        return np.asarray(self._gain_fn(np.asarray(u)[: len(self.names)], self.P)).ravel()

    def to_design(self, u, source: str = "") -> Design:
        """The design with the optimised gains (ESO: ``omega0``, ``tau = 1``, the placement)."""
        vals = self.gains(u)
        block = getattr(self.design, self.controller)
        cls = DVSMCGains if self.controller == "dvsmc" else SMCGains
        kw = {**block.to_dict(), **{k: v for k, v in vals.items() if k != "omega0"}}
        changes = {self.controller: cls(**kw)}
        if "omega0" in vals:
            changes["observer"] = ObserverGains(omega0=vals["omega0"], variant=self.variant,
                                                tau=1.0, placement=self.placement)
        return self.design.replace(**changes, source=source or self.design.source)

    # ------------------------------------------------------------------ graph
    def _build(self) -> None:
        c = self.config
        pack = _Pack()
        h_base = pack.add(self.base_gains)
        h_cm = pack.add(self.cm)
        h_w = pack.add([c.weights.itae, c.weights.overshoot, c.weights.effort,
                        c.weights.tracking])
        run_handles = []
        for r in self.runs:
            p = r.prep
            run_handles.append(dict(
                xc0=pack.add(p.xc0), ref=pack.add(p.ref[: r.K].T),
                fl=pack.add(p.F_L[None, : r.K]), p=pack.add(p.p), cm=pack.add(p.cm),
                aux=pack.add(p.aux), lim=pack.add([p.aux[0], p.aux[1], self._pressure(r)])))
        self.P = pack.numeric()
        P = ca.MX.sym("P", pack.n)
        self._P_sym = P
        self._cm_sym = pack.view(P, h_cm)
        step = self.runs[0].prep.step()
        rollouts = {}
        n = len(self.names)
        u = ca.MX.sym("theta", n)
        G = ca.MX.sym("G", len(self.gain_order))
        weights = pack.view(P, h_w)
        smooth = SmoothOps(*c.smoothing.resolved(c.law))
        gi = {nm: i for i, nm in enumerate(self.gain_order)}
        terms, costs, path, terminal, finals = [], [[] for _ in self.variations], [], [], []
        wn = G[gi["omega_n"]]
        for r, hd in zip(self.runs, run_handles, strict=True):
            if r.K not in rollouts:
                rollouts[r.K] = engine.rollout_function(step, r.K)
            ref = pack.view(P, hd["ref"])
            X, O = rollouts[r.K](pack.view(P, hd["xc0"]), ref, pack.view(P, hd["fl"]),
                                 ca.DM.zeros(1, r.K), pack.view(P, hd["p"]), G,
                                 pack.view(P, hd["cm"]), pack.view(P, hd["aux"]))
            finals.append(X[:, r.K - 1])
            lim = pack.view(P, hd["lim"])
            x = X[0, :]
            U = O[OUT["voltage"], :]
            t = run_terms(r.kind, x, ref[0, :], U, Ts=self.Ts, size=r.size, target=r.target,
                          direction=r.direction, bus=lim[0], ops=smooth)
            terms.append(ca.vertcat(*t))
            costs[r.variation].append(ca.dot(weights, ca.vertcat(*t)))
            S = ca.horzcat(pack.view(P, hd["xc0"]), X[:, : r.K - 1])
            v_s = G[gi["speed_kp"]] * (O[OUT["u_star"], :] - S[3, :]) + S[IDX["speed_integral"], :]
            v_c = G[gi["current_kp"]] * (v_s - S[4, :]) + S[IDX["current_integral"], :]
            aux = pack.view(P, hd["aux"])
            rows = [v_c / lim[0], v_s / lim[1], O[OUT["voltage_peak"], :] / lim[0],
                    O[OUT["current_ref_peak"], :] / lim[1], O[OUT["u_star_raw"], :] / aux[2],
                    X[4, :] / lim[1], X[2, :] / lim[2]]
            if c.limits.aggregate == "ks":
                path += [_ks(ca.horzcat(row, -row), c.limits.ks_rho) for row in rows]
            else:
                path += [ca.vec(row) for row in rows]
            if r.kind == "step":
                # at rest on the target sigma = omega_n^2 e: the last sample's sigma must be
                # that of an error within the settling band (catches slow drifts of the
                # estimates that the position does not show yet)
                terminal.append(O[OUT["sigma"], r.K - 1]
                                / (wn**2 * c.stability.terminal_band * r.size))
        loop_rows = self._loop_rows(step, pack, P, run_handles, finals, G)
        Jv = ca.vertcat(*[sum(cs) / len(cs) for cs in costs])
        terms = ca.horzcat(*terms).T
        path = ca.vertcat(*path)
        self.n_path_rows = path.numel()
        # terminal rows in [-1, 1]; loop-stability rows (growth rate [1/s]) in [-inf, 0]
        t_lb = [-1.0] * len(terminal) + [-np.inf] * len(loop_rows)
        t_ub = [1.0] * len(terminal) + [0.0] * len(loop_rows)
        terminal = ca.vertcat(*(terminal + loop_rows)) if t_lb else ca.MX(0, 1)
        self.n_terminal_rows = terminal.numel()
        core = ca.Function("eha_opt_core", [G, P], [Jv, terms, ca.vertcat(path, terminal)],
                           ["gains", "P"], ["J", "terms", "path"])
        Gu, val = self.gains_expr(u, pack.view(P, h_base))
        self._gain_fn = ca.Function("eha_opt_gains", [u, P], [Gu])
        Jv_u, terms_u, path_u = core(Gu, P)
        stab, self.stability_names, stab_lb, stab_ub = self._stability(val, G, gi)
        stab_f = ca.Function("stab", [G, u, P], [stab]) if stab is not None else None
        g_stab = stab_f(Gu, u, P) if stab_f is not None else ca.MX(0, 1)
        m = c.limits.margin
        nv = len(self.variations)
        ones = np.ones(self.n_path_rows)
        pl = np.concatenate([-m * ones, t_lb])
        pu = np.concatenate([m * ones, t_ub])
        if self.epigraph:
            tvar = ca.MX.sym("t")
            x_nlp = ca.vertcat(u, tvar)
            f = tvar
            top = Jv_u if self.worst else ca.sum1(Jv_u) / nv  # t >= each J_v, or the mean
            g = ca.vertcat(path_u, g_stab, top - tvar)
            lbg = np.concatenate([pl, stab_lb, -np.inf * np.ones(top.numel())])
            ubg = np.concatenate([pu, stab_ub, np.zeros(top.numel())])
        else:
            x_nlp = u
            f = ca.sum1(Jv_u) / nv
            g = ca.vertcat(path_u, g_stab)
            lbg = np.concatenate([pl, stab_lb])
            ubg = np.concatenate([pu, stab_ub])
        self.nlp = {"x": x_nlp, "p": P, "f": f, "g": g}
        self.lbg, self.ubg = lbg, ubg
        obj_u = ca.mmax(Jv_u) if self.worst else ca.sum1(Jv_u) / nv
        obj_G = ca.mmax(Jv) if self.worst else ca.sum1(Jv) / nv
        # Violation of the path and stability rows (0 when feasible), for the baseline.
        nrow = self.n_path_rows + self.n_terminal_rows + len(stab_lb)
        viol_u = _violation(ca.vertcat(path_u, g_stab), lbg[:nrow], ubg[:nrow])
        self.eval_theta = ca.Function("eha_opt_eval", [u, P], [obj_u, viol_u, Jv_u, terms_u],
                                      ["theta", "P"], ["objective", "violation", "J", "terms"])
        self.eval_gains = ca.Function("eha_opt_eval_gains", [G, P], [obj_G, Jv, terms, path],
                                      ["gains", "P"], ["objective", "J", "terms", "path"])
        self.grad_theta = ca.Function("eha_opt_grad", [u, P], [obj_u, ca.gradient(obj_u, u)],
                                      ["theta", "P"], ["objective", "gradient"])

    def _loop_rows(self, step, pack, P, handles, finals, G) -> list:
        """Loop-stability rows: for each plant variation's largest step, the growth rate
        ``log(||A^N||_F) / (N Ts)`` [1/s] of the sampled loop linearised at the end of the run
        (near rest on the target), ``N = 2^LOOP_POWER_LOG2``, over the states the loop uses.

        ``rho(A)^N <= ||A^N||_2 <= ||A^N||_F``, so a rate <= 0 certifies ``rho(A) <= 1`` (the
        closed-loop check's condition, :mod:`eha_design.verify.closed_loop`) and is smooth in
        the gains; large ``N`` makes it tight (a transient growth ``g`` of ``A^N`` costs
        ``log(g) / N`` of the rate). ``A`` is scaled by the state magnitudes of the starting
        design's run (a similarity: eigenvalues unchanged, less transient growth). Unused
        states (hold themselves, feed nothing: e.g. the PID terms of an SMC loop, eigenvalue
        1 by construction) are left out as the closed-loop check does.
        """
        from ..verify.closed_loop import _unused_states

        if not self.config.stability.loop_stability:
            return []
        n = step.size1_in(0)
        xs = ca.MX.sym("xs", n)
        ins = [ca.MX.sym(step.name_in(k), step.sparsity_in(k)) for k in range(1, 8)]
        nxt = step(xs, *ins)[0]
        fA = ca.Function("eha_opt_loop_A", [xs, *ins], [ca.jacobian(nxt, xs)])
        rows = []
        for v in range(len(self.variations)):
            cand = [(abs(r.size), k) for k, r in enumerate(self.runs)
                    if r.variation == v and r.kind == "step"]
            if not cand:
                continue
            k = max(cand)[1]
            r, hd = self.runs[k], handles[k]
            p = r.prep
            X, _ = engine.casadi_rollout(step, p.xc0, p.ref[: r.K], p.F_L[: r.K],
                                         np.zeros(r.K), p.p, self.base_gains, p.cm, p.aux)
            xK = X[-1] if np.isfinite(X).all() else p.xc0
            A0 = np.asarray(fA(xK, p.ref[r.K - 1], p.F_L[r.K - 1], 0.0, p.p, self.base_gains,
                               p.cm, p.aux), dtype=float)
            kept, _ = _unused_states(A0, np.zeros(n), np.zeros(n), [str(j) for j in range(n)])
            scale = np.maximum(np.max(np.abs(X), axis=0) if np.isfinite(X).all()
                               else np.abs(p.xc0), 1e-12)[kept]
            ref = pack.view(P, hd["ref"])
            A = fA(finals[k], ref[:, r.K - 1], pack.view(P, hd["fl"])[0, r.K - 1], 0.0,
                   pack.view(P, hd["p"]), G, pack.view(P, hd["cm"]), pack.view(P, hd["aux"]))
            A = A[kept, kept]
            A = ca.diag(1.0 / scale) @ A @ ca.diag(scale)
            rows.append(_log_power_norm(A, LOOP_POWER_LOG2) / self.Ts)
            self.loop_row_names.append(f"loop growth rate at the end of {r.label} "
                                       f"({self.variations[v].label}) <= 0 1/s")
        return rows

    def _stability(self, val, G, gi):
        """Stability rows ``g`` (MX, in u), their names and bounds (see the module docstring)."""
        s = self.config.stability
        rows, names, lb, ub = [], [], [], []

        def gain(n):
            return val[n] if n in val else G[gi[n]]

        def add(expr, name, lo, hi):
            rows.append(expr)
            names.append(name)
            lb.append(lo)
            ub.append(hi)

        if self.controller == "dvsmc":
            add((gain("xi_min") + gain("xi_max")) / s.min_damping,
                f"xi_min + xi_max >= {s.min_damping:g}", 1.0, np.inf)
        else:
            add(gain("xi") / s.min_damping, f"xi >= {s.min_damping:g}", 1.0, np.inf)
        add((G[gi["k_exp"]] + gain("epsilon") / gain("phi")) * self.Ts / s.max_reaching_Ts,
            f"(k_exp + epsilon/phi) Ts <= {s.max_reaching_Ts:g}", -np.inf, 1.0)
        w0 = val.get("omega0", self.design.observer.omega0 / self.design.observer.tau)
        add(w0 / (s.min_observer_ratio * gain("omega_n")),
            f"omega0 >= {s.min_observer_ratio:g} omega_n", 1.0, np.inf)
        add(w0 * self.Ts / s.max_omega0_Ts, f"omega0 Ts <= {s.max_omega0_Ts:g}", -np.inf, 1.0)
        if "omega0" in val:
            subs_syms = [observer.omega0, laws.g3, laws.A1, laws.A2, laws.A3]
            for name, expr, deg in eso_hurwitz_conditions(self.variant, self.placement):
                e = to_casadi([expr], dict(zip(subs_syms, [w0, *[self._cm_sym[i]
                                                               for i in range(4)]],
                                               strict=True)))[0]
                add(e / w0**deg, f"ESO Hurwitz: {name} (divided by omega0^{deg})", 0.0, np.inf)
        return (ca.vertcat(*rows) if rows else None), names, np.array(lb), np.array(ub)

    # ------------------------------------------------------------------ numeric helpers
    def evaluate_gains(self, gains) -> dict:
        """As :meth:`evaluate` for a full gain vector (e.g. the default design's)."""
        r = self.eval_gains(np.asarray(gains, dtype=float), self.P)
        path = np.asarray(r[3]).ravel()
        return {"objective": float(r[0]), "J": np.asarray(r[1]).ravel(),
                "terms": np.asarray(r[2]), "max_path": float(np.max(np.abs(path)))}


#: Multistart count of the paper laws' NLP when the configuration leaves it open.
PAPER_STARTS = 4
#: IPOPT iterations per start of the paper laws' NLP when the configuration leaves it open.
PAPER_MAX_ITER = 60

#: Epigraph form for the nominal problem too (minimise ``t`` subject to ``J <= t``; the
#: worst case over the robust set always uses it). It saves IPOPT the reverse-mode gradient of
#: the rollouts, but converges worse: measured on wang2021 (one 15 mm step, 0.3 s, one start
#: from the default design, 60 iterations): 0.77 s instead of 1.00 s, but true cost 0.272
#: instead of 0.0835 (the iterates keep t below J, so the best feasible iterate stays early).
EPIGRAPH = False

#: The loop-stability rows use ``||A^N||_F`` with ``N = 2^LOOP_POWER_LOG2`` (4096 samples,
#: 20 s at 200 Hz): a transient growth of 1e6 then adds only ln(1e6)/4096 = 0.0034 per sample
#: to the rate bound, against the ln(0.989) = -0.011 of the default design's slowest mode.
LOOP_POWER_LOG2 = 12


def _log_power_norm(A, k: int):
    """``log ||A^(2^k)||_F / 2^k`` by k normalised squarings (no overflow, smooth)."""
    s = ca.norm_fro(A)
    B, acc = A / s, ca.log(s)
    for _ in range(k):
        B = B @ B
        s = ca.norm_fro(B)
        B, acc = B / s, 2 * acc + ca.log(s)
    return acc / 2**k


def _ks(y, rho):
    """KS aggregate of a row: >= max(y), by at most ln(n)/rho (shifted: cannot overflow)."""
    m = ca.mmax(y)
    return m + ca.log(ca.sum2(ca.exp(rho * (y - m)))) / rho


def _violation(g, lb, ub):
    lo = ca.DM(np.where(np.isfinite(lb), lb, -1e300))
    hi = ca.DM(np.where(np.isfinite(ub), ub, 1e300))
    return ca.sum1(ca.fmax(0, lo - g) + ca.fmax(0, g - hi))


def _nominal_cm(model: Model, design: Design) -> np.ndarray:
    """The controller's model: the nominal plant, time-scaled as the design says."""
    return controller_coefficients(model, design)


def _variations(model: Model, config: OptimiseConfig) -> list[Variation]:
    """Nominal plant first, then the robust set (axes: each key at +-range; corners: 2^n)."""
    import itertools

    base = model if config.load is None else model.with_values({"load.force": config.load})
    out = [Variation("nominal", base)]
    if not config.robust.enabled:
        return out
    ranges = {k: r for k, r in config.robust.ranges.items() if r > 0}
    keys = list(ranges)
    if config.robust.set == "axes":
        combos = [{k: s} for k in keys for s in (-1, 1)]
    else:
        combos = [dict(zip(keys, signs, strict=True))
                  for signs in itertools.product((-1, 1), repeat=len(keys))]
    for combo in combos:
        changes = {k: base.value(k) * (1 + s * ranges[k]) for k, s in combo.items()}
        label = ", ".join(f"{k.split('.')[-1]} {'+' if s > 0 else '-'}{ranges[k]:.0%}"
                          for k, s in combo.items())
        out.append(Variation(label, base.with_values(changes), changes))
    return out
