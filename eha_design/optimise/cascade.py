"""The gain NLP of the cascade law (the default SMC / DV-SMC), and its optimisation.

The cascade law (:mod:`eha_design.controller.cascade_law`) reads its surface and reaching-law
gains and the move penalty lambda from the ``gains`` vector of the closed-loop graph
(:func:`eha_design.sim.graph.gain_names` with ``law = "cascade"``); the controller's ZOH model
and its Kalman gain are numbers in the same vector (``data0..``), computed outside CasADi by
:func:`eha_design.controller.cascade_design.cascade_data`. So:

- **IPOPT stage** (exact AD gradients through the rolled graph): the decision variables are
  :data:`CASCADE_VARIABLES` (DV-SMC: ``omega_n, xi_min, xi_max, delta, epsilon, phi,
  move_weight``; SMC: ``omega_n, xi, epsilon, phi, move_weight``), scaled to ``[0, 1]`` as the
  paper-law NLP does (:mod:`eha_design.optimise.problem`); the Kalman data are NLP parameters,
  held fixed for the current disturbance rate. lambda enters the law's formula directly, so it
  is an ordinary differentiable variable here.
- **Outer stage** (derivative-free, over what is not differentiable in the graph): the Kalman
  disturbance rate, on the grid :data:`RATE_FACTORS` times the start design's rate. Each rate
  only changes NLP parameters (the data vector and the loop's frequency data), so the compiled
  solver is reused: every rate is screened at the IPOPT optimum, the best is solved again by
  IPOPT from there.

**Cost** as the paper-law NLP, per run ``ITAE / (S T^2/2) + overshoot / S`` (smoothed |e| and
max in the NLP, exact on the re-simulation), mean over the runs, except that ``T`` in the ITAE
normalisation is the re-check's duration (three horizons, :attr:`CascadeProblem.itae_time`):
the cost over the horizon is then the re-check's cost without the settled tail, the one the
result must win.

**Constraints.** Per run, KS aggregates of the motor current ``|i| / current_limit`` and the
pressure ``|dp| / p_rated`` within ``limits.margin``. The drive's own clips of the current
reference and the voltage are not constrained: the cascade law drives the motor at the limits
it predicts, by design (the default design touches them on every large step). No terminal row
on the surface (the paper-law NLP has one): the cascade law's sigma is computed from the
Kalman estimates, which at rest carry the model's offsets (the press's default design ends
its steps settled with ``|sigma|`` 1.1-31 times the settling band's); settling is what the
re-check over three horizons verifies on the true loop. Then the linear sampled loop at rest
(plant, inner loops, filter, ZOH, Kalman, law: :func:`loop_response`), differentiable in the
gains: the peaks of ``|S_i(e^{jw})|`` over the frequency grid :data:`N_FREQ` of the loop
itself (Ms) and of the loop with half and all of ``LoopLimits.delay_margin_samples`` of extra
plant-input delay (a loop whose delay margin is below that delay has the rotated Nyquist curve
through -1 for some delay up to it, so these peaks grow without bound as the margin
approaches it), each as a KS aggregate bounded by the larger of its limit (``ms_max``,
:data:`DELAYED_MS_FACTOR` ``ms_max``) and the start design's own value; the design checks'
``(k_exp + epsilon/phi) Ts <= stability.max_reaching_Ts``, the damping at ``e = 0`` and the
Kalman filter's slowest error mode ``>= KALMAN_MIN_RATE_FRACTION omega_n`` (the filter's rate is
a parameter). Where the start design misses a limit, its own value is the bound: the optimiser
may not make the loop less robust than the start, nor less robust than the limits allow. The
closed-loop check of the result (:mod:`eha_design.verify.closed_loop`) is the authority; these
rows keep IPOPT where it is likely to pass.

**Verification** (:func:`optimise_cascade`): the candidate is re-simulated on the true loop
(:func:`eha_design.optimise.solve.resimulate`), re-checked over three horizons
(:func:`eha_design.optimise.solve.recheck`), must cost less there than the start design, and
must pass :func:`eha_design.verify.checks.check_design`; a required check the start design
fails too is allowed only where the result is no worse on its value (Ms, delay margin) and the
loop stays stable. A candidate that fails is backtracked towards the start (halving the step
in the scaled variables, :data:`BACKTRACK`); a result that still fails is reported failed.
"""

from __future__ import annotations

import dataclasses
import math
from functools import cache

import casadi as ca
import numpy as np

from ..controller import laws
from ..controller.cascade_design import cascade_data, cascade_model, kalman_design
from ..controller.cascade_law import NK, controller_function
from ..controller.design import Design, DVSMCGains, SMCGains
from ..errors import DesignError, ParameterError
from ..model.params import Model
from ..sim import engine
from ..sim.graph import OUT, gain_names
from ..sim.run import prepare, substeps_for
from ..verify.checks import KALMAN_MIN_RATE_FRACTION
from ..verify.closed_loop import LoopLimits
from .config import SCALE, UNITS, OptimiseConfig
from .problem import (
    GainScaling,
    Run,
    SmoothOps,
    _ks,
    _Pack,
    _variations,
    _violation,
    run_terms,
)
from .scenarios import horizon_for, nlp_substeps, step_sizes

__all__ = ["BACKTRACK", "CONSTRAINT_NAMES", "N_FREQ", "RATE_FACTORS", "CascadeProblem",
           "cascade_bounds", "frequency_grid", "loop_response"]

