"""The closed-loop check: the whole sampled loop, linearised and simulated (``eha-design check``).

The algebraic checks of :mod:`eha_design.checks` certify the sliding surface and the observer
in isolation. This module checks the loop that actually runs: one controller sample is the
step function of :mod:`eha_design.sim.graph` (plant, drive loops, feedback filter, observer,
law, limits: the graph the simulation rolls), used only through its named inputs
(``xc``, ``ref``, ``F_L``, ``noise``, the numeric vectors of
:func:`eha_design.simulate.prepare`, and ``du_star``) and outputs (``xc_next``, ``out``), so it
holds for any controller the graph builds.

1. :func:`linearise_loop`: the equilibrium holding ``position_fraction`` of the stroke under the
   model's load (Newton on ``xc_next(xc) = xc``, started from the simulation's initial state;
   a rollout to rest if Newton stalls), and CasADi's exact Jacobians ``A = dxc_next/dxc``,
   ``B = dxc_next/d du_star``, ``C = du_star_applied/dxc``. ``du_star`` is an additive input on
   the held motor-speed reference after the limits, on the plant side (``build_step(...,
   loop_input=True)``): with it ``S_i(z) = 1 + C (zI - A)^-1 B`` is the input sensitivity and
   ``L(z) = -C (zI - (A - B C))^-1 B`` the loop transfer broken at the plant input
   (negative-feedback convention, ``S_i = 1 / (1 + L)``). States that influence no other state
   and hold themselves (memory the structure does not use, e.g. the PID terms of an SMC loop)
   are removed first; they are listed in the result.
2. :func:`loop_margins`: spectral radius of ``A``, the peak ``Ms = max |S_i|`` over
   ``0 < omega <= pi / Ts``, gain margin(s) at the phase crossings of ``L``, phase margin,
   the delay margin: the smallest extra plant-input delay at which the graph's own loop is
   unstable, the held command split on the RK4 substeps (the previous command for the first
   ``j`` of ``n_sub``; :func:`eha_design.controller.margins.exact_delay_margin`, resolved to
   ``1 / n_sub`` samples, a lower bound within that; the continuous ``min_c PM_c / omega_c``,
   exact only for whole samples, promised 1.63 samples to a press unstable from 0.14, is kept
   as ``continuous_delay_margin_s``), and the slowest pole of the controller's own dynamics
   with the loop broken and the plant held (for an observer-based law: the observer's error
   poles; the ESO update is ``zh+ = Phi zh + Gamma [y, u]``, so that block is ``Phi``).
   With a computation delay (``design.computation_delay``) the graph is linearised without
   its plant-side delay and the loop with the delay is built on the substep split
   (:func:`eha_design.controller.margins.delayed_break`): every number is that loop's, the
   delay margin the extra delay beyond the design's.
3. :func:`verification_runs`: nonlinear runs of stroke-relative steps (default 5/15/50 % of the
   stroke from rest at 0) with every limit active, over a horizon from the model's command
   speed and rated bandwidth (:func:`run_horizon`): each must not diverge, stay within the stroke,
   settle (last entry into ±1 %) by the settle time, overshoot at most the limit, and be off
   every limit (current, voltage, speed, rate) over the last third of the run (no limit cycle).
4. :func:`perturbed_runs`: the same steps on the loop perturbed at the plant input as the
   limits promise to tolerate (:data:`ROBUSTNESS_CASES`: gain x0.75 and x1.5, one more sample
   of delay): each must stay finite and within the stroke and settle by the same time. The
   linear margins alone miss what the drive limits do to a perturbed loop (a Nyquist-rate
   limit cycle at the current limit under a gain of 1.5 on aerospace_fcs_20kn, measured).

:func:`closed_loop_checks` turns both into :class:`eha_design.checks.CheckResult` rows, each
naming the quantity, its value and its limit (:class:`LoopLimits`, configurable).

Examples
--------
>>> from eha_design.params import load_model
>>> from eha_design.design import design_for
>>> m = load_model("wang2021")
>>> lin = linearise_loop(m, design_for(m), "dvsmc")
>>> bool(loop_margins(lin).spectral_radius < 1)
True
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from ..controller.margins import (  # noqa: F401  (re-exported: the check's margins)
    LoopMargins,
    _freq_response,
    _time_constant,
    delayed_break,
    margins_from_loop,
)
from ..errors import DesignError, ParameterError
from ..sim import graph

__all__ = [
    "DEFAULT_CONTROLLERS",
    "DelayNotModelled",
    "LIMIT_FLAGS",
    "STEP_FRACTIONS",
    "closed_loop_checks",
    "command_speed",
    "linearise_loop",
    "loop_margins",
    "loop_step",
    "LoopLimits",
    "LoopLinearisation",
    "LoopMargins",
    "margins_from_loop",
    "perturbed_runs",
    "PERTURBED_STROKE_TOLERANCE",
    "PerturbedRun",
    "ROBUSTNESS_CASES",
    "run_horizon",
    "StepRun",
    "verification_runs",
]

#: Controllers the check runs on by default (every closed-loop controller of the design).
DEFAULT_CONTROLLERS = ("pid", "smc", "dvsmc")
#: Default steps of the verification runs, fractions of the stroke.
STEP_FRACTIONS = (0.05, 0.15, 0.5)


class DelayNotModelled(DesignError):
    """The design's computation delay could not be put in the linearised loop (no RK4
    substep of its plant side, :func:`_plant_substep`): its margins would be those of a loop
    without the delay, so none are given."""


@dataclass(frozen=True)
class LoopLimits:
    """The limits a closed loop must meet (every one stated with why).

    Attributes
    ----------
    ms_max : float
        Peak input sensitivity ``max |S_i|`` [-]. 2.0: the usual robustness bound (Astrom &
        Murray, Feedback Systems, 2nd ed., §12.2: Ms in 1.2-2); Ms <= 2 guarantees a gain margin
        >= 2 and a phase margin >= 29 deg.
    delay_margin_samples : float
        Smallest delay margin in outer-loop samples [-]. 1.0: a controller that computes its
        output within the sample adds up to one sample of delay on a real target; the loop
        must tolerate it.
    overshoot_pct : float
        Largest overshoot of a verification step [% of the step]. 25: the overshoot of a
        dominant pair with damping ratio 0.4 (``exp(-pi z / sqrt(1 - z^2))`` = 25.4 %), the
        usual lower bound on acceptable damping of a servo.
    settle_band : float
        Settling band, fraction of the step [-] (±1 %).
    bandwidth_fraction : float
        Slowest acceptable loop, as a fraction of the model's rated bandwidth
        ``ratings.bandwidth_hz`` [-]: a step must settle within ``ln(1/settle_band) /
        (bandwidth_fraction 2 pi f_b)`` after its travel (:func:`run_horizon`). 0.05: a
        twentieth of the rated small-signal bandwidth leaves room for the large steps, which
        run into the rate and current limits; a loop slower than that does not do the
        actuator's job.
    """

    ms_max: float = 2.0
    delay_margin_samples: float = 1.0
    overshoot_pct: float = 25.0
    settle_band: float = 0.01
    bandwidth_fraction: float = 0.05

    def __post_init__(self) -> None:
        for name in ("ms_max", "delay_margin_samples", "overshoot_pct", "settle_band",
                     "bandwidth_fraction"):
            v = getattr(self, name)
            if isinstance(v, bool) or not (isinstance(v, int | float) and math.isfinite(v)
                                           and v > 0):
                raise ParameterError(f"LoopLimits.{name} must be a finite number > 0; "
                                     f"received {v!r}")
        if self.ms_max <= 1:
            raise ParameterError(f"LoopLimits.ms_max must be > 1 (|S_i| -> 1 at high "
                                 f"frequency); received {self.ms_max!r}")


@dataclass
class LoopLinearisation:
    """The sampled loop linearised at its equilibrium: ``x+ = A x + B du``, ``u* = C x``.

    ``A``, ``B``, ``C`` are reduced to ``kept`` (indices into the graph's state ``xc``);
    ``removed`` lists the unused memory states taken out (index, label, their eigenvalue).
    """

    controller: str
    sample_time: float
    position: float
    xc: np.ndarray
    residual: float
    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    kept: list[int]
    removed: list[tuple[int, str, float]]
    labels: list[str]
    #: ``(R, S, plant, n_sub)``: one RK4 substep of the plant-side states ``plant`` (reduced
    #: indices) with the held command ``u`` fixed, ``c+ = R c + S u``, at the equilibrium (the
    #: graph integrates a sample as ``n_sub`` of them); None where the graph has discrete drive
    #: loops or the substep does not reproduce the sample (:func:`_plant_substep`).
    plant_substep: tuple | None = None
    #: The design's computation delay [samples] (``delay_substeps / n_sub`` of the graph). ``A``,
    #: ``B``, ``C`` are the loop *without* it (the graph built with ``delay_substeps = 0``: the
    #: controller is the same, only the plant-side delay is removed); :func:`loop_margins`
    #: judges the loop with it (:func:`eha_design.controller.margins.delayed_break` on the
    #: substep split).
    base_delay_samples: float = 0.0

    def delayed(self) -> tuple:
        """``(Ad, Bd, Cd, split, plant)``: the loop with the computation delay in it, broken at
        the command before the delay (:func:`eha_design.controller.margins.delayed_break`), the
        substep split (:func:`substep_split`) and the plant-side indices; ``(A, B, C)`` itself
        (and ``split`` None without a substep) when there is no delay.

        Raises
        ------
        DelayNotModelled
            With a delay and no substep to split it on.
        """
        A, B, C = self.A, self.B.ravel(), self.C.ravel()
        if self.plant_substep is None:
            if self.base_delay_samples:
                raise DelayNotModelled(f"closed-loop check ({self.controller}): the design's "
                                       f"computation delay of {self.base_delay_samples:.4g} "
                                       "samples could not be modelled in the linear loop (no "
                                       "RK4 substep of its plant side: discrete drive loops, "
                                       "or a substep that does not reproduce the sample)")
            return A, B, C, None, None
        R, S, plant, n_sub = self.plant_substep
        split = substep_split(R, S, n_sub)
        if not self.base_delay_samples:
            return A, B, C, split, plant
        return (*delayed_break(A, B, C, self.base_delay_samples, split, plant), split, plant)


# --------------------------------------------------------------------------- linearisation


def _inputs(step: ca.Function, prep, xc, du, position: float) -> dict:
    """The step's named inputs: ``xc`` and ``du_star`` symbolic, the rest from ``prep``."""
    ins = {}
    for name in step.name_in():
        if name == "xc":
            ins[name] = xc
        elif name == "du_star":
            ins[name] = du
        elif name == "du_early":  # the delayed substeps' command: not perturbed
            ins[name] = 0.0
        elif name == "ref":
            r = np.zeros(step.size1_in(name))
            r[0] = position  # holding: position reference, its derivatives 0
            ins[name] = r
        elif name == "F_L":
            ins[name] = float(prep.F_L[0])
        elif name == "noise":
            ins[name] = np.zeros(step.sparsity_in(name).shape)
        elif hasattr(prep, name):
            ins[name] = getattr(prep, name)
        else:
            raise DesignError(f"closed-loop check: the step function has an input {name!r} "
                              f"that simulate.prepare does not provide")
    return ins


def loop_step(model, design, controller: str, position: float, *, plant_delay: bool = True,
              **options):
    """``(step, prep)``: the step function with the ``du_star`` input (and ``du_early`` with a
    computation delay) and its numeric inputs, holding ``position`` [m] (options as
    :func:`eha_design.simulate.simulate`). ``plant_delay=False``: the graph without the
    plant-side computation delay (``delay_substeps = 0``; the controller's gains and data are
    the design's, which know the delay), the loop :func:`linearise_loop` linearises."""
    from ..sim.run import prepare

    prep = prepare(model, controller, position, duration=design.sample_time, design=design,
                   x0=position, **options)
    structure = dict(prep.structure)
    if not plant_delay:
        structure.pop("delay_substeps", None)
    step = graph.build_step(controller, sample_time=prep.sample_time, loop_input=True,
                            **structure)
    return step, prep


def linearise_loop(model, design, controller: str, *, position_fraction: float = 0.5,
                   **options) -> LoopLinearisation:
    """The sampled closed loop of ``controller`` linearised where it holds
    ``position_fraction`` of the stroke under the model's load (see the module docstring).

    With a computation delay (``design.computation_delay`` > 0) ``A``, ``B``, ``C`` are those
    of the graph without its plant-side delay and ``base_delay_samples`` the delay;
    :meth:`LoopLinearisation.delayed` is the loop with it.

    Raises
    ------
    DesignError
        If no equilibrium is found (a residual of ``xc_next = xc`` above 1e-9 of the terms
        that compute it).
    DelayNotModelled
        If the design has a computation delay and the loop's plant side has no RK4 substep to
        split it on (:func:`_plant_substep`: discrete drive loops, or a substep that does not
        reproduce the sample).
    """
    graph.check_controller(controller)
    if controller == "open-loop":
        raise DesignError("closed-loop check: controller 'open-loop' has no loop")
    if not (isinstance(position_fraction, int | float) and 0 < position_fraction < 1):
        raise ParameterError(f"position_fraction must lie in (0, 1); received "
                             f"{position_fraction!r}")
    position = float(position_fraction) * model.cylinder.stroke
    step, prep = loop_step(model, design, controller, position, plant_delay=False, **options)
    n = step.size1_in("xc")
    xs, du = ca.SX.sym("xc", n), ca.SX.sym("du")
    res = step(**_inputs(step, prep, xs, du, position))
    nxt = res["xc_next"]
    u_applied = res["out"][graph.OUT["u_star"]] + du  # what the plant is fed
    f = ca.Function("loop_lin", [xs, du], [nxt, ca.jacobian(nxt, xs), ca.jacobian(nxt, du),
                                           ca.jacobian(u_applied, xs)])
    x, resid = _equilibrium(f, np.asarray(prep.xc0, dtype=float))
    if not resid <= 1e-9:
        # Newton stalled (e.g. far from the basin): roll the loop to rest and try again.
        roll = f.map(1)
        for _ in range(int(round(5.0 / design.sample_time))):
            x = np.asarray(roll(x, 0.0)[0], dtype=float).ravel()
            if not np.isfinite(x).all():
                break
        if np.isfinite(x).all():
            x, resid = _equilibrium(f, x)
    if not resid <= 1e-9:
        raise DesignError(f"closed-loop check ({controller}): no equilibrium holding "
                          f"{position:g} m (relative residual of xc_next = xc: {resid:.3g})")
    _, A, B, C = (np.asarray(v, dtype=float) for v in f(x, 0.0))
    labels = list(graph.STATE_LABELS) if len(graph.STATE_LABELS) == n else \
        [f"xc[{k}]" for k in range(n)]
    kept, removed = _unused_states(A, B.ravel(), C.ravel(), labels)
    ix = np.array(kept)
    Ar, Br, Cr = A[np.ix_(ix, ix)], B[ix, :], C[:, ix]
    sub = _plant_substep(prep, x, position, ix, Ar, Br, Cr,
                         _applied_command(step, prep, x, position), options)
    base = prep.structure.get("delay_substeps", 0) / prep.structure["n_sub"]
    lin = LoopLinearisation(controller, prep.sample_time, position, x, resid, Ar, Br, Cr,
                            kept, removed, labels, sub, base)
    lin.delayed()  # DelayNotModelled here, not later at the margins
    return lin


def _applied_command(step, prep, x, position) -> float:
    """The command the plant is fed at ``x`` (``u_star`` out of the step, ``du_star = 0``)."""
    out = step(**_inputs(step, prep, x, 0.0, position))["out"]
    return float(np.asarray(out[graph.OUT["u_star"]]).ravel()[0])


def _plant_substep(prep, x, position, ix, A, B, C, u_eq, options):
    """One RK4 substep of the plant side of the loop, for the exact fractional-delay margin.

    The graph's step with one substep of ``Ts / n_sub`` (``build_step(n_sub=1)``), linearised
    at the same state with ``du_star`` chosen so that the plant is fed the equilibrium's
    command ``u_eq``: its Jacobians with the command fixed are the substep ``c+ = R c + S u``
    of the plant-side states (those ``B`` reaches and all they read, the complement of
    :func:`_controller_block`). Returned only if ``R^n_sub`` and ``sum R^i S`` reproduce the
    sample's own plant block to 1e-8 relative (``Phi`` in the 2-norm of its balanced
    coordinates) (None otherwise: the check falls back to the
    continuous delay margin, and says so)."""
    st = dict(prep.structure)
    st.pop("delay_substeps", None)  # the plant side of the undelayed loop
    n_sub = int(st.get("n_sub", 10))
    # run options (a law, a controller model, friction...) are in prep and its structure,
    # which the substep is built from; whether the substep reproduces the sample is checked
    # below, so they need no exclusion (they had one: an optimised design's check, run with
    # its law, fell back to the continuous delay margin)
    if st.get("speed_updates") or st.get("current_updates"):
        return None
    st["n_sub"] = 1
    try:
        sub = graph.build_step(prep.controller, sample_time=prep.sample_time / n_sub,
                               loop_input=True, **st)
    except (DesignError, AttributeError):
        return None
    n = sub.size1_in("xc")
    xs, du = ca.SX.sym("xc", n), ca.SX.sym("du")
    r = sub(**_inputs(sub, prep, xs, du, position))
    u_sub = r["out"][graph.OUT["u_star"]]
    fun = ca.Function("substep_lin", [xs, du], [ca.jacobian(r["xc_next"], xs),
                                               ca.jacobian(r["xc_next"], du),
                                               ca.jacobian(u_sub, xs), u_sub])
    with np.errstate(all="ignore"):
        u_h = float(np.asarray(fun(x, 0.0)[3]).ravel()[0])
        Jx, Ju, Jc, _ = (np.asarray(v, dtype=float) for v in fun(x, u_eq - u_h))
    if not (np.isfinite(Jx).all() and np.isfinite(Ju).all() and np.isfinite(Jc).all()):
        return None
    Jx = Jx - Ju @ Jc  # the substep's own controller taken out: the command held fixed
    blk = set(_controller_block_of(A, B.ravel(), C.ravel()))
    plant = np.array([k for k in range(A.shape[0]) if k not in blk], dtype=int)
    if not plant.size:  # the plant input reaches no state (a degenerate loop)
        return None
    full = ix[plant]
    R = Jx[np.ix_(full, full)]
    S = Ju[full, 0]
    # the sample's own plant block with the command fixed
    A_ol = A - np.outer(B.ravel(), C.ravel())
    Phi, Gam = A_ol[np.ix_(plant, plant)], B.ravel()[plant]
    Rn = np.linalg.matrix_power(R, n_sub)
    Sn = sum(np.linalg.matrix_power(R, i) @ S for i in range(n_sub))
    # normwise in the balanced coordinates of Phi (its states span 1e-2..1e7; entries that
    # are rounding of 0 or of a feedback term taken out differ between the two)
    from scipy.linalg import matrix_balance

    _, (sc, _) = matrix_balance(Phi, permute=False, separate=True)
    Pb, Rb = Phi / sc[:, None] * sc[None, :], Rn / sc[:, None] * sc[None, :]
    if not (np.linalg.norm(Rb - Pb, 2) <= 1e-8 * np.linalg.norm(Pb, 2)
            and np.max(np.abs(Sn - Gam)) <= 1e-8 * np.max(np.abs(Gam))):
        return None
    return R, S, plant, n_sub


def substep_split(R, S, n_sub: int):
    """``f -> (Gamma_cur, Gamma_prev)`` (as :func:`eha_design.controller.margins.split_zoh`)
    of the graph's RK4 plant: the first ``j = f n_sub`` substeps integrate the previous
    command, the rest the current one; ``f`` a multiple of ``1 / n_sub``."""
    def split(f: float):
        j = int(round(f * n_sub))
        if abs(j - f * n_sub) > 1e-6:
            raise DesignError(f"a delay of {f} samples is not a whole number of the graph's "
                              f"{n_sub} substeps")
        def gam(k):
            return sum((np.linalg.matrix_power(R, i) @ S for i in range(k)),
                       np.zeros_like(S))
        return gam(n_sub - j), np.linalg.matrix_power(R, n_sub - j) @ gam(j)
    return split


def _equilibrium(f: ca.Function, x: np.ndarray, iters: int = 40) -> tuple[np.ndarray, float]:
    """Newton (least squares: unused states make ``J - I`` singular) on ``xc_next(x) = x``.

    Returns the point and its residual, each entry relative to the size of the terms that
    compute it (``|x_j| + sum_k |J_jk x_k|``): rounding alone leaves about 1e-16 of that.
    """
    best, best_r = x, math.inf
    for _ in range(iters):
        xn, J = (np.asarray(v, dtype=float) for v in f(x, 0.0)[:2])
        r = xn.ravel() - x
        size = np.abs(x) + np.abs(J) @ np.abs(x) + 1e-300
        rel = float(np.max(np.abs(r) / size))
        if not math.isfinite(rel):
            break
        if rel < best_r:
            best, best_r = x, rel
        if rel < 1e-14:
            break
        D = np.abs(x) + 1e-9 * (np.max(np.abs(x)) + 1)  # column scaling: states span 1e-2..1e7
        dx = np.linalg.lstsq((J - np.eye(x.size)) * D, -r, rcond=None)[0] * D
        x = x + dx
    return best, best_r


def _unused_states(A, B, C, labels) -> tuple[list[int], list[tuple[int, str, float]]]:
    """Indices kept, and the states removed: those no other kept state, nor the plant input,
    depends on (column of A zero off the diagonal, C zero) with |A_jj| <= 1. Such a state is
    an eigenvector of A by itself: a mode the loop never sees."""
    kept = list(range(A.shape[0]))
    removed = []
    changed = True
    while changed:
        changed = False
        for j in list(kept):
            others = [i for i in kept if i != j]
            if (np.all(A[others, j] == 0) and C[j] == 0 and abs(A[j, j]) <= 1):
                kept.remove(j)
                removed.append((j, labels[j], float(A[j, j])))
                changed = True
    return kept, removed


# --------------------------------------------------------------------------- margins


def loop_margins(lin: LoopLinearisation, n_freq: int = 4000) -> LoopMargins:
    """Eigenvalues, Ms and the margins of ``lin`` (see the module docstring).

    The frequency grid is logarithmic over ``[1e-4, 1] * pi / Ts`` (``n_freq`` points), reaching
    below the slowest closed-loop pole when that is slower, with every pole's frequency added
    (:func:`eha_design.controller.margins.margins_from_loop`); each crossing (``|L| = 1``,
    ``Im L = 0``) and the highest local maxima of ``|S_i|`` are refined by bisection /
    golden-section search on the exact response to 1e-10 relative in frequency.

    With a computation delay (``lin.base_delay_samples`` > 0) every number is that of the loop
    with the delay in it (:meth:`LoopLinearisation.delayed`: spectral radius, Ms, gain and
    phase margins, the radius with one more sample), and the delay margin is the extra delay
    beyond it; the controller-internal pole is the undelayed loop's (the same block: the
    delay is on the plant side).
    """
    Ts = lin.sample_time
    # the delay margin of the graph's own loop with a fractional extra delay, resolved to
    # its substeps (controller.margins.exact_delay_margin), not the continuous number
    A, B, C, split, plant = lin.delayed()
    base = lin.base_delay_samples
    return margins_from_loop(A, B, C, Ts, n_freq=n_freq, controller_block=_controller_block(lin),
                             delay_split=split, plant_index=plant,
                             delay_step=None if split is None else 1.0 / lin.plant_substep[3],
                             delay_base=base,
                             undelayed=(lin.A, lin.B.ravel(), lin.C.ravel()) if base else None)


def _controller_block(lin: LoopLinearisation) -> list[int]:
    """Reduced indices of the controller's own states: with the loop broken, the states the
    plant input does not reach in one sample and that the plant side never reads."""
    return _controller_block_of(lin.A, lin.B.ravel(), lin.C.ravel())


def _controller_block_of(A, B, C) -> list[int]:
    """:func:`_controller_block` of the matrices."""
    BC = np.outer(B, C)
    A_ol = A - BC
    # an entry that only cancelled the feedback path (rounding) is no dependency
    A_ol[np.abs(A_ol) <= 1e-9 * np.abs(BC)] = 0.0
    n = A_ol.shape[0]
    plant = set(np.flatnonzero(B != 0).tolist())
    # Everything the plant-side states depend on is plant side (closure).
    grow = True
    while grow:
        grow = False
        for i in list(plant):
            for j in np.flatnonzero(A_ol[i] != 0).tolist():
                if j not in plant:
                    plant.add(j)
                    grow = True
    return [k for k in range(n) if k not in plant]


# --------------------------------------------------------------------------- nonlinear runs


def command_speed(model) -> float:
    """Piston speed at the speed limit with no leakage [m/s]: ``Dp (U_bus / Ke) / A``."""
    m = model.motor
    return model.pump.displacement * (m.bus_voltage / m.back_emf_constant) / model.cylinder.area


def run_horizon(model, fraction: float, limits: LoopLimits | None = None
                ) -> tuple[float, float]:
    """``(settle_by, duration)`` [s] of a verification step of ``fraction`` of the stroke.

    ``settle_by = travel + ln(1/band) / (bandwidth_fraction 2 pi f_b)``: the travel at the
    command speed (:func:`command_speed`), then the time a first-order loop at
    ``bandwidth_fraction`` of the rated bandwidth ``f_b`` takes to come within the band
    (:class:`LoopLimits`); ``duration = 1.5 settle_by``, so the last third of the run shows
    whether it stays settled and off the limits. From the model only: the design under test
    cannot stretch its own deadline.
    """
    lim = limits or LoopLimits()
    travel = fraction * model.cylinder.stroke / command_speed(model)
    wb = lim.bandwidth_fraction * 2 * math.pi * model.ratings.bandwidth_hz
    settle = travel + math.log(1.0 / lim.settle_band) / wb
    return settle, 1.5 * settle


@dataclass
class StepRun:
    """One verification step and what it showed."""

    fraction: float
    target_m: float
    duration_s: float
    settle_by_s: float
    settling_time_s: float
    overshoot_pct: float
    diverged: bool
    end_stops: list = field(default_factory=list)
    #: fraction of the last third of the run at each limit (current, voltage, speed, rate)
    limits_at_end: dict = field(default_factory=dict)
    warnings: list = field(default_factory=list)
    #: the SimResult of the run (not serialised)
    result: object = field(default=None, repr=False)

    def to_dict(self) -> dict:
        def num(v):
            return float(v) if math.isfinite(float(v)) else str(float(v))

        return {"fraction_of_stroke": self.fraction, "target_m": self.target_m,
                "duration_s": self.duration_s, "settle_by_s": self.settle_by_s,
                "settling_time_s": num(self.settling_time_s),
                "overshoot_pct": num(self.overshoot_pct), "diverged": self.diverged,
                "end_stops": self.end_stops, "limits_at_end": self.limits_at_end,
                "warnings": self.warnings}


LIMIT_FLAGS = ("current_limited", "voltage_saturated", "speed_limited", "rate_limited")


def verification_runs(model, design, controller: str, *, fractions=STEP_FRACTIONS,
                      limits: LoopLimits | None = None, **options) -> list[StepRun]:
    """Nonlinear steps of ``fractions`` of the stroke from rest at 0 (limits active), over
    :func:`run_horizon`; options as :func:`eha_design.simulate.simulate`."""
    band = (limits or LoopLimits()).settle_band
    from ..sim.metrics import overshoot, settling_time_last_entry
    from ..sim.run import recording_end_stops, simulate

    runs = []
    for fr in fractions:
        if not (isinstance(fr, int | float) and 0 < fr <= 1):
            raise ParameterError(f"step fractions must lie in (0, 1]; received {fr!r}")
        target = float(fr) * model.cylinder.stroke
        settle_by, T = run_horizon(model, fr, limits)
        with recording_end_stops() as notes:
            res = simulate(model, controller, target, duration=T, design=design,
                           on_divergence="return", **options)
        diverged = bool(res.meta.get("diverged"))
        x = res.x
        ts, os_pct = math.inf, math.nan
        if len(x) > 1:  # a run that diverged at once has nothing to measure
            ts = settling_time_last_entry(res.time, x, target, band=band,
                                          step=target - float(x[0]))
            os_pct = overshoot(res.time, x, float(x[0]), target)[1]
        if diverged:
            ts = math.inf
        tail = res.time >= res.time[-1] - T / 3
        lim = {k: float(np.mean(res.flags[k][tail])) for k in LIMIT_FLAGS}
        runs.append(StepRun(float(fr), target, float(res.time[-1]), settle_by, float(ts),
                            float(os_pct), diverged,
                            [e for e in res.events if e["kind"] == "end_stop"], lim,
                            notes, res))
    return runs


#: What the loop limits promise to tolerate at the plant input, run as perturbed plants:
#: ``(label, gain, extra samples of delay)``. ``Ms <= 2`` guarantees stability for any gain in
#: (2/3, 2) at the plant input and the delay margin one sample of extra delay, for the linear
#: loop; the limits (current, voltage, speed) are not linear, so the check runs them.
ROBUSTNESS_CASES = (("plant-input gain x0.75", 0.75, 0), ("plant-input gain x1.5", 1.5, 0),
                    ("one more sample of delay", 1.0, 1))


@dataclass
class PerturbedRun:
    """One verification step on a perturbed loop (:data:`ROBUSTNESS_CASES`)."""

    case: str
    fraction: float
    target_m: float
    duration_s: float
    settle_by_s: float
    settling_time_s: float
    finite: bool
    within_stroke: bool
    #: oscillation over the last 10 % of the run [m]: peak to peak less the net change (a
    #: limit cycle inside the band; a monotone creep gives 0)
    tail_ptp_m: float = math.nan
    #: the settling band [fraction of the step]
    band: float = 0.01
    #: the piston position at t_0 .. t_K [m] (not serialised)
    positions: np.ndarray | None = field(default=None, repr=False)

    @property
    def still(self) -> bool:
        """Whether the oscillation over the last 10 % of the run is below a tenth of the band."""
        return bool(self.tail_ptp_m <= 0.1 * self.band * abs(self.target_m))

    def to_dict(self) -> dict:
        ts = self.settling_time_s
        return {"case": self.case, "fraction_of_stroke": self.fraction,
                "target_m": self.target_m, "duration_s": self.duration_s,
                "settle_by_s": self.settle_by_s,
                "settling_time_s": ts if math.isfinite(ts) else str(ts),
                "finite": self.finite, "within_stroke": self.within_stroke,
                "tail_ptp_m": self.tail_ptp_m if math.isfinite(self.tail_ptp_m) else
                str(self.tail_ptp_m), "still": self.still}


#: How far [fraction of the stroke] a perturbed run may pass an end of the stroke: the runs
#: start at rest at the retracted end, where a loop whose hold command is off by the gain
#: error sinks by micrometres into the end cap before the disturbance estimate catches up
#: (8 um on wang2021 under a gain of 0.75, measured); a real end stop holds it there.
PERTURBED_STROKE_TOLERANCE = 1e-3


def perturbed_runs(model, design, controller: str, *, fractions=STEP_FRACTIONS,
                   limits: LoopLimits | None = None, cases=ROBUSTNESS_CASES,
                   stroke_tolerance: float | None = None) -> list[PerturbedRun]:
    """The verification steps of :func:`verification_runs` with the loop perturbed at the plant
    input (``du_star``): the held motor-speed reference multiplied by ``gain`` and ``delay``
    whole samples of delay (the plant receives the command of ``delay`` samples before),
    limits active, from rest at 0. With a computation delay (the graph's ``du_early``) the
    delayed substeps receive the command one sample before the rest's (one more sample: the
    command before the previous one, then the previous one), with the same gain.

    Each run lasts twice :func:`run_horizon`'s nominal settle time; it passes if it stays
    finite, within the stroke (``stroke_tolerance`` [m], default
    :data:`PERTURBED_STROKE_TOLERANCE` of the stroke) and settles (last entry
    ±``settle_band``) within the run: the robustness the margins promise is stability, not
    the nominal performance (a perturbed loop may settle later than the nominal deadline).
    """
    from ..sim.metrics import settling_time_last_entry
    from ..sim.run import prepare

    lim = limits or LoopLimits()
    stroke = model.cylinder.stroke
    if stroke_tolerance is None:
        stroke_tolerance = PERTURBED_STROKE_TOLERANCE * stroke
    out = []
    for fr in fractions:
        target = float(fr) * stroke
        settle_by = run_horizon(model, fr, lim)[0]
        T = 2.0 * settle_by
        step, _ = loop_step(model, design, controller, target)
        prep = prepare(model, controller, target, duration=T, design=design)
        K = prep.ref.shape[0] - 1
        t = np.arange(K + 1) * prep.sample_time
        xs = ca.SX.sym("xc", step.size1_in("xc"))
        ins = {"xc": xs, "ref": ca.SX.sym("ref", 4), "F_L": ca.SX.sym("F_L"), "noise": 0,
               "p": prep.p, "gains": prep.gains, "cm": prep.cm, "aux": prep.aux}
        extra = [n for n in step.name_in() if n not in ins and n not in ("du_star", "du_early")]
        if extra:
            raise DesignError(f"closed-loop check: the step function has inputs {extra} that "
                              f"the robustness runs do not provide")
        late = "du_early" in step.name_in()  # a computation delay in the graph
        zero = {"du_early": 0} if late else {}
        u_c = step(**ins, du_star=0, **zero)["out"][graph.OUT["u_star"]]
        for label, _, delay in cases:
            if isinstance(delay, bool) or not isinstance(delay, int | np.integer) or delay < 0:
                raise ParameterError(f"perturbed_runs: a case's delay is a whole number of "
                                     f"samples >= 0; received {delay!r} in {label!r}")
        # the memories of past commands u_{k-1} .. u_{k-M}, appended to the state
        M = max(1, max((int(c[2]) for c in cases), default=0) + late)
        up = [ca.SX.sym("u_prev" if j == 1 else f"u_prev{j}") for j in range(1, M + 1)]
        x0 = np.r_[prep.xc0, [prep.xc0[graph.IDX["previous_u_star"]]] * M]
        mem, mem_next = ca.vertcat(*up), ca.vertcat(u_c, *up[:-1])

        def sent(j, gain, u_c=u_c, up=up):  # what the plant receives: gain x u_{k-j}
            u = u_c if j == 0 else up[j - 1]
            return u if gain == 1 else gain * u

        for label, gain, delay in cases:
            du = {"du_star": sent(int(delay), gain) - u_c}
            if late:
                # the delayed substeps hold u_{k-1} (xc's previous_u_star): feed them the
                # command one sample before the rest's, with the same gain
                held = xs[graph.IDX["previous_u_star"]]
                du["du_early"] = sent(int(delay) + 1, gain) - held
            nxt = step(**ins, **du)["xc_next"]
            f = ca.Function("perturbed", [ca.vertcat(xs, mem), ins["ref"], ins["F_L"]],
                            [ca.vertcat(nxt, mem_next)])
            X = np.asarray(f.mapaccum(K)(x0, prep.ref[:K].T, prep.F_L[None, :K]))
            x = np.r_[prep.xc0[0], X[0]]
            finite = bool(np.isfinite(X).all())
            inside = finite and bool(x.min() >= -stroke_tolerance
                                     and x.max() <= stroke + stroke_tolerance)
            ts = (settling_time_last_entry(t, x, target, band=lim.settle_band,
                                           step=target - float(x[0])) if finite else math.inf)
            end = x[int(0.9 * x.size):]
            tail = float(np.ptp(end) - abs(end[-1] - end[0])) if finite else math.inf
            out.append(PerturbedRun(label, float(fr), target, float(t[-1]), settle_by,
                                    float(ts), finite, inside, tail, band=lim.settle_band,
                                    positions=x))
    return out


# --------------------------------------------------------------------------- verdicts


def closed_loop_checks(model, design, controllers=DEFAULT_CONTROLLERS, *,
                       limits: LoopLimits | None = None, fractions=STEP_FRACTIONS,
                       position_fraction: float = 0.5, runs: bool = True,
                       keep_runs: dict | None = None, **options):
    """One :class:`~eha_design.checks.CheckResult` per closed-loop condition and controller.

    Required: spectral radius < 1, ``Ms <= limits.ms_max``, delay margin >= ``limits.
    delay_margin_samples`` samples, and for each verification step: no divergence, within the
    stroke, settled by its settle time, overshoot <= ``limits.overshoot_pct``, off the limits
    over the last third. Advisory (reported): gain and phase margins, the spectral radius with
    one more sample of delay, the slowest controller-internal pole. Returns ``(results,
    data)`` with every number in ``data``;
    ``keep_runs`` (a dict), if given, receives the verification SimResults per controller.
    """
    from .checks import CheckResult

    limits = limits or LoopLimits()
    out: list = []
    data: dict = {}
    for c in controllers:
        graph.check_controller(c)
        tag = f"closed loop ({c})"
        d: dict = {}
        data[c] = d
        try:
            lin = linearise_loop(model, design, c, position_fraction=position_fraction,
                                 **options)
        except DelayNotModelled as exc:
            out.append(CheckResult(f"{tag}: computation delay modelled in the linear loop",
                                   math.nan, False, str(exc)))
            d["error"] = str(exc)
            lin = None
        except DesignError as exc:
            out.append(CheckResult(f"{tag}: equilibrium found", math.nan, False, str(exc)))
            d["error"] = str(exc)
            lin = None
        mg = None
        if lin is not None:
            mg = loop_margins(lin)
            d["linear"] = mg.to_dict()
            d["linear"]["position_m"] = lin.position
            d["linear"]["removed_states"] = [r[1] for r in lin.removed]
            Ts = lin.sample_time
            base = lin.base_delay_samples
            d["linear"]["computation_delay_samples"] = base
            where = f"holding {lin.position:.4g} m under {model.load.force:g} N"
            # with a computation delay every linear number is the delayed loop's
            delayed = (f" with the design's computation delay of {base:.4g} samples"
                       if base else "")
            out.append(CheckResult(f"{tag}: spectral radius < 1", mg.spectral_radius,
                                   mg.stable, f"max |eig| of the sampled loop{delayed} "
                                   f"({mg.eigenvalues.size} states) {where}; limit 1"))
            out.append(CheckResult(f"{tag}: input sensitivity peak Ms <= {limits.ms_max:g}",
                                   mg.ms, mg.stable and mg.ms <= limits.ms_max,
                                   f"Ms = {mg.ms:.4g} at {mg.ms_frequency:.4g} rad/s, loop "
                                   f"broken at the plant input{delayed}; limit "
                                   f"{limits.ms_max:g}"))
            dm_lim = limits.delay_margin_samples * Ts
            out.append(CheckResult(
                f"{tag}: delay margin >= {limits.delay_margin_samples:g} sample(s)",
                mg.delay_margin_s, mg.stable and mg.delay_margin_s >= dm_lim,
                f"delay margin {mg.delay_margin_s:.4g} s = {mg.delay_margin_samples:.4g} "
                + (f"samples (the exact loop with the delay split on the RK4 substeps; "
                   f"continuous number {mg.continuous_delay_margin_s / Ts:.4g})"
                   if lin.plant_substep is not None else
                   "samples (the continuous number PM / omega_c: this graph's substeps do not "
                   "reproduce its sample, no exact split)")
                + (f" beyond the design's computation delay of {base:.4g} samples"
                   if base else "")
                + f"; limit {dm_lim:.4g} s"))
            # the delay margin is the exact loop's with the delay split on the substeps (the
            # continuous number at a gain crossover promised samples the loop did not
            # tolerate); a whole sample more is also tested directly.
            # Advisory: the required verdict on that sample is the nonlinear run below (on an
            # optimised paper-law design of compact_eha this radius is 1.07 while the run
            # with the extra sample settles; on the elastic-load EHA both fail)
            out.append(CheckResult(
                f"{tag}: spectral radius < 1 with one more sample of delay",
                mg.delayed_spectral_radius, mg.delayed_spectral_radius < 1,
                "max |eig| of the same linear loop with the plant receiving the previous "
                "sample's command (the perturbed run with that sample is the required test)",
                required=False))
            out.append(CheckResult(f"{tag}: gain margin", mg.gain_margin, mg.gain_margin > 1,
                                   f"at {mg.gain_margin_frequency:.4g} rad/s; phase margin "
                                   f"{mg.phase_margin_deg:.4g} deg at "
                                   f"{mg.phase_margin_frequency:.4g} rad/s", required=False))
            if math.isfinite(mg.slowest_controller_pole):
                detail = (f"time constant {_time_constant(mg.slowest_controller_pole, Ts):.4g}"
                          " s (the loop broken, plant held)")
            else:  # a PID: its integrator's pole at 1 is closed by the loop, nothing else
                detail = "none besides integral action (a pole at 1, closed by the loop)"
            out.append(CheckResult(f"{tag}: slowest controller-internal pole |z| "
                                   "(observer error pole for an observer-based law)",
                                   mg.slowest_controller_pole,
                                   not mg.slowest_controller_pole >= 1, detail,
                                   required=False))
        if not runs:
            continue
        steps = verification_runs(model, design, c, fractions=fractions, limits=limits,
                                  **options)
        if not options:  # the perturbed runs use the design's own structure only
            robust = perturbed_runs(model, design, c, fractions=fractions, limits=limits)
            d["robustness_runs"] = [r.to_dict() for r in robust]
            for r in robust:
                ok = (r.finite and r.within_stroke and r.settling_time_s <= r.duration_s
                      and r.still)
                out.append(CheckResult(
                    f"{tag}: {r.fraction * 100:g} % step with {r.case} settles within the "
                    f"stroke in its {r.duration_s:.3g} s run", r.settling_time_s, ok,
                    ("the state diverged" if not r.finite else
                     "left the stroke" if not r.within_stroke else
                     f"a limit cycle: {r.tail_ptp_m * 1e3:.3g} mm of oscillation over the last "
                     f"10 % of the run; limit {0.1 * r.band * abs(r.target_m) * 1e3:.3g} mm"
                     if r.settling_time_s <= r.duration_s and not r.still else
                     f"settling time {r.settling_time_s:.4g} s; limit {r.duration_s:.4g} s")
                    + " (what Ms and the delay margin promise to tolerate)"))
        d["runs"] = [s.to_dict() for s in steps]
        if keep_runs is not None:
            keep_runs[c] = [s.result for s in steps]
        for s in steps:
            st = f"{tag}: {s.fraction * 100:g} % step ({s.target_m * 1e3:.4g} mm)"
            out.append(CheckResult(f"{st} does not diverge", float(s.diverged), not s.diverged,
                                   f"{s.duration_s:.4g} s run" if not s.diverged else
                                   "the state diverged"))
            out.append(CheckResult(f"{st} stays within the stroke", float(len(s.end_stops)),
                                   not s.end_stops,
                                   f"end stops: {s.end_stops}" if s.end_stops else
                                   f"stroke [0, {model.cylinder.stroke:g}] m"))
            out.append(CheckResult(f"{st} settles (last entry ±{limits.settle_band * 100:g} %) "
                                   f"by {s.settle_by_s:.3g} s", s.settling_time_s,
                                   s.settling_time_s <= s.settle_by_s,
                                   f"settling time {s.settling_time_s:.4g} s; limit "
                                   f"{s.settle_by_s:.4g} s (travel + settling at "
                                   f"{limits.bandwidth_fraction:g} of the rated bandwidth)"))
            out.append(CheckResult(f"{st} overshoot <= {limits.overshoot_pct:g} %",
                                   s.overshoot_pct, s.overshoot_pct <= limits.overshoot_pct,
                                   f"overshoot {s.overshoot_pct:.4g} %; limit "
                                   f"{limits.overshoot_pct:g} %"))
            worst = max(s.limits_at_end, key=s.limits_at_end.get)
            frac = s.limits_at_end[worst]
            out.append(CheckResult(f"{st} off the limits over the last third", frac, frac == 0,
                                   "fraction of samples at a limit: " + ", ".join(
                                       f"{k} {v:.3g}" for k, v in s.limits_at_end.items())
                                   + "; limit 0 (a limit cycle otherwise)"))
    return out, data
