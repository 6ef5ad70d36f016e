"""Margins of a sampled linear loop broken at one input: Ms, gain, phase and delay margins.

Pure NumPy (and SciPy's ``expm``) on the matrices of a closed discrete loop, below both the
default design (:mod:`eha_design.tuning.defaults`, which chooses the cascade law's gains by
them) and the closed-loop check (:mod:`eha_design.verify.closed_loop`, which judges a design by
them), so that the two read the same numbers. Frequencies in rad/s, delays in s.

Examples
--------
>>> import numpy as np
>>> m = margins_from_loop(np.array([[0.5]]), np.array([1.0]), np.array([0.2]), 0.01)
>>> round(m.spectral_radius, 3), m.stable
(0.5, True)
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["DELAY_SCAN_MAX", "DELAY_SCAN_STEP", "LoopMargins", "delayed_break", "delayed_loop",
           "delayed_spectral_radius", "exact_delay_margin", "margins_from_loop", "refined_peak",
           "split_zoh"]


@dataclass
class LoopMargins:
    """Stability and robustness of one linearised loop [SI; frequencies in rad/s]."""

    spectral_radius: float
    eigenvalues: np.ndarray
    ms: float
    ms_frequency: float
    gain_margin: float
    gain_margin_frequency: float
    phase_margin_deg: float
    phase_margin_frequency: float
    delay_margin_s: float
    delay_margin_frequency: float
    crossovers: list[float]
    controller_poles: np.ndarray
    slowest_controller_pole: float
    sample_time: float
    #: Spectral radius of the loop with one more whole sample of delay at the broken input
    #: (the plant receives the previous sample's command), constant modes at 1 left out. The
    #: continuous delay margin (the delay at a gain crossover that puts ``L`` at -1) can
    #: promise a sample the loop does not tolerate (an elastic-load EHA with its hydraulic
    #: mode at 0.96 of the Nyquist rate: 1.35 samples, this radius 1.03; docs/controllers.md).
    delayed_spectral_radius: float = math.nan
    #: The continuous-delay number ``min_c PM_c / omega_c`` [s] (``delay_margin_s`` is it
    #: unless the loop's plant was given to :func:`margins_from_loop`, then the exact one).
    continuous_delay_margin_s: float = math.nan

    @property
    def stable(self) -> bool:
        return bool(self.spectral_radius < 1)

    @property
    def delay_margin_samples(self) -> float:
        return self.delay_margin_s / self.sample_time

    def to_dict(self) -> dict:
        """Every number (JSON-ready: inf as the string "inf")."""
        def num(v):
            v = float(v)
            return v if math.isfinite(v) else str(v)

        return {"spectral_radius": num(self.spectral_radius),
                "eigenvalues_abs_top": [num(abs(z)) for z in
                                        sorted(self.eigenvalues, key=abs)[::-1][:6]],
                "ms": num(self.ms), "ms_frequency_rad_s": num(self.ms_frequency),
                "gain_margin": num(self.gain_margin),
                "gain_margin_frequency_rad_s": num(self.gain_margin_frequency),
                "phase_margin_deg": num(self.phase_margin_deg),
                "phase_margin_frequency_rad_s": num(self.phase_margin_frequency),
                "delay_margin_s": num(self.delay_margin_s),
                "delay_margin_samples": num(self.delay_margin_samples),
                "delay_margin_frequency_rad_s": num(self.delay_margin_frequency),
                "continuous_delay_margin_samples": num(self.continuous_delay_margin_s
                                                       / self.sample_time),
                "gain_crossovers_rad_s": [num(w) for w in self.crossovers],
                "slowest_controller_pole_abs": num(self.slowest_controller_pole),
                "slowest_controller_pole_time_constant_s": num(
                    _time_constant(self.slowest_controller_pole, self.sample_time)),
                "delayed_spectral_radius": num(self.delayed_spectral_radius)}


def _time_constant(z_abs: float, Ts: float) -> float:
    """Continuous time constant [s] of a discrete pole of magnitude ``z_abs`` (inf at 1)."""
    if z_abs <= 0:
        return 0.0
    if z_abs >= 1:
        return math.inf
    return -Ts / math.log(z_abs)


def _freq_response(A, B, C, D, z):
    """``C (zI - A)^-1 B + D`` at every point of ``z`` (SISO)."""
    n = A.shape[0]
    M = z[:, None, None] * np.eye(n)[None] - A[None]
    X = np.linalg.solve(M, np.broadcast_to(B.reshape(n, 1), (z.size, n, 1)))
    return (C.reshape(1, n) @ X)[:, 0, 0] + D


def margins_from_loop(A, B, C, Ts: float, *, n_freq: int = 4000,
                      controller_block: list[int] | None = None,
                      delay_split=None, plant_index=None,
                      delay_step: float | None = None, delay_base: float = 0.0,
                      undelayed=None) -> LoopMargins:
    """Margins of the closed loop ``x+ = A x + B du``, ``u* = C x`` broken at ``du``.

    ``S_i(z) = 1 + C (zI - A)^-1 B``, ``L(z) = -C (zI - (A - B C))^-1 B``. Gain margin: the
    smallest ``1 / |L|`` over the phase crossings where ``|L| < 1`` (inf if none); phase margin
    and delay margin over every gain crossover. The frequencies are those of
    :func:`_frequency_grid` (``n_freq`` points per four decades, down to below the slowest
    closed-loop pole, with every pole's frequency); Ms is the largest of the
    :data:`PEAK_CANDIDATES` highest local maxima of ``|S|`` on it, each refined by
    golden-section search (a sharp low-frequency peak between two points of a linear grid was
    missed by 3x: docs/controllers.md).

    With ``delay_split`` (``f -> (Gamma_cur, Gamma_prev)`` of the plant states
    ``plant_index``, :func:`split_zoh`) the delay margin is :func:`exact_delay_margin`'s, the
    smallest extra plant-input delay at which the exact sampled loop is unstable; the
    continuous number is kept in ``continuous_delay_margin_s``. ``delay_step`` [samples]: the
    split's resolution (the scan's step, no bisection), None: any fraction. The continuous delay
    ``e^{-j omega tau}`` on the sampled ``L`` is exact only for whole samples: a fraction of a
    sample moves part of the held command into the next sample, which changes the sampled
    plant (a zero at ``-f / (1 - f)`` for a fast inner loop), not only its phase
    (tests/data/large_slow_press.toml: continuous 1.63 samples, exact 0.12).

    ``delay_base`` [samples] > 0: ``(A, B, C)`` is a loop with that delay in it
    (:func:`delayed_break`, a computation delay the controller knows) and ``undelayed`` the
    same loop without it; the delay margin is the extra delay beyond ``delay_base``
    (:func:`exact_delay_margin` with ``base``).
    """
    A, B, C = np.asarray(A, float), np.asarray(B, float).ravel(), np.asarray(C, float).ravel()
    eig = np.linalg.eigvals(A)
    rho = float(np.max(np.abs(eig))) if eig.size else 0.0
    A_ol = A - np.outer(B, C)
    wN = math.pi / Ts
    w = _frequency_grid(eig, Ts, n_freq)

    def L(wv):
        wv = np.atleast_1d(np.asarray(wv, dtype=float))
        return -_freq_response(A_ol, B, C, 0.0, np.exp(1j * wv * Ts))

    def S(wv):
        wv = np.atleast_1d(np.asarray(wv, dtype=float))
        return _freq_response(A, B, C, 1.0, np.exp(1j * wv * Ts))

    with np.errstate(all="ignore"):
        Lw, Sw = L(w), S(w)
    ms, ms_w = refined_peak(lambda x: float(np.abs(S(x))[0]), w, np.abs(Sw))
    # Gain crossovers |L| = 1 and phase crossovers Im L = 0 with Re L < 0.
    mag = np.abs(Lw) - 1.0
    cross = _roots(lambda x: float(np.abs(L(x))[0]) - 1.0, w, mag)
    pm_best, pm_w, dm, dm_w = math.inf, math.nan, math.inf, math.nan
    for wc in cross:
        ph = float(np.angle(L(wc))[0])           # in (-pi, pi]
        pm = ph + math.pi                         # distance to -180 deg, in (0, 2 pi]
        pm = pm - 2 * math.pi if pm > math.pi else pm
        if abs(pm) < abs(pm_best):
            pm_best, pm_w = pm, wc
        tau = (pm % (2 * math.pi)) / wc           # extra delay that puts L(wc) at -1
        if tau < dm:
            dm, dm_w = tau, wc
    im = np.imag(Lw)
    phase_x = [x for x in _roots(lambda x: float(np.imag(L(x))[0]), w, im)
               if float(np.real(L(x))[0]) < 0]
    # the Nyquist frequency is a phase crossing when L(-1) is real and negative
    LN = complex(L(wN)[0])
    if abs(LN.imag) <= 1e-9 * max(abs(LN), 1e-300) and LN.real < 0:
        phase_x.append(wN)
    gm, gm_w = math.inf, math.nan
    for wp in phase_x:
        a = float(np.abs(L(wp))[0])
        if a < 1 and 1 / a < gm:
            gm, gm_w = 1 / a, wp
    ctrl = np.array([], dtype=complex)
    if controller_block:
        ix = np.array(controller_block)
        ctrl = np.linalg.eigvals(A_ol[np.ix_(ix, ix)])
    # integral action (a pole at exactly 1 in the controller) is closed by the loop: not slow
    ctrl_dyn = ctrl[np.abs(ctrl - 1) > 1e-12]
    slow = float(np.max(np.abs(ctrl_dyn))) if ctrl_dyn.size else math.nan
    dm_cont = dm
    if delay_base and undelayed is None:
        raise ValueError("margins_from_loop: delay_base needs the undelayed loop")
    if delay_split is not None and _radius_and_angle(A)[0] < 1:
        loop = (A, B, C) if not delay_base else undelayed
        dm_samples, dm_w = (exact_delay_margin(*loop, delay_split, plant_index,
                                               base=delay_base)
                            if delay_step is None else
                            exact_delay_margin(*loop, delay_split, plant_index,
                                               step=delay_step, bisect=False,
                                               base=delay_base))
        dm_w = dm_w / Ts
        dm = dm_samples * Ts
    return LoopMargins(rho, eig, ms, float(ms_w), gm, gm_w, math.degrees(pm_best)
                       if math.isfinite(pm_best) else math.inf, pm_w, dm, dm_w,
                       [float(x) for x in cross], ctrl, slow, float(Ts),
                       delayed_spectral_radius(A, B, C), dm_cont)


def delayed_spectral_radius(A, B, C) -> float:
    """Spectral radius of the closed loop ``x+ = A x + B du``, ``u* = C x`` with one more sample
    of delay at ``du``: ``x+ = (A - B C) x + B q``, ``q+ = C x`` (the plant receives the
    previous sample's command, the controller keeps its own). Eigenvalues at 1 (constant
    disturbance states, not controllable) are left out, as in the loop's own radius.

    Examples
    --------
    >>> import numpy as np  # x+ = x + u, u = -k x: with one more sample z^2 - z + k
    >>> round(delayed_spectral_radius(np.array([[0.5]]), np.array([1.0]), np.array([-0.5])), 4)
    0.7071
    """
    A, B, C = np.asarray(A, float), np.asarray(B, float).ravel(), np.asarray(C, float).ravel()
    n = A.shape[0]
    Ad = np.zeros((n + 1, n + 1))
    Ad[:n, :n], Ad[:n, n], Ad[n, :n] = A - np.outer(B, C), B, C
    ev = np.linalg.eigvals(Ad)
    ev = ev[np.abs(ev - 1.0) > 1e-9]
    return float(np.max(np.abs(ev))) if ev.size else 0.0


def split_zoh(Ac, Bc, Ts: float):
    """``f -> (Gamma_cur, Gamma_prev)``: the exact ZOH of ``x' = Ac x + Bc v`` over one sample
    ``Ts`` when the held input reaches the plant ``f`` of a sample late (``0 <= f < 1``):
    ``x_{k+1} = Phi x_k + Gamma_cur u_k + Gamma_prev u_{k-1}``, ``Gamma_cur = int_0^{(1-f)Ts}
    e^{Ac s} ds Bc``, ``Gamma_prev = e^{Ac (1-f) Ts} int_0^{f Ts} e^{Ac s} ds Bc`` (Astrom &
    Wittenmark, Computer-Controlled Systems, sec. 2.3, "time delay", there ``Gamma_0`` and
    ``Gamma_1``).

    The split of each ``f`` is computed once per plant and kept (the default design's grid
    scans the same fractions on the same plant for every cell; read-only arrays)."""
    Ac, Bc = np.asarray(Ac, float), np.asarray(Bc, float).ravel()
    key = (Ac.shape, Ac.tobytes(), Bc.tobytes(), float(Ts))
    if key not in _SPLITS:
        if len(_SPLITS) > _SPLITS_MAX:
            _SPLITS.clear()
        _SPLITS[key] = _split_function(Ac, Bc, float(Ts))
    return _SPLITS[key]


#: :func:`split_zoh`'s functions by plant content (cleared when it holds more than the bound).
_SPLITS: dict = {}
_SPLITS_MAX = 64


def _split_function(Ac, Bc, Ts: float):
    from scipy.linalg import expm

    n = Ac.shape[0]
    M = np.zeros((n + 1, n + 1))
    M[:n, :n], M[:n, n] = Ac, Bc
    memo: dict = {}

    def split(f: float):
        f = float(f)
        if f not in memo:
            if len(memo) > _SPLITS_MAX * 64:
                memo.clear()
            late = expm(M * ((1.0 - f) * Ts))
            early = expm(M * (f * Ts))
            g_cur, g_prev = late[:n, n], late[:n, :n] @ early[:n, n]
            g_cur.flags.writeable = g_prev.flags.writeable = False
            memo[f] = (g_cur, g_prev)
        return memo[f]

    return split


def delayed_loop(A, B, C, d: float, split, plant_index=None) -> np.ndarray:
    """The closed loop ``x+ = A x + B du``, ``u* = C x`` with ``d = m + f`` more samples of
    delay at ``du`` (``m`` whole, ``0 <= f < 1``): the plant states ``plant_index`` (default
    those ``B`` reaches) are fed ``Gamma_cur u_{k-m} + Gamma_prev u_{k-m-1}`` of ``split(f)``
    (:func:`split_zoh`) instead of ``B u_k``; the state is ``x`` and ``u_{k-1} .. u_{k-m-1}``.
    At ``d = 1`` it is :func:`delayed_spectral_radius`'s loop (with one redundant state)."""
    A, B, C = np.asarray(A, float), np.asarray(B, float).ravel(), np.asarray(C, float).ravel()
    n = A.shape[0]
    ix = np.flatnonzero(B != 0) if plant_index is None else np.asarray(plant_index)
    m = int(math.floor(d + 1e-12))
    f = max(d - m, 0.0)
    g_cur, g_prev = split(f)
    nb = m + 1
    Ad = np.zeros((n + nb, n + nb))
    Ad[:n, :n] = A - np.outer(B, C)
    u_now = np.zeros(n + nb)
    u_now[:n] = C

    def past(j):  # the row giving u_{k-j}
        if j == 0:
            return u_now
        r = np.zeros(n + nb)
        r[n + j - 1] = 1.0
        return r

    Ad[ix, :] += np.outer(g_cur, past(m)) + np.outer(g_prev, past(m + 1))
    Ad[n, :] = u_now
    for j in range(1, nb):
        Ad[n + j, n + j - 1] = 1.0
    return Ad