#: IPOPT starts of the first stage when the configuration leaves it open: the start design's
#: gains only (the tuned default, which the result must beat; each solve costs seconds and
#: the outer stage adds one more). ``optimise.starts`` adds screened random points.
CASCADE_STARTS = 1
#: IPOPT iterations per solve when the configuration leaves it open. Measured on compact_eha
#: (default problem, compiled): the first stage reached NLP cost 0.037223 in 30 iterations
#: and 0.037217 in 60 (both stopped at the limit, the best feasible iterate kept), and the
#: written design was the same; 30 halves the search time.
CASCADE_MAX_ITER = 30
#: Path constraints of every run (KS aggregates, normalised by the limit).
CONSTRAINT_NAMES = ("current", "pressure")
#: Frequencies of the loop rows: log-spaced below 0.3 rad/sample (the low-frequency peaks of
#: the slow models, 23-46 rad/s at 200 Hz), linear up to the Nyquist frequency pi (where
#: wang2021's peak sits).
N_FREQ = (80, 160)
#: The disturbance rates the outer stage tries, as factors of the start design's rate (the
#: default design's own grid spans 1-2 omega_n, tuning.defaults.CASCADE_DISTURBANCE_FACTORS).
RATE_FACTORS = (0.5, 0.75, 1.5, 2.0)
#: Fractions of the step from the start to the IPOPT result tried when the result fails its
#: verification (the start itself is not a result).
BACKTRACK = (0.5, 0.25)
#: Bound on the sensitivity peak of the loop with the extra delay, as a multiple of
#: ``LoopLimits.ms_max``: the delay may bring the Nyquist curve at most half-way closer to -1.
#: (Measured, ``tests``-independent: the default designs have 3.4-8.6 at one sample where
#: their delay margin is 1.7-1.9 samples; an unconstrained wang2021 optimum with a delay
#: margin of 0.95 samples had 29.5.)
DELAYED_MS_FACTOR = 2.0
#: Weight of the exterior quadratic penalty on the limits beyond ``limits.margin`` (the
#: derivative-free baseline's constraint penalty, solve.BASELINE_PENALTY, is 1e3 too).
PATH_PENALTY = 1e3
#: Slack of the rows that restate a design check's limit exactly (IPOPT meets a constraint
#: to ~1e-5 relative; the check does not forgive that).
ROW_SLACK = 1e-3
#: Fraction of the check's Ms limit the NLP's loop rows may use: their loop is the exact ZOH
#: of the linear cascade, the check's the RK4 graph linearised at its equilibrium, and the two
#: Ms differ by up to 11 % on the shipped models (industrial_press_100kn default design: 1.608
#: at 628 rad/s against 1.793 at 399 rad/s; the others within 0.6 %).
LOOP_MARGIN = 0.9
#: KS sharpness of the loop rows (values near 1: conservative by <= ln(240)/200 = 2.7 %).
LOOP_KS_RHO = 200.0


def frequency_grid() -> np.ndarray:
    """The loop rows' frequencies [rad/sample] in (0, pi] (:data:`N_FREQ`)."""
    lo, hi = N_FREQ
    return np.concatenate([np.logspace(-3, math.log10(0.3), lo, endpoint=False),
                           np.linspace(0.3, math.pi, hi)])


def cascade_bounds(design: Design, controller: str) -> dict[str, tuple[float, float]]:
    """Default bounds of the cascade variables, relative to the start design (its gains follow
    from the model's time scales, :func:`eha_design.tuning.defaults.default_cascade_gains`).

    ``omega_n`` from a quarter of the start to twice it, at most a tenth of the sample rate
    ``0.2 pi / Ts`` (the paper laws' bound, :func:`eha_design.tuning.defaults.
    default_outer_gains`); ``epsilon`` and ``phi`` two decades either side, ``delta`` three;
    damping ratios ``[0, 1.5]`` (``xi`` ``[0.05, 2]``); ``move_weight`` ``[0, 5]``.
    """
    block = getattr(design, controller)
    wn = float(block.omega_n)
    cap = 0.2 * math.pi / design.sample_time
    out = {"omega_n": (wn / 4, max(min(2 * wn, cap), wn * 1.01)),
           "epsilon": (block.epsilon / 100, block.epsilon * 100),
           "phi": (block.phi / 100, block.phi * 100),
           "move_weight": (0.0, 5.0)}
    if controller == "dvsmc":
        out.update(xi_min=(0.0, 1.5), xi_max=(0.0, 1.5),
                   delta=(block.delta / 1e3, block.delta * 1e3))
    else:
        out["xi"] = (0.05, 2.0)
    return out


@cache
def _law_jacobian(controller: str, reaching: str, horizon: int, sample_time: float,
                  filtered: bool) -> ca.Function:
    """``J(r, data, gains, move_weight, kp) -> (du/dy, du/dx_prev, du/du_prev, dxh/dy,
    dxh/dx_prev, dxh/du_prev)`` of the cascade controller at rest (zero state, limits
    inactive, the reference ``r`` [m] a hair off so sigma is inside the layer)."""
    f = controller_function(controller, reaching, horizon, sample_time, filtered)
    y, xp, up, r = ca.SX.sym("y", 3), ca.SX.sym("xp", NK), ca.SX.sym("up"), ca.SX.sym("r")
    data = ca.SX.sym("data", f.size1_in(4))
    gains = ca.SX.sym("gains", f.size1_in(5))
    lam, kp = ca.SX.sym("lam"), ca.SX.sym("kp")
    u, _, xh = f(ca.vertcat(r, 0, 0, 0), y, xp, up, data, gains, lam, ca.DM([1e300, 1e300]),
                 kp, 1e300, 1.0)
    outs = [ca.jacobian(u, y), ca.jacobian(u, xp), ca.jacobian(u, up), ca.jacobian(xh, y),
            ca.jacobian(xh, xp), ca.jacobian(xh, up)]
    v = ca.vertcat(y, xp, up)
    outs = ca.substitute(outs, [v], [ca.DM.zeros(v.shape)])
    return ca.Function("cascade_law_jacobian", [r, data, gains, lam, kp], outs,
                       ["r", "data", "gains", "move_weight", "kp"],
                       ["uy", "ux", "uu", "xy", "xx", "xu"])


def loop_response(model: Model, design: Design, controller: str, data: np.ndarray,
                  w: np.ndarray) -> dict[str, np.ndarray]:
    """The numeric frequency data of the linear sampled loop (see the module docstring).

    The plant (the model's ZOH cascade, :func:`eha_design.controller.cascade_design.
    cascade_model`) ``Y = P(z) U_a`` and the Kalman update ``xh_k = xy y_k + xx xh_{k-1} + xu
    u_{k-1}`` do not depend on the law's gains; the law at rest is ``u_k = uy y_k + ux
    xh_{k-1} + uu u_{k-1}`` with ``uy, ux, uu`` functions of the gains. With ``z = e^{jw}``,
    ``Xh = Wy Y + Wu U``, ``Wy = (I - xx/z)^{-1} xy``, ``Wu = (I - xx/z)^{-1} xu / z``:

        a = uy . P + ux . Va,   b = ux . Vb + uu / z,   Va = Wy P / z,  Vb = Wu / z,
        S_i = (1 - b) / (1 - a - b),   T_i = 1 - S_i = -a / (1 - a - b)

    (``U = a/(1 - b) U_a`` and ``U_a = U + D``). Returns the real and imaginary parts of
    ``P`` (nf x 3), ``Va``, ``Vb`` (nf x NK) and ``z^{-1}`` (nf).
    """
    cm = cascade_model(model, design)
    kb = design.cascade
    block = getattr(design, controller)
    J = _law_jacobian(controller, block.reaching, kb.horizon, design.sample_time, cm.filtered)
    gains = [getattr(block, str(s)) for s in laws.GAINS[controller]]
    outs = J(1e-9 * model.cylinder.stroke, data, gains, kb.move_weight, design.speed_loop.kp)
    xy, xx, xu = (np.asarray(v, dtype=float) for v in outs[3:])
    n = NK
    I = np.eye(n)
    Pz, Va, Vb = [], [], []
    for wk in w:
        z = np.exp(1j * wk)
        P = cm.C @ np.linalg.solve(z * I - cm.Phi, cm.Gamma)
        Minv = np.linalg.inv(I - xx / z)
        Wy, Wu = Minv @ xy, (Minv @ xu).ravel() / z
        Pz.append(P)
        Va.append(Wy @ P / z)
        Vb.append(Wu / z)
    Pz, Va, Vb = (np.array(v) for v in (Pz, Va, Vb))
    zi = np.exp(-1j * np.asarray(w))
    return {"Pr": Pz.real, "Pi": Pz.imag, "Var": Va.real, "Vai": Va.imag, "Vbr": Vb.real,
            "Vbi": Vb.imag, "zr": zi.real, "zi": zi.imag}


def _loop_values(uy, ux, uu, L, delays, w) -> list:
    """``|S_i|`` at the grid of the loop with each extra plant-input delay in ``delays``
    [samples] (0: the loop itself), CasADi or NumPy (see :func:`loop_response`): the delay
    multiplies ``a`` (which holds the plant ``P``) by ``e^{-jw tau}``."""
    ar = L["Pr"] @ uy + L["Var"] @ ux
    ai = L["Pi"] @ uy + L["Vai"] @ ux
    br = L["Vbr"] @ ux + uu * L["zr"]
    bi = L["Vbi"] @ ux + uu * L["zi"]
    sym = isinstance(uy, ca.MX | ca.SX)
    sqrt = ca.sqrt if sym else np.sqrt
    num = (1 - br) ** 2 + bi**2
    out = []
    for tau in delays:
        c = np.cos(tau * np.asarray(w, dtype=float))
        s = -np.sin(tau * np.asarray(w, dtype=float))
        c, s = (ca.DM(c), ca.DM(s)) if sym else (c, s)
        dr = ar * c - ai * s  # Re(a e^{-jw tau})
        di = ar * s + ai * c
        out.append(sqrt(num / ((1 - br - dr) ** 2 + (bi + di) ** 2)))
    return out