def delayed_break(A, B, C, d: float, split, plant_index=None
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(Ad, Bd, Cd)``: :func:`delayed_loop`'s loop with ``d`` samples of delay at the plant
    input, broken at the command *before* the delay: ``du`` adds to the command ``c_k = C x +
    du_k``, which the plant receives ``d`` samples later (split as in :func:`delayed_loop`) and
    the memory of past commands holds; the output is the controller's ``u_k = C x``. So
    ``S = 1 + Cd (zI - Ad)^-1 Bd`` is the input sensitivity of the loop with the delay in it
    (a computation delay the design knows): at ``d = 0`` the loop ``(A, B, C)`` itself, up to
    one memory state nothing reads."""
    Ad = delayed_loop(A, B, C, d, split, plant_index)
    B = np.asarray(B, float).ravel()
    n = np.asarray(A).shape[0]
    ix = np.flatnonzero(B != 0) if plant_index is None else np.asarray(plant_index)
    m = int(math.floor(d + 1e-12))
    g_cur, _ = split(max(d - m, 0.0))
    Bd = np.zeros(Ad.shape[0])
    Bd[n] = 1.0                      # the memory of the command sent
    if m == 0:
        Bd[ix] += g_cur              # the part of this sample the command reaches the plant
    Cd = np.zeros(Ad.shape[0])
    Cd[:n] = np.asarray(C, float).ravel()
    return Ad, Bd, Cd


def _radius_and_angle(M) -> tuple[float, float]:
    ev = np.linalg.eigvals(M)
    ev = ev[np.abs(ev - 1.0) > 1e-9]  # constant disturbance states, as the loop's own radius
    if not ev.size:
        return 0.0, math.nan
    k = int(np.argmax(np.abs(ev)))
    return float(np.abs(ev[k])), float(abs(np.angle(ev[k])))


#: :func:`exact_delay_margin` scans the extra delay up to this many samples ...
DELAY_SCAN_MAX = 4.0
#: ... in steps of this many samples, then bisects the first unstable step to 1e-3 samples.
#: The spectral radius of the delayed loop varies over tenths of a sample on the shipped
#: designs (docs/controllers.md); an unstable window narrower than a step could be missed.
DELAY_SCAN_STEP = 0.05


def exact_delay_margin(A, B, C, split, plant_index=None, *, d_max: float = DELAY_SCAN_MAX,
                       step: float = DELAY_SCAN_STEP, bisect: bool = True, base: float = 0.0
                       ) -> tuple[float, float]:
    """``(d, theta)``: the smallest extra delay ``d`` [samples] at the plant input at which the
    exact sampled loop (:func:`delayed_loop`) has spectral radius ``>= 1``, and the angle
    [rad/sample] of its eigenvalue there; ``(d_max, nan)`` if it is stable up to ``d_max``
    (a lower bound). Scan in ``step``, then bisection to 1e-3 samples (``bisect``; else the
    last stable step: a lower bound within ``step``).

    ``base`` [samples]: a delay the loop already has (a computation delay the controller was
    designed for; ``(A, B, C)`` is then the loop *without* it): the margin is the extra delay
    beyond ``base``, the loop at ``base + d`` (with ``bisect=False``, ``base`` should be a
    multiple of ``step`` where the split is resolved to it)."""
    base = float(base)
    if not (math.isfinite(base) and base >= 0):
        raise ValueError(f"base delay must be >= 0 samples; received {base!r}")

    def rho(d):
        return _radius_and_angle(delayed_loop(A, B, C, base + d, split, plant_index))

    prev = 0.0
    for k in range(1, int(math.floor(d_max / step + 1e-9)) + 1):
        d = k * step
        r, _ = rho(float(d))
        if r >= 1.0:
            lo, hi = prev, float(d)
            while bisect and hi - lo > 1e-3:
                mid = 0.5 * (lo + hi)
                if rho(mid)[0] >= 1.0:
                    hi = mid
                else:
                    lo = mid
            return lo, rho(hi)[1]
        prev = float(d)
    return float(d_max), math.nan


#: Grid points per decade of :func:`margins_from_loop`'s default grid, relative to ``n_freq``:
#: ``n_freq`` points span the four decades below the Nyquist frequency.
GRID_DECADES = 4.0
#: The grid reaches down to this fraction of the slowest closed-loop pole's natural frequency
#: when that is lower than ``1e-4`` of the Nyquist frequency: a real pole near ``z = 1`` peaks
#: ``|S|`` at ``omega -> 0``, and there ``|S|`` is within ``0.5 x`` this squared of its peak.
GRID_BELOW_SLOWEST_POLE = 0.01
#: Local maxima of ``|S|`` on the grid refined by golden-section search (largest first).
PEAK_CANDIDATES = 4


def _frequency_grid(eig, Ts: float, n_freq: int) -> np.ndarray:
    """The frequencies [rad/s] :func:`margins_from_loop` evaluates the loop at: logarithmic
    from ``min(1e-4, GRID_BELOW_SLOWEST_POLE x the slowest closed-loop pole's natural
    frequency / (pi / Ts))`` of the Nyquist frequency ``pi / Ts`` up to it, ``n_freq`` points
    per :data:`GRID_DECADES` decades, with the damped and the natural frequency of every
    closed-loop pole added (a pole of damping ``zeta`` peaks ``|S|`` in a band of relative
    width about ``zeta`` around its frequency, narrower than a fixed grid's step when the pole
    is lightly damped). Poles within ``1e-9`` of ``z = 1`` (constant disturbance states, not
    reached from the input) and at ``z = 0`` are left out."""
    wN = math.pi / Ts
    z = np.asarray(eig, dtype=complex)
    z = z[(np.abs(z - 1.0) > 1e-9) & (np.abs(z) > 0)]
    s = np.log(z) / Ts
    lo = 1e-4 * wN
    if s.size:
        lo = min(lo, max(GRID_BELOW_SLOWEST_POLE * float(np.min(np.abs(s))), 1e-9 * wN))
    decades = math.log10(wN / lo)
    n = max(int(math.ceil(n_freq * decades / GRID_DECADES)), n_freq, 2)
    poles = np.concatenate([np.abs(s.imag), np.abs(s)])
    poles = poles[(poles > lo) & (poles < wN)]
    return np.unique(np.concatenate([np.logspace(math.log10(lo), math.log10(wN), n), poles]))


def refined_peak(fun, w, vals) -> tuple[float, float]:
    """``(max, argmax)`` of ``fun`` over ``[w[0], w[-1]]`` from its values ``vals`` on the grid
    ``w``: the :data:`PEAK_CANDIDATES` largest local maxima of the grid, each refined by
    golden-section search between its neighbours."""
    v = np.where(np.isfinite(vals), vals, -np.inf)
    pad = np.concatenate([[-np.inf], v, [-np.inf]])
    local = np.flatnonzero((pad[1:-1] >= pad[:-2]) & (pad[1:-1] >= pad[2:]) & np.isfinite(v))
    if not local.size:
        return math.nan, math.nan
    best, best_w = -math.inf, math.nan
    for k in local[np.argsort(v[local])[::-1][:PEAK_CANDIDATES]]:
        lo, hi = float(w[max(k - 1, 0)]), float(w[min(k + 1, w.size - 1)])
        x = _golden_max(fun, lo, hi)
        for xv, fv in ((float(w[k]), float(v[k])), (x, fun(x))):
            if fv > best:
                best, best_w = fv, xv
    return best, best_w


def _roots(fun, w, vals) -> list[float]:
    """Sign changes of ``vals`` on the grid ``w``, refined by bisection of ``fun``."""
    out = []
    s = np.sign(vals)
    for k in np.flatnonzero((s[:-1] * s[1:] < 0) & np.isfinite(vals[:-1]) & np.isfinite(vals[1:])):
        a, b = float(w[k]), float(w[k + 1])
        fa = fun(a)
        for _ in range(80):
            m = 0.5 * (a + b)
            fm = fun(m)
            if (fm < 0) == (fa < 0):
                a, fa = m, fm
            else:
                b = m
            if b - a <= 1e-12 * b:
                break
        out.append(0.5 * (a + b))
    return out


def _golden_max(fun, a: float, b: float) -> float:
    g = (math.sqrt(5) - 1) / 2
    c, d = b - g * (b - a), a + g * (b - a)
    fc, fd = fun(c), fun(d)
    for _ in range(100):
        if b - a <= 1e-10 * b:
            break
        if fc > fd:
            b, d, fd = d, c, fc
            c = b - g * (b - a)
            fc = fun(c)
        else:
            a, c, fc = c, d, fd
            d = a + g * (b - a)
            fd = fun(d)
    return 0.5 * (a + b)