class CascadeProblem(GainScaling):
    """The cascade-law NLP for ``model`` under ``config``, from ``design`` (module docstring).

    The same interface as :class:`eha_design.optimise.problem.Problem` (what
    :mod:`eha_design.optimise.solve` uses), plus :meth:`set_rate` (the outer stage).
    """

    law = "cascade"

    def __init__(self, model: Model, config: OptimiseConfig, design: Design,
                 loop_limits: LoopLimits | None = None):
        if design.law != "cascade" or design.cascade is None:
            raise DesignError("the cascade optimiser needs a design with law = 'cascade' and "
                              f"a [design.cascade] block; received law {design.law!r}")
        c = config if config.law == "cascade" else config.replace(law="cascade")
        if c.starts is None:
            c = c.replace(starts=CASCADE_STARTS)
        if c.max_iter is None:
            c = c.replace(max_iter=CASCADE_MAX_ITER)
        self.model, self.config, self.design = model, c, design
        self.controller = c.controller
        block = getattr(design, c.controller)
        if block.reaching == "sign":
            raise DesignError(f"design.{c.controller}.reaching = 'sign' is discontinuous in "
                              "sigma: gradient optimisation needs 'sat' or 'exponential'")
        self.loop_limits = loop_limits or LoopLimits()
        self.Ts = design.sample_time
        self.horizon_samples = design.cascade.horizon
        self.gain_order = gain_names(c.controller, "cascade", self.horizon_samples)
        self.names = c.variables
        rel = cascade_bounds(design, c.controller)
        self.lower = np.array([c.bounds.get(n, rel[n])[0] for n in self.names])
        self.upper = np.array([c.bounds.get(n, rel[n])[1] for n in self.names])
        for k, n in enumerate(self.names):
            if SCALE[n] == "log" and not self.lower[k] > 0:
                raise DesignError(f"optimise bounds of {n} must be > 0 {UNITS[n]} (log scale); "
                                  f"received {self.lower[k]!r}")
        self.variations = _variations(model, c)
        self.steps = step_sizes(model, c)
        self.horizon = (horizon_for(model, design, c.controller, self.steps)
                        if c.horizon is None else c.horizon)
        # the simulator's own substeps (|lambda| h <= 1), not the paper NLP's looser bound 2:
        # the Kalman filter's exact ZOH model sees the RK4 error of a coarse integration as a
        # disturbance (measured, aerospace_fcs_20kn default design, default problem: 13
        # substeps put its cost at 0.00796, the true loop's 25 at 0.00425, and an "optimum"
        # of the coarse NLP lost on the true loop)
        self.n_sub = (max(substeps_for(v.model, design) for v in self.variations)
                      if c.n_sub is None else nlp_substeps([v.model for v in self.variations],
                                                           design, c.n_sub))
        self.rate = float(design.cascade.disturbance_rate)
        self.runs = self._runs()
        #: ITAE normalised over the re-check's duration (solve.RECHECK_FACTOR horizons), so
        #: that the NLP ranks designs as the re-check judges them: ITAE / (S T^2/2) over 3
        #: horizons weights the overshoot 9x more against the ITAE than over one (measured:
        #: a wang2021 optimum of the one-horizon cost, 15 mm over 0.25 s, settled sooner but
        #: overshot 35 um instead of 11 um and lost the re-check, 0.01228 against 0.01113).
        from .solve import RECHECK_FACTOR

        self.itae_time = RECHECK_FACTOR * self.runs[0].K * self.Ts
        self.base_gains = np.asarray(self.runs[0].prep.gains, dtype=float)
        if c.robust.enabled:
            raise DesignError("the cascade optimiser is nominal: optimise.robust is implemented "
                              "for the paper laws (law = 'continuous' or 'sampled')")
        self.worst, self.epigraph = False, False
        self.w = frequency_grid()
        d = float(self.loop_limits.delay_margin_samples)
        #: extra plant-input delays of the loop rows [samples]: none (Ms), half and all of the
        #: required delay margin
        self.delays = (0.0, 0.5 * d, d)
        self.notes: list[str] = []
        self._build()

    # ------------------------------------------------------------------ scenarios
    def _runs(self) -> list[Run]:
        c = self.config
        if c.sine is not None:
            raise DesignError("the cascade optimiser runs step scenarios only; remove "
                              "optimise.sine (or optimise the paper laws: law = 'continuous')")
        stroke = self.model.cylinder.stroke
        for s in self.steps:
            if not (0.0 <= c.x0 + min(s, 0.0) and c.x0 + max(s, 0.0) <= stroke):
                raise ParameterError(f"optimise scenario step {s!r} m from x0 = {c.x0!r} m "
                                     f"leaves the stroke [0, {stroke:g}] m")
        runs = []
        for v, var in enumerate(self.variations):
            for s in self.steps:
                target = c.x0 + s
                prep = prepare(var.model, c.controller, target, self.horizon, self.design,
                               x0=c.x0, n_sub=self.n_sub, law="cascade",
                               controller_model=self.variations[0].model)
                K = len(prep.time) - 1
                runs.append(Run(f"step {s * 1e3:g} mm", "step", v, target, K * self.Ts, K,
                                abs(s), target, prep, c.x0))
        return runs

    # ------------------------------------------------------------------ gains
    def _rate_design(self, rate: float) -> Design:
        return self.design.replace(cascade=dataclasses.replace(self.design.cascade,
                                                               disturbance_rate=float(rate)))

    def _data(self, rate: float) -> np.ndarray:
        nominal = self.variations[0].model
        return cascade_data(nominal, self._rate_design(rate), self.controller,
                            filtered=self.runs[0].prep.structure["filtered"])

    def design_values(self, design: Design | None = None) -> dict[str, float]:
        """The decision variables' values in a design."""
        design = self.design if design is None else design
        block = getattr(design, self.controller)
        return {n: float(design.cascade.move_weight if n == "move_weight"
                         else getattr(block, n)) for n in self.names}

    def full_gains(self, u) -> np.ndarray:
        """The step function's gain vector at the scaled point ``u`` (current rate)."""
        return np.asarray(self._gain_fn(np.asarray(u)[: len(self.names)], self.P)).ravel()

    def to_design(self, u, source: str = "", rate: float | None = None) -> Design:
        """The design with the gains at ``u`` and the disturbance rate (default: current)."""
        vals = self.gains(u)
        block = getattr(self.design, self.controller)
        cls = DVSMCGains if self.controller == "dvsmc" else SMCGains
        kw = {**block.to_dict(), **{k: v for k, v in vals.items() if k != "move_weight"}}
        kb = self.design.cascade
        cg = dataclasses.replace(kb, disturbance_rate=self.rate if rate is None else rate,
                                 move_weight=vals.get("move_weight", kb.move_weight))
        return self.design.replace(**{self.controller: cls(**kw)}, cascade=cg,
                                   source=source or self.design.source)

    # ------------------------------------------------------------------ outer stage
    def set_rate(self, rate: float) -> None:
        """Use the Kalman filter of disturbance rate ``rate`` [1/s]: new data in P (the
        compiled solver stays valid: only parameters change)."""
        data = self._data(rate)
        a, b = self._data_slice
        self.base_gains = self.base_gains.copy()
        self.base_gains[a:b] = data
        self.P[self._slot(self._h_base)][a:b] = data
        L = loop_response(self.variations[0].model, self._rate_design(rate), self.controller,
                          data, self.w)
        self.P[self._slot(self._h_loop)] = _loop_pack(L)
        self.P[self._slot(self._h_kal)] = self._slowest_rate(rate) * self._kalman_relief
        self.rate = float(rate)

    def _slowest_rate(self, rate: float) -> float:
        """The slowest error-mode decay rate [1/s] of the Kalman filter of ``rate``."""
        nominal = self.variations[0].model
        d = self._rate_design(rate)
        kb = d.cascade
        kal = kalman_design(nominal, cascade_model(nominal, d), kb.disturbance_rate,
                            (kb.position_noise, kb.speed_noise, kb.current_noise))
        return float(kal.slowest_rate)

    def _slot(self, handle) -> slice:
        a, b, _ = self._pack.slices[handle]
        return slice(a, b)

    # ------------------------------------------------------------------ graph
    def _build(self) -> None:
        c = self.config
        pack = _Pack()
        self._pack = pack
        gi = {nm: i for i, nm in enumerate(self.gain_order)}
        self._data_slice = (gi["data0"], gi["data0"] + len(self._data(self.rate)))
        self._h_base = pack.add(self.base_gains)
        h_w = pack.add([c.weights.itae, c.weights.overshoot, c.weights.effort,
                        c.weights.tracking])
        nominal = self.variations[0].model
        L = loop_response(nominal, self.design, self.controller,
                          self.base_gains[slice(*self._data_slice)], self.w)
        self._h_loop = pack.add(_loop_pack(L))
        # the Kalman row's normaliser: the slowest error rate, relieved to the start's own
        # ratio where the start misses the check's limit (no worse than the start)
        slowest0 = self._slowest_rate(self.rate)
        ratio0 = KALMAN_MIN_RATE_FRACTION * float(block_gain(self.design, self.controller,
                                                             "omega_n")) / slowest0
        # (only there: a start that meets the limit by less than the slack must not lend the
        # optimum a relief the check does not give; measured on industrial_press_100kn, whose
        # default has the rate exactly omega_n: the optimum missed the check by 0.1 %)
        self._kalman_relief = ratio0 * (1 + 2 * ROW_SLACK) if ratio0 > 1.0 else 1.0
        self._h_kal = pack.add([slowest0 * self._kalman_relief])
        peaks, ks0 = self._loop_at(self.base_gains, L)
        self.loop_start = peaks
        # bounds on the KS aggregates (above the max by <= ln(nf)/rho): the limit, or the
        # start's own aggregate where the start misses the limit (no worse than the start)
        lim = LOOP_MARGIN * self.loop_limits.ms_max
        self.loop_bounds = [max(b, k) for b, k in zip(
            [lim] + [DELAYED_MS_FACTOR * lim] * (len(self.delays) - 1), ks0, strict=True)]
        if peaks[0] > lim:
            self.notes.append(f"the start design's linear loop has Ms = {peaks[0]:.4g} > "
                              f"{lim:g}: the optimiser keeps Ms <= {self.loop_bounds[0]:.4g} "
                              "(no worse than the start)")
        handles = []
        for r in self.runs:
            p = r.prep
            handles.append(dict(xc0=pack.add(p.xc0), ref=pack.add(p.ref[: r.K].T),
                                fl=pack.add(p.F_L[None, : r.K]), p=pack.add(p.p),
                                cm=pack.add(p.cm), aux=pack.add(p.aux),
                                lim=pack.add([p.aux[1], self._pressure(r)])))
        self.P = pack.numeric()
        P = ca.MX.sym("P", pack.n)
        step = self.runs[0].prep.step()
        n = len(self.names)
        u = ca.MX.sym("theta", n)
        G = ca.MX.sym("G", len(self.gain_order))
        weights = pack.view(P, h_w)
        smooth = SmoothOps(*c.smoothing.resolved("cascade"))
        rollouts, terms, costs, path = {}, [], [[] for _ in self.variations], []
        for r, hd in zip(self.runs, handles, strict=True):
            if r.K not in rollouts:
                rollouts[r.K] = engine.rollout_function(step, r.K)
            ref = pack.view(P, hd["ref"])
            X, O = rollouts[r.K](pack.view(P, hd["xc0"]), ref, pack.view(P, hd["fl"]),
                                 ca.DM.zeros(1, r.K), pack.view(P, hd["p"]), G,
                                 pack.view(P, hd["cm"]), pack.view(P, hd["aux"]))
            lim = pack.view(P, hd["lim"])
            t = run_terms("step", X[0, :], ref[0, :], O[OUT["voltage"], :], Ts=self.Ts,
                          size=r.size, target=r.target, direction=r.direction,
                          bus=pack.view(P, hd["aux"])[0], ops=smooth,
                          itae_time=self.itae_time)
            terms.append(ca.vertcat(*t))
            costs[r.variation].append(ca.dot(weights, ca.vertcat(*t)))
            for row in (X[4, :] / lim[0], X[2, :] / lim[1]):
                path.append(_ks(ca.horzcat(row, -row), c.limits.ks_rho))
        self.n_path_rows = len(path)
        Jv = ca.vertcat(*[sum(cs) / len(cs) for cs in costs])
        terms = ca.horzcat(*terms).T
        loop = self._loop_rows(G, gi, pack.view(P, self._h_loop), P)
        m = c.limits.margin
        path = ca.vertcat(*path)
        # the limits as an exterior quadratic penalty on the objective: zero inside the
        # margin, so the optimum is unchanged where they are inactive, and no constraint row
        # through the rollouts (whose forward-mode Jacobian cost IPOPT 70 % of its time,
        # wang2021: 2.9 of 4.2 s)
        pen = PATH_PENALTY * ca.sumsqr(ca.fmax(0, path - m))
        # two functions, so that the constraint Jacobian (the loop rows) does not
        # differentiate the rollouts (CasADi differentiates every output of a called function)
        core = ca.Function("eha_opt_cascade_core", [G, P], [Jv, terms, pen, path],
                           ["gains", "P"], ["J", "terms", "penalty", "path"])
        loop_f = ca.Function("eha_opt_cascade_loop", [G, P], [ca.vertcat(*loop)],
                             ["gains", "P"], ["loop"])
        Gu, val = self.gains_expr(u, pack.view(P, self._h_base))
        self._gain_fn = ca.Function("eha_opt_cascade_gains", [u, P], [Gu])
        Jv_u, terms_u, pen_u, _ = core(Gu, P)
        rows_u = loop_f(Gu, P)
        stab, self.stability_names, s_lb, s_ub = [], [], [], []
        s = c.stability
        if self.controller == "dvsmc":
            xs = Gu[gi["xi_min"]] + Gu[gi["xi_max"]]
        else:
            xs = Gu[gi["xi"]]
        stab.append(xs / s.min_damping)
        self.stability_names.append(f"damping at e = 0 >= {s.min_damping:g}")
        s_lb.append(1.0)
        s_ub.append(np.inf)
        # the design check's Kalman row: the slowest error mode at least
        # KALMAN_MIN_RATE_FRACTION omega_n (the filter's rate is a parameter here)
        kal = pack.view(P, self._h_kal)
        stab.append(KALMAN_MIN_RATE_FRACTION * Gu[gi["omega_n"]] / kal[0])
        self.stability_names.append(
            f"omega_n <= slowest Kalman error rate / {KALMAN_MIN_RATE_FRACTION:g}"
            + (f" (x {self._kalman_relief:.4g}: the start misses it)"
               if self._kalman_relief > 1 else ""))
        s_lb.append(-np.inf)
        s_ub.append(1.0 - ROW_SLACK)
        # the design check's sampled boundary layer, (k_exp + epsilon/phi) Ts <= 1
        stab.append((Gu[gi["k_exp"]] + Gu[gi["epsilon"]] / Gu[gi["phi"]]) * self.Ts
                    / s.max_reaching_Ts)
        self.stability_names.append(f"(k_exp + epsilon/phi) Ts <= {s.max_reaching_Ts:g}")
        s_lb.append(-np.inf)
        s_ub.append(1.0)
        lbg = np.concatenate([[-np.inf] * len(loop), s_lb])
        ubg = np.concatenate([[1.0] * len(loop), s_ub])
        self.path_names = [f"{r.label}: {q} within {m:g} of its limit (penalty)"
                           for r in self.runs for q in CONSTRAINT_NAMES]
        self.row_names = ([f"linear loop |S_i| with {t:g} sample(s) of extra delay <= {b:.4g}"
                           for t, b in zip(self.delays, self.loop_bounds, strict=True)]
                          + self.stability_names)
        self.n_terminal_rows = len(loop)
        g = ca.vertcat(rows_u, *stab)
        nv = len(self.variations)
        obj_u = ca.sum1(Jv_u) / nv + pen_u
        Jg, _, pen_g, path_g = core(G, P)
        obj_G = ca.sum1(Jg) / nv + pen_g
        self.nlp = {"x": u, "p": P, "f": obj_u, "g": g}
        self.lbg, self.ubg = lbg, ubg
        viol = _violation(g, lbg, ubg)
        self.eval_theta = ca.Function("eha_opt_eval", [u, P], [obj_u, viol, Jv_u, terms_u],
                                      ["theta", "P"], ["objective", "violation", "J", "terms"])
        self.eval_gains = ca.Function("eha_opt_eval_gains", [G, P], [obj_G, Jv, terms, path_g],
                                      ["gains", "P"], ["objective", "J", "terms", "path"])
        self.grad_theta = ca.Function("eha_opt_grad", [u, P], [obj_u, ca.gradient(obj_u, u)],
                                      ["theta", "P"], ["objective", "gradient"])
        self._loop_fn = ca.Function("eha_opt_loop", [G, P], [ca.vertcat(*self._loop_raw)])

    def _law_inputs(self, G, gi):
        block = [G[gi[str(sym)]] for sym in laws.GAINS[self.controller]]
        a, b = self._data_slice
        return G[a:b], ca.vertcat(*block), G[gi["move_weight"]], G[gi["speed_kp"]]

    def _loop_rows(self, G, gi, Lvec, P) -> list:
        """KS aggregates of ``|S_i|`` over the grid with each of :attr:`delays`, each divided
        by its bound (rows <= 1)."""
        data, lg, lam, kp = self._law_inputs(G, gi)
        s = getattr(self.design, self.controller)
        cmf = cascade_model(self.variations[0].model, self.design).filtered
        J = _law_jacobian(self.controller, s.reaching, self.horizon_samples, self.Ts, cmf)
        uy, ux, uu, *_ = J(1e-9 * self.model.cylinder.stroke, data, lg, lam, kp)
        L = _loop_unpack(Lvec, len(self.w))
        S = _loop_values(uy.T, ux.T, uu, L, self.delays, self.w)
        self._loop_raw = [ca.mmax(v) for v in S]
        return [_ks(v.T, LOOP_KS_RHO) / b for v, b in zip(S, self.loop_bounds, strict=True)]

    def _loop_at(self, gains, L) -> tuple[list[float], list[float]]:
        """``(peaks, KS aggregates)`` of ``|S_i|`` with each of :attr:`delays` on the grid, for
        a full gain vector (NumPy)."""
        gi = {nm: i for i, nm in enumerate(self.gain_order)}
        a, b = self._data_slice
        block = getattr(self.design, self.controller)
        lg = [gains[gi[str(sym)]] for sym in laws.GAINS[self.controller]]
        cmf = cascade_model(self.variations[0].model, self.design).filtered
        J = _law_jacobian(self.controller, block.reaching, self.horizon_samples, self.Ts, cmf)
        uy, ux, uu, *_ = (np.asarray(v, dtype=float) for v in J(
            1e-9 * self.model.cylinder.stroke, gains[a:b], lg, gains[gi["move_weight"]],
            gains[gi["speed_kp"]]))
        S = _loop_values(uy.ravel(), ux.ravel(), float(uu.ravel()[0]), L, self.delays, self.w)
        return ([float(np.max(v)) for v in S], [_ks_numeric(v, LOOP_KS_RHO) for v in S])

    def loop_values(self, u) -> list[float]:
        """Peaks of ``|S_i|`` on the grid with each of :attr:`delays`, at the scaled point
        ``u`` (current disturbance rate)."""
        return [float(v) for v in np.asarray(self._loop_fn(self.full_gains(u), self.P)).ravel()]



def block_gain(design: Design, controller: str, name: str) -> float:
    """A gain of the design's ``controller`` block."""
    return float(getattr(getattr(design, controller), name))


def _ks_numeric(v, rho: float) -> float:
    """The KS aggregate of :func:`eha_design.optimise.problem._ks`, in NumPy."""
    v = np.asarray(v, dtype=float).ravel()
    m = float(np.max(v))
    return m + float(np.log(np.sum(np.exp(rho * (v - m))))) / rho


_LOOP_KEYS = ("Pr", "Pi", "Var", "Vai", "Vbr", "Vbi", "zr", "zi")


def _loop_pack(L: dict) -> np.ndarray:
    return np.concatenate([np.asarray(L[k], dtype=float).ravel(order="F") for k in _LOOP_KEYS])


def _loop_unpack(vec, nf: int) -> dict:
    """Views of the packed loop data (column-major blocks, as :func:`_loop_pack` writes)."""
    shapes = {"Pr": (nf, 3), "Pi": (nf, 3), "Var": (nf, NK), "Vai": (nf, NK), "Vbr": (nf, NK),
              "Vbi": (nf, NK), "zr": (nf, 1), "zi": (nf, 1)}
    out, off = {}, 0
    for k in _LOOP_KEYS:
        r, c = shapes[k]
        out[k] = ca.reshape(vec[off:off + r * c], r, c)
        off += r * c
    return out


# --------------------------------------------------------------------------- optimisation


def _check_verdict(checks: list, start_checks: list) -> tuple[list[str], list[str]]:
    """``(failures, notes)`` of the result's design checks against the start design's.

    A failed required check fails the result, unless the start design fails it too and the
    result is no worse on its value: Ms not larger, the delay margin not smaller (relative
    tolerance 1e-3: the linearisation's equilibrium is found to 1e-9, the frequency search to
    better than 1e-4), another row (a verification step) failed the same way. An unstable
    loop (spectral radius >= 1) always fails.
    """
    before = {r.name: r for r in start_checks}
    why, notes = [], []
    for r in checks:
        if not r.required or r.passed:
            continue
        text = f"design check failed: {r.name}: value {r.value:.4g} ({r.detail})"
        b = before.get(r.name)
        if "spectral radius" in r.name or b is None or b.passed:
            why.append(text)
        elif "Ms <=" in r.name and not r.value <= b.value * (1 + 1e-3):
            why.append(f"{text}; worse than the start design's {b.value:.4g}")
        elif "delay margin" in r.name and not r.value >= b.value * (1 - 1e-3):
            why.append(f"{text}; worse than the start design's {b.value:.4g}")
        else:
            notes.append(f"{text}; the start design fails it too (value {b.value:.4g}), the "
                         "result is no worse")
    return why, notes


def optimise_cascade(model: Model, config: OptimiseConfig, design: Design, *,
                     compile: bool | None = None, progress=None):
    """Optimise the cascade law's gains of ``design`` for ``model`` (module docstring).

    Returns an :class:`eha_design.optimise.solve.OptimisationResult`; ``timing`` also holds
    ``stage1_s`` (the IPOPT solves at the start's disturbance rate, the part the
    derivative-free baseline is compared with) and ``rate_s`` (the outer stage), ``stage1``
    the true cost of that stage's result.
    """
    import time

    from .compile import build
    from .solve import (
        BASELINE_PENALTY,
        OptimisationResult,
        _design_checks,
        _draw_starts,
        _Progress,
        _say,
        _solve_start,
        _verdict,
        recheck,
        resimulate,
        run_baseline,
        smoothing_gap,
    )

    t_all = time.perf_counter()
    problem = CascadeProblem(model, config, design)
    c = problem.config
    nx = len(problem.names) + (1 if problem.epigraph else 0)
    cb = _Progress(nx, problem.lbg, problem.ubg, problem.P.size)
    _say(progress, f"problem (cascade law): {len(problem.names)} gains, {len(problem.runs)} "
         f"runs of {problem.horizon:g} s, {problem.n_sub} substeps, {len(problem.lbg)} "
         f"constraints; compiling ...")
    built = build(problem, compile=compile, callback=cb)
    _say(progress, f"solver ready ({'compiled C' if built.compiled else 'CasADi VM'}, "
         f"{built.build_s:.1f} s)")
    t_ver = time.perf_counter()
    rate0 = problem.rate
    before = resimulate(problem, problem.design)
    rc_before = recheck(problem, problem.design)
    start_checks = _design_checks(problem, problem.design)
    verify_s = time.perf_counter() - t_ver
    notes = list(problem.notes)
    if not rc_before.ok:
        notes.append(f"the start design fails the re-check: {rc_before.failures[0]}")
    # stage 1: IPOPT at the start's disturbance rate
    t1 = time.perf_counter()
    points = _draw_starts(problem, built, c.starts, c.seed)
    starts = [_solve_start(problem, built, cb, k, origin, u0, len(points), progress)
              for k, (origin, u0) in enumerate(points)]
    feas = [s for s in starts if s.feasible]
    best1 = min(feas, key=lambda s: s.objective) if feas else min(starts,
                                                                   key=lambda s: s.violation)
    stage1_s = time.perf_counter() - t1
    # stage 2: the Kalman disturbance rate, screened at the stage-1 optimum
    t2 = time.perf_counter()
    best, rate_best, screened = best1, rate0, []
    if best1.feasible:
        for f in RATE_FACTORS:
            problem.set_rate(f * rate0)
            e = problem.evaluate(best1.u)
            screened.append({"rate": f * rate0, "objective": e["objective"],
                             "violation": e["violation"]})
        # the optimum sits on its constraints, so another rate's filter is ranked by the
        # baseline's penalised cost there; the best one is solved again from that point
        ok = [s for s in screened if math.isfinite(s["objective"])]
        pick = min(ok, key=lambda s: s["objective"] + BASELINE_PENALTY * s["violation"],
                   default=None)
        if pick is not None:
            problem.set_rate(pick["rate"])
            s2 = _solve_start(problem, built, cb, len(starts), f"rate {pick['rate']:.4g} 1/s",
                              best1.u, len(starts) + 1, progress)
            starts.append(s2)
            if s2.feasible and s2.objective < best1.objective:
                best, rate_best = s2, pick["rate"]
    problem.set_rate(rate_best)
    rate_s = time.perf_counter() - t2
    solve_s = stage1_s + rate_s
    # verification: the result, then backtracked towards the start
    t_v = time.perf_counter()
    u0 = np.asarray(problem.start())
    ub = np.asarray(best.u)
    cands = [("the IPOPT result", ub, rate_best)]
    if rate_best != rate0:
        cands.append(("the stage-1 result (start's disturbance rate)", np.asarray(best1.u),
                      rate0))
    cands += [(f"{t:g} of the way from the start", u0 + t * (ub - u0), rate_best)
              for t in BACKTRACK]
    chosen, first_why = None, None
    checks_after, extra_notes = [], []
    for label, u, rate in cands:
        if not best.feasible:
            break
        d = problem.to_design(u, rate=rate, source=_source(problem, label, u, rate))
        ev, rc = resimulate(problem, d), recheck(problem, d)
        why = _verdict(problem, d, ev, rc, rc_before)
        checks, cnotes = [], []
        if not why:
            checks = _design_checks(problem, d)
            w2, cnotes = _check_verdict(checks, start_checks)
            why += w2
        if first_why is None:
            first_why = why
            fallback = (label, u, rate, d, ev, rc, checks)
        if not why:
            chosen = (label, u, rate, d, ev, rc, checks)
            extra_notes = cnotes
            break
        notes.append(f"{label} rejected: {why[0]}")
    failures = []
    if not best.feasible:
        failures.append("no IPOPT start reached a feasible point (constraint violation <= "
                        f"1e-4); violations: {[round(s.violation, 4) for s in starts]}")
        d = problem.to_design(ub, rate=rate_best)
        ev, rc = resimulate(problem, d), recheck(problem, d)
        fallback = ("the least infeasible IPOPT point", ub, rate_best, d, ev, rc,
                    _design_checks(problem, d))
    if chosen is None:
        chosen = fallback
        failures += first_why or []
    label, u, rate, design_after, after, rc_after, checks_after = chosen
    if not checks_after:
        checks_after = _design_checks(problem, design_after)
    notes += extra_notes
    if label != "the IPOPT result" and not failures:
        notes.append(f"the written design is {label}")
    verify_s += time.perf_counter() - t_v
    problem.set_rate(rate)
    e_after = problem.evaluate(u)
    loop_after = problem.loop_values(u)
    smoothing = smoothing_gap(problem, np.asarray(u), e_after["objective"], after)
    problem.set_rate(rate0)
    cost_before = {"nlp": float(built.eval_gains(problem.base_gains, problem.P)[0]),
                   "true": before.objective}
    # stage 1's result on the true loop (what the baseline is compared with)
    stage1_true = resimulate(problem, problem.to_design(best1.u, rate=rate0)).objective
    baseline, baseline_s = None, 0.0
    if c.baseline != "none":
        t_b = time.perf_counter()
        baseline = run_baseline(problem, built, c.baseline, c.baseline_evaluations, c.seed,
                                progress=progress)
        baseline.true = resimulate(problem, problem.to_design(problem.unit(baseline.gains),
                                                              rate=rate0))
        baseline_s = time.perf_counter() - t_b
    problem.set_rate(rate)
    total = time.perf_counter() - t_all
    timing = {"build_s": built.build_s, "solve_s": solve_s, "stage1_s": stage1_s,
              "rate_s": rate_s, "verify_s": verify_s, "baseline_s": baseline_s,
              "total_s": total, "optimiser_s": total - baseline_s, "compiled": built.compiled}
    gains_after = problem.gains(u)
    gains_after["disturbance_rate"] = float(rate)
    gains_before = problem.design_values()
    gains_before["disturbance_rate"] = float(rate0)
    return OptimisationResult(
        model=model.name, config=c, names=problem.names, design_before=problem.design,
        design_after=design_after, gains_before=gains_before, gains_after=gains_after,
        cost_before=cost_before, cost_after={"nlp": e_after["objective"],
                                             "true": after.objective},
        true_before=before, true_after=after, starts=starts, checks=checks_after,
        smoothing=smoothing, timing=timing, baseline=baseline, notes=notes,
        variations=[{"label": v.label, "changes": v.changes} for v in problem.variations],
        recheck_before=rc_before, recheck_after=rc_after, failures=failures,
        scenario={"steps_m": list(problem.steps), "horizon_s": problem.horizon,
                  "nlp_substeps": problem.n_sub, "law": "cascade"},
        stage1={"nlp": best1.objective, "true": stage1_true, "wall_s": stage1_s},
        loop={"extra_delay_samples": list(problem.delays),
              "sensitivity_peak_before": problem.loop_start,
              "sensitivity_peak_after": loop_after, "bounds": problem.loop_bounds,
              "checks_failed_before": [r.name for r in start_checks
                                       if r.required and not r.passed],
              "rates_screened": screened})


def _source(problem: CascadeProblem, label: str, u, rate: float) -> str:
    c = problem.config
    return (f"eha_design.optimise (cascade law): {c.controller} gains and lambda by IPOPT, "
            f"Kalman disturbance rate {rate:.4g} 1/s ({label}) on steps "
            f"{[f'{v * 1e3:g} mm' for v in problem.steps]}, horizon {problem.horizon:g} s, "
            f"weights itae={c.weights.itae:g} overshoot={c.weights.overshoot:g}")
