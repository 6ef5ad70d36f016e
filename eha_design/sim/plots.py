"""Figures: time responses, step comparisons, bar charts. The only module that imports matplotlib.

No backend is forced at import; every function works headless under Agg (set
``MPLBACKEND=Agg`` or call ``matplotlib.use("Agg")`` first on a machine without a display).
Each function returns the :class:`matplotlib.figure.Figure` it drew on; :func:`save` writes it
and closes it. Values are stored in SI units and drawn in the engineer's units listed in
:data:`SIGNALS` (position in mm, pressure in MPa, ...), with the unit in every axis label.

Sections: time responses · step comparisons · bar charts · frequency-domain plots
· output.

Examples
--------
>>> import matplotlib
>>> matplotlib.use("Agg")
>>> import numpy as np
>>> from eha_design.results import SimResult
>>> from eha_design import plots
>>> t = np.linspace(0, 1, 101)
>>> res = SimResult(time=t, states=np.zeros((101, 5)), reference=0.01)
>>> fig = plots.plot_response(res)
>>> fig.axes[0].get_ylabel()
'Position [mm]'
>>> plots.close(fig)
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import matplotlib.pyplot as plt
import numpy as np

from ..errors import ParameterError
from .metrics import settling_time_first_entry

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

    from .results import SimResult

__all__ = [
    "DEFAULT_SIGNALS",
    "SIGNALS",
    "close",
    "plot_bars",
    "plot_bode_margins",
    "plot_closed_loop_steps",
    "plot_damping_surface",
    "plot_heatmaps",
    "plot_histogram",
    "plot_lines",
    "plot_response",
    "plot_step_comparison",
    "save",
]

#: How each known signal is drawn: (axis title, display unit, factor from SI to that unit).
SIGNALS: dict[str, tuple[str, str, float]] = {
    "x": ("Position", "mm", 1e3),
    "xd": ("Position reference", "mm", 1e3),
    "x_meas": ("Measured position", "mm", 1e3),
    "v": ("Velocity", "mm/s", 1e3),
    "dp": ("Pressure difference", "MPa", 1e-6),
    "omega": ("Motor speed", "rad/s", 1.0),
    "u_star": ("Motor speed reference", "rad/s", 1.0),
    "i": ("Current", "A", 1.0),
    "i_ref": ("Current reference", "A", 1.0),
    "voltage": ("Voltage", "V", 1.0),
    "sigma": ("Sliding variable", "m/s²", 1.0),
}

#: Panels of :func:`plot_response` when ``signals`` is not given.
DEFAULT_SIGNALS: tuple[str, ...] = ("x", "v", "dp", "omega", "i", "voltage")

# A reference drawn over the signal it commands, when a single run is plotted.
_OVERLAYS = {"x": "xd", "omega": "u_star", "i": "i_ref"}


def _label(title: str, unit: str) -> str:
    return f"{title} [{unit}]" if unit else title


def _style(result: SimResult, name: str) -> tuple[str, str, float]:
    """Axis title, display unit and SI-to-display factor of a signal of ``result``."""
    if name in SIGNALS:
        return SIGNALS[name]
    unit = result.unit(name)
    return name, unit if isinstance(unit, str) else ", ".join(unit), 1.0


def _as_runs(results: Any, labels: Sequence[str] | None) -> list[tuple[str, SimResult]]:
    """Normalise one result, a sequence of them or a {label: result} mapping."""
    if isinstance(results, Mapping):
        runs = [(str(k), v) for k, v in results.items()]
    else:
        items = list(results) if isinstance(results, list | tuple) else [results]
        runs = [(str(r.meta.get("controller", f"run {k}")), r) for k, r in enumerate(items)]
    if not runs:
        raise ParameterError("results must hold at least one SimResult; received none")
    if labels is not None:
        labels = list(labels)
        if len(labels) != len(runs):
            raise ParameterError(
                f"labels has {len(labels)} entries; expected {len(runs)}, one per result"
            )
        runs = [(lab, r) for lab, (_, r) in zip(labels, runs, strict=True)]
    return runs


def close(fig: Figure) -> None:
    """Release a figure made here (pyplot keeps a reference to every open figure)."""
    plt.close(fig)


# ============================================================================ time responses


def plot_response(
    results: Any,
    labels: Sequence[str] | None = None,
    signals: Sequence[str] | None = None,
    *,
    axes: Sequence[Axes] | None = None,
    title: str | None = None,
    reference: bool = True,
    figsize: tuple[float, float] | None = None,
) -> Figure:
    """Stacked time histories of one or more runs, one panel a signal, shared time axis.

    Parameters
    ----------
    results : SimResult, sequence of SimResult, or mapping of label to SimResult
        The runs to draw; each panel overlays all of them.
    labels : sequence of str, optional
        Legend entries, one per run; default ``meta["controller"]`` or "run k".
    signals : sequence of str, optional
        Signal names (any name :meth:`SimResult.signal` knows). Default :data:`DEFAULT_SIGNALS`
        (position, velocity, pressure, motor speed, current, voltage), leaving out those no run
        recorded.
    axes : sequence of Axes, optional
        Draw into these, one per signal, instead of a new figure.
    title : str, optional
        Figure title.
    reference : bool
        Draw the position reference (and, for a single run, ``u_star`` over the motor speed
        and ``i_ref`` over the current) as dashed lines.
    figsize : (float, float), optional
        Size of a new figure [in]; default 8 wide, 1.9 per panel.

    Returns
    -------
    matplotlib.figure.Figure

    Raises
    ------
    ParameterError
        If a requested signal is in none of the runs, or ``labels``/``axes`` have the wrong
        length.
    """
    runs = _as_runs(results, labels)
    if signals is None:
        names = [s for s in DEFAULT_SIGNALS if any(r.has(s) for _, r in runs)]
    else:
        names = list(signals)
        for s in names:
            if not any(r.has(s) for _, r in runs):
                raise ParameterError(f"signal {s!r} is in none of the results")
    if not names:
        raise ParameterError("no signal to plot: the results hold none of the default signals")
    if axes is None:
        size = figsize or (8.0, 1.2 + 1.9 * len(names))
        fig, ax_arr = plt.subplots(len(names), 1, sharex=True, figsize=size, squeeze=False)
        axs = list(ax_arr[:, 0])
    else:
        axs = list(axes)
        if len(axs) != len(names):
            raise ParameterError(f"axes has {len(axs)} entries; expected {len(names)} (signals)")
        fig = axs[0].figure

    single = len(runs) == 1
    for ax, name in zip(axs, names, strict=True):
        for label, res in runs:
            if not res.has(name):
                continue
            head, unit, k = _style(res, name)
            data = np.asarray(res.signal(name), dtype=float)
            if data.ndim == 2:
                for j in range(data.shape[1]):
                    ax.plot(res.time, k * data[:, j], label=f"{label}: {name}[{j}]")
            else:
                ax.plot(res.time, k * data, label=label)
            ax.set_ylabel(_label(head, unit))
        over = _OVERLAYS.get(name)
        if reference and over is not None:
            for n_run, (label, res) in enumerate(runs):
                if not res.has(over) or not (single or over == "xd"):
                    continue
                # Several runs usually share one reference: draw it once.
                if n_run and np.array_equal(res.reference, runs[0][1].reference):
                    continue
                k = _style(res, name)[2]
                ref_label = "reference" if over == "xd" else f"{over} (reference)"
                if over == "i_ref":
                    # sampled once per Ts right after the new hold of u*, so on a ramping u*
                    # it leads the current, which follows it continuously
                    ref_label = "i_ref at the samples (taken after each new u*: leads i)"
                ref_label += "" if single or n_run == 0 else f" ({label})"
                ax.plot(
                    res.time,
                    k * np.asarray(res.signal(over)),
                    "--",
                    color="k" if n_run == 0 else None,
                    linewidth=1.0,
                    label=ref_label,
                    # u* and i_ref are sample values held over Ts: drawn as steps
                    drawstyle="default" if over == "xd" else "steps-post",
                )
        ax.grid(True, alpha=0.4)
        if len(ax.get_lines()) > 1:
            ax.legend(loc="best", fontsize="small")
    axs[-1].set_xlabel("Time [s]")
    if title:
        fig.suptitle(title)
    if axes is None:
        fig.tight_layout()
    return fig


# ============================================================================ step comparisons


def plot_step_comparison(
    results_by_controller: Mapping[str, SimResult],
    title: str | None = None,
    *,
    band: float | None = 0.01,
    zoom: bool | tuple[float, float, float, float] = False,
    ax: Axes | None = None,
) -> Figure:
    """Position step responses of several controllers on one axis [mm], as in a paper figure.

    Parameters
    ----------
    results_by_controller : mapping of label to SimResult
        One run per controller, all for the same step.
    title : str, optional
        Axes title.
    band : float or None
        Draw the settling band ``±band·|step|`` around the final reference (dotted); None for
        none. Default ±1 %, the paper's.
    zoom : bool or (t0, t1, y0, y1)
        Add an inset magnifying the settling region: ``True`` chooses it (from just before the
        earliest band entry to the end, ±3 bands or the largest overshoot around the target);
        a tuple gives it explicitly, times in s and positions in mm.
    ax : Axes, optional
        Draw here instead of in a new figure.

    Returns
    -------
    matplotlib.figure.Figure

    Raises
    ------
    ParameterError
        If the mapping is empty, or an automatic zoom is asked for without a step reference.
    """
    runs = _as_runs(results_by_controller, None)
    if ax is None:
        fig, ax = plt.subplots(figsize=(8.0, 4.5))
    else:
        fig = ax.figure
    info = runs[0][1].step_info()
    _draw_steps(ax, runs, info, band)
    ax.set_xlabel("Time [s]")
    ax.set_ylabel("Position [mm]")
    ax.grid(True, alpha=0.4)
    if title:
        ax.set_title(title)
    # A step settles at the top (positive) or bottom (negative): the opposite corner is free.
    down = info is not None and info[1] < float(np.interp(info[0], runs[0][1].time, runs[0][1].x))
    ax.legend(loc=("upper" if down else "lower") + " right", fontsize="small")

    if zoom is not False:
        if zoom is True:
            if info is None:
                raise ParameterError("zoom=True needs a step reference; give zoom=(t0, t1, y0, y1)")
            box = _auto_zoom(runs, info, band if band is not None else 0.01)
        else:
            box = tuple(float(v) for v in zoom)
            if len(box) != 4:
                raise ParameterError(f"zoom must be True or (t0, t1, y0, y1); received {zoom!r}")
        # between the rise (left) and the legend (right corner): [x0, y0, width, height]
        inset = ax.inset_axes([0.27, 0.45 if down else 0.08, 0.42, 0.47])
        _draw_steps(inset, runs, info, band)
        inset.set_xlim(box[0], box[1])
        inset.set_ylim(box[2], box[3])
        inset.grid(True, alpha=0.4)
        inset.tick_params(labelsize="x-small")
        # the inset's axes carry the same quantities as the main axes: say so on it
        inset.set_xlabel(ax.get_xlabel(), fontsize="x-small", labelpad=1)
        inset.set_ylabel(ax.get_ylabel(), fontsize="x-small", labelpad=1)
        inset.set_title("zoom", fontsize="x-small", pad=2)
        ax.indicate_inset_zoom(inset, edgecolor="0.4")
    return fig


def _draw_steps(ax, runs, info, band) -> None:
    """Reference, responses and settling band [mm]; the same order on every axes keeps colours."""
    first = runs[0][1]
    ax.plot(first.time, 1e3 * first.reference, "--", color="k", linewidth=1.0, label="reference")
    for label, res in runs:
        ax.plot(res.time, 1e3 * res.x, label=label)
    for label, res in runs[1:]:
        if not np.array_equal(res.reference, first.reference):
            ax.plot(res.time, 1e3 * res.reference, "--", linewidth=1.0, label=f"ref. ({label})")
    if info is not None and band is not None:
        t_step, final = info
        tol_mm = 1e3 * band * abs(final - float(np.interp(t_step, first.time, first.x)))
        for sgn, lab in ((-1.0, f"±{100 * band:g} % band"), (1.0, "_nolegend_")):
            ax.axhline(1e3 * final + sgn * tol_mm, color="0.5", ls=":", lw=0.8, label=lab)


def _auto_zoom(runs, info, band):
    """Inset box (t0, t1, y0, y1) [s, s, mm, mm] around the settling of every run."""
    t_step, final = info
    t0s, peaks = [], []
    for _, res in runs:
        keep = res.time >= t_step
        t, x = res.time[keep], res.x[keep]
        if t.size < 2 or t[-1] <= t[0] or x[0] == final:
            continue
        entry = settling_time_first_entry(t, x, final, band)
        if math.isfinite(entry):
            t0s.append(t_step + entry)
            # The box must hold every excursion after the first entry (the overshoot).
            peaks.append(float(np.max(np.abs(x[t >= t_step + entry] - final))))
    t_end = max(float(res.time[-1]) for _, res in runs)
    t_a = 0.9 * (min(t0s) - t_step) + t_step if t0s else 0.5 * (t_step + t_end)
    x0 = float(np.interp(t_step, runs[0][1].time, runs[0][1].x))
    half = max(3.0 * band * abs(final - x0), 1.2 * max(peaks, default=0.0))
    return t_a, t_end, 1e3 * (final - half), 1e3 * (final + half)


# ============================================================================ bar charts


def plot_bars(
    values: Mapping[str, Mapping[str, float]],
    ylabel: str,
    title: str | None = None,
    *,
    ax: Axes | None = None,
    annotate: bool = True,
    fmt: str = "{:.3g}",
) -> Figure:
    """Grouped bar chart: ``values[series][category]``, e.g. overshoot per controller per step.

    Categories (inner keys, e.g. "5 mm", "15 mm", "50 mm") go along the x axis in order of
    first appearance; series (outer keys, e.g. "DV-SMC", "SMC", "PID") are the bars in each
    group, with a legend. A missing value leaves a gap; ``inf`` (e.g. never settled) is marked
    "∞" and ``nan`` "n/a" at the baseline, with no bar.

    Parameters
    ----------
    values : mapping of series to mapping of category to float
    ylabel : str
        Y-axis label, with its unit, e.g. "Overshoot [mm]".
    title : str, optional
    ax : Axes, optional
    annotate : bool
        Write each value above its bar using ``fmt``.

    Returns
    -------
    matplotlib.figure.Figure
    """
    if not values:
        raise ParameterError("values must hold at least one series; received none")
    series = list(values)
    cats: list[str] = []
    for s in series:
        cats.extend(c for c in values[s] if c not in cats)
    if ax is None:
        fig, ax = plt.subplots(figsize=(max(5.0, 1.2 * len(cats) * max(1, len(series)) / 2), 4))
    else:
        fig = ax.figure
    width = 0.8 / len(series)
    pos = np.arange(len(cats))
    for j, s in enumerate(series):
        xs = pos - 0.4 + width * (j + 0.5)
        heights = [float(values[s].get(c, np.nan)) for c in cats]
        bars = ax.bar(xs, [h if math.isfinite(h) else 0.0 for h in heights], width, label=s)
        for bar, c, h in zip(bars, cats, heights, strict=True):
            if c not in values[s]:
                continue
            if not math.isfinite(h):
                text = "n/a" if math.isnan(h) else "∞"
                ax.annotate(
                    text,
                    (bar.get_x() + bar.get_width() / 2, 0.0),
                    ha="center",
                    va="bottom",
                    fontsize="small",
                    xytext=(0, 2),
                    textcoords="offset points",
                )
            elif annotate:
                ax.annotate(
                    fmt.format(h),
                    (bar.get_x() + bar.get_width() / 2, h),
                    ha="center",
                    va="bottom",
                    fontsize="x-small",
                    xytext=(0, 2),
                    textcoords="offset points",
                )
    ax.set_xticks(pos, cats)
    ax.set_ylabel(ylabel)
    ax.grid(True, axis="y", alpha=0.4)
    ax.set_axisbelow(True)
    if len(series) > 1:
        # Headroom above the tallest bar so that the legend covers no bar or label.
        lo, hi = ax.get_ylim()
        ax.set_ylim(lo, hi + 0.3 * (hi - lo))
        ax.legend(fontsize="small", ncols=min(len(series), 3), loc="upper center")
    if title:
        ax.set_title(title)
    return fig


# ============================================================================ frequency domain
# Bode and closed-loop step plots of the tuned loops (eha_design.tuning). Conventions as above:
# return the Figure, units in every axis label.


def _as_loops(loops: Any) -> list[Any]:
    """A CascadeTuning (its ``.loops``), a {name: LoopTuning} mapping or a sequence of them."""
    if hasattr(loops, "loops"):
        loops = loops.loops
    items = list(loops.values()) if isinstance(loops, Mapping) else (
        list(loops) if isinstance(loops, list | tuple) else [loops])
    if not items:
        raise ParameterError("loops must hold at least one tuned loop; received none")
    for item in items:
        if not hasattr(item, "bode_data"):
            raise ParameterError("loops must be LoopTuning objects (eha_design.tuning); "
                                 f"received {type(item).__name__}")
    return items


def plot_bode_margins(loops: Any, *, title: str | None = None) -> Figure:
    """Bode plot of each tuned open loop ``C G`` with its gain and phase margins marked.

    One column per loop: magnitude [dB] above phase [deg] against frequency [rad/s]. The gain
    crossover is a dotted vertical line with the phase margin drawn as a bar from -180 deg up
    to the phase there; the phase crossover (if any) has the gain margin drawn as a bar from
    the magnitude up to 0 dB. A sampled loop shows its Nyquist frequency (dash-dot).

    Parameters
    ----------
    loops : CascadeTuning, mapping of name to LoopTuning, or sequence of LoopTuning
    title : str, optional
        Figure title.

    Returns
    -------
    matplotlib.figure.Figure

    Raises
    ------
    ParameterError
        If ``loops`` is empty or holds something other than tuned loops.

    Examples
    --------
    >>> import matplotlib
    >>> matplotlib.use("Agg")
    >>> from eha_design.params import load_model
    >>> from eha_design.tuning import tune_cascade
    >>> from eha_design import plots
    >>> fig = plot_bode_margins(tune_cascade(load_model("wang2021")))
    >>> fig.axes[0].get_ylabel(), fig.axes[3].get_xlabel()
    ('Magnitude [dB]', 'Frequency [rad/s]')
    >>> plots.close(fig)
    """
    items = _as_loops(loops)
    n = len(items)
    fig, axes = plt.subplots(2, n, figsize=(4.2 * n, 6.0), squeeze=False, sharex="col")
    for k, loop in enumerate(items):
        d = loop.bode_data()
        w, mag, ph = d["omega"], d["magnitude_db"], d["phase_deg"]
        am, ap = axes[0, k], axes[1, k]
        am.semilogx(w, mag, color="C0")
        ap.semilogx(w, ph, color="C0")
        am.axhline(0.0, color="k", linewidth=0.8)
        ap.axhline(-180.0, color="k", linewidth=0.8)
        wc, pm = d["crossover_rad_s"], d["phase_margin_deg"]
        if math.isfinite(wc):
            for ax in (am, ap):
                ax.axvline(wc, color="C1", linestyle=":", linewidth=1.0)
            ap.plot([wc, wc], [-180.0, -180.0 + pm], color="C1", linewidth=2.5,
                    label=f"PM {pm:.1f}° at {wc:.4g} rad/s")
        wp, gm = d["phase_crossover_rad_s"], d["gain_margin_db"]
        if math.isfinite(wp) and math.isfinite(gm) and w[0] <= wp <= w[-1]:
            for ax in (am, ap):
                ax.axvline(wp, color="C3", linestyle=":", linewidth=1.0)
            am.plot([wp, wp], [-gm, 0.0], color="C3", linewidth=2.5,
                    label=f"GM {gm:.1f} dB at {wp:.4g} rad/s")
        else:
            am.plot([], [], color="C3", linewidth=2.5, label="GM ∞ (no phase crossover)")
        if math.isfinite(d["nyquist_rad_s"]):
            for ax in (am, ap):
                ax.axvline(d["nyquist_rad_s"], color="0.5", linestyle="-.", linewidth=1.0)
        am.set_title(f"{d['name']} loop")
        am.set_ylabel("Magnitude [dB]")
        ap.set_ylabel("Phase [deg]")
        ap.set_xlabel("Frequency [rad/s]")
        for ax in (am, ap):
            ax.grid(True, which="both", alpha=0.3)
            ax.legend(fontsize="x-small", loc="lower left")
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    return fig


#: Band around the final value a closed-loop step must stay in to count as settled [-].
STEP_SETTLE_BAND = 0.02


def _settled_step(loop) -> tuple[dict, float | None]:
    """The loop's unit-step response long enough to show it settle, and the settling time [s].

    A PI loop's slow zero can leave a tail far longer than 1/bandwidth (the current loop of
    wang2021: a pole at -1.6 rad/s beside a 3386 rad/s bandwidth), so the horizon is 8 time
    constants of the slowest closed-loop pole (e^-8 < 0.04 %); the response is cut at 1.5 x
    the settling time, the last entry into ±STEP_SETTLE_BAND of the DC gain (at least 12 / the
    bandwidth). Continuous loops are sampled on a fine grid over the rise and a coarse one
    after it (both exact: the linear step response at those instants)."""
    import control

    cl = loop.closed_loop
    bw = loop.bandwidth_rad_s if math.isfinite(loop.bandwidth_rad_s) else 1.0
    poles = np.asarray(cl.poles(), dtype=complex)
    discrete = cl.isdtime(strict=True)
    if discrete:
        poles = np.log(np.maximum(np.abs(poles), 1e-300)) / cl.dt  # s-plane equivalents
    rates = -np.real(poles)
    slowest = float(np.min(rates)) if rates.size and np.all(rates > 0) else bw
    horizon = max(min(8.0 / slowest, 1e5 / bw), 12.0 / bw)
    def response(t):
        return np.asarray(control.step_response(cl, T=t).outputs, dtype=float).ravel()

    if discrete:
        t = np.arange(0.0, horizon + cl.dt / 2, cl.dt)[:200_000]
        y = response(t)
    else:  # python-control wants equal spacing: a fine grid for the rise, a coarse one after
        fine, coarse = np.linspace(0.0, 12.0 / bw, 1500), np.linspace(0.0, horizon, 3000)
        t = np.concatenate([fine, coarse[coarse > fine[-1]]])
        y = np.concatenate([response(fine), response(coarse)[coarse > fine[-1]]])
    final = float(np.real(control.dcgain(cl)))
    if not math.isfinite(final):
        final = float(y[-1])
    outside = np.nonzero(np.abs(y - final) > STEP_SETTLE_BAND * max(abs(final), 1e-12))[0]
    settle = float(t[outside[-1] + 1]) if outside.size and outside[-1] + 1 < t.size else None
    end = max(12.0 / bw, 1.5 * settle) if settle is not None else float(t[-1])
    keep = t <= end
    return {"name": loop.name, "time": t[keep], "response": y[keep], "units": loop.units,
            "log_time": bool(end * bw > 300)}, settle


def plot_closed_loop_steps(loops: Any, *, title: str | None = None,
                           durations: Mapping[str, float] | None = None) -> Figure:
    """Unit-step responses of each tuned loop closed alone (python-control, linear).

    One panel per loop: the measured signal per unit of its reference [-] against time [ms]
    (the loops span three decades of bandwidth); a sampled loop is drawn as steps.

    Parameters
    ----------
    loops : CascadeTuning, mapping of name to LoopTuning, or sequence of LoopTuning
    title : str, optional
    durations : mapping of loop name to duration [s], optional
        Default per loop: until it settles within ±2 % (:func:`_settled_step`, marked with a
        dotted line), at least 12 / its bandwidth.

    Returns
    -------
    matplotlib.figure.Figure

    Raises
    ------
    ParameterError
        As :func:`plot_bode_margins`.

    Examples
    --------
    >>> import matplotlib
    >>> matplotlib.use("Agg")
    >>> from eha_design.params import load_model
    >>> from eha_design.tuning import tune_cascade
    >>> from eha_design import plots
    >>> fig = plot_closed_loop_steps(tune_cascade(load_model("wang2021")))
    >>> fig.axes[0].get_xlabel()
    'Time [ms]'
    >>> plots.close(fig)
    """
    items = _as_loops(loops)
    durations = {} if durations is None else dict(durations)
    n = len(items)
    fig, axes = plt.subplots(1, n, figsize=(4.2 * n, 3.4), squeeze=False)
    for k, loop in enumerate(items):
        settle = None
        if loop.name in durations:
            d = loop.step_data(durations[loop.name])
        else:
            d, settle = _settled_step(loop)
        ax = axes[0, k]
        t_ms = 1e3 * d["time"]
        if d.get("log_time"):  # rise and tail differ by decades: a log time axis shows both
            ax.set_xscale("log")
            t_ms, d = t_ms[1:], {**d, "response": d["response"][1:]}
        if loop.closed_loop.isdtime(strict=True):
            ax.step(t_ms, d["response"], where="post", color="C0")
        else:
            ax.plot(t_ms, d["response"], color="C0")
        ax.axhline(1.0, color="k", linestyle="--", linewidth=0.8)
        if settle is not None:
            ax.axvline(1e3 * settle, color="0.5", linestyle=":", linewidth=1.0,
                       label=f"within ±{STEP_SETTLE_BAND:.0%} from {1e3 * settle:.3g} ms")
            ax.legend(loc="lower right", fontsize="x-small")
        ax.set_title(f"{loop.name} loop (bandwidth {loop.bandwidth_rad_s:.4g} rad/s)",
                     fontsize="small")
        ax.set_xlabel("Time [ms]")
        ax.set_ylabel(f"{loop.name} / reference [-]")
        ax.grid(True, alpha=0.4)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    return fig


# ============================================================================ study figures


def plot_lines(x, series: Mapping[str, Any], xlabel: str, ylabel: str,
               title: str | None = None, *, logx: bool = False, marker: str = "o") -> Figure:
    """Several y(x) curves on one axis (sweeps: a metric against a gain), labelled."""
    fig, ax = plt.subplots(figsize=(6.4, 3.8))
    for label, y in series.items():
        ax.plot(x, y, marker=marker, label=label)
    if logx:
        ax.set_xscale("log")
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    if title:
        ax.set_title(title)
    ax.grid(True, alpha=0.3)
    ax.legend()
    fig.tight_layout()
    return fig


def plot_damping_surface(e_m, delta_per_m2, xi, *, title: str | None = None) -> Figure:
    """The damping ratio xi(e, delta) of the DV surface as a filled contour map.

    ``e_m`` [m] on the x axis (shown in mm), ``delta_per_m2`` [1/m^2] on a log y axis,
    ``xi`` of shape (len(delta), len(e)).
    """
    fig, ax = plt.subplots(figsize=(6.4, 4.2))
    cs = ax.contourf(np.asarray(e_m) * 1e3, delta_per_m2, xi, levels=21, cmap="viridis")
    ax.contour(np.asarray(e_m) * 1e3, delta_per_m2, xi, levels=[0.25, 0.5, 0.75],
               colors="w", linewidths=0.8)
    ax.set_yscale("log")
    ax.set_xlabel(_label("error e", "mm"))
    ax.set_ylabel(_label("sensitivity factor δ", "1/m²"))
    fig.colorbar(cs, ax=ax, label="damping ratio ξ")
    if title:
        ax.set_title(title)
    fig.tight_layout()
    return fig


def plot_histogram(values, label: str, *, bounds=(), title: str | None = None,
                   bins: int | str = "auto") -> Figure:
    """Histogram of one quantity over many runs (finite values; the count of the others is
    noted), with spec bounds as vertical lines. ``label`` names it with its unit."""
    v = np.asarray(values, dtype=float)
    ok = v[np.isfinite(v)]
    fig, ax = plt.subplots(figsize=(6.4, 3.8))
    if ok.size:
        ax.hist(ok, bins=bins, color="C0", alpha=0.8)
    for b in bounds:
        ax.axvline(b, color="C3", lw=1.5, ls="--", label=f"spec {b:g}")
    ax.set_xlabel(label)
    ax.set_ylabel("runs")
    note = "" if ok.size == v.size else f" ({v.size - ok.size} not finite, not shown)"
    ax.set_title((title or label) + note)
    if len(bounds):
        ax.legend()
    ax.grid(True, alpha=0.3)
    fig.tight_layout()
    return fig


def plot_heatmaps(x, y, panels: Mapping[str, Any], *, xlabel: str, ylabel: str, zlabel: str,
                  title: str | None = None) -> Figure:
    """One heat map per panel (``{panel title: Z of shape (len(y), len(x))}``) over grid axes
    ``x`` and ``y`` (log axes when the values span more than a decade), each cell annotated,
    one shared colour scale."""
    x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    zs = [np.asarray(z, dtype=float) for z in panels.values()]
    finite = np.concatenate([z[np.isfinite(z)] for z in zs]) if zs else np.array([])
    vmin, vmax = (float(finite.min()), float(finite.max())) if finite.size else (0.0, 1.0)
    n = len(zs)
    fig, axs = plt.subplots(1, n, figsize=(4.6 * n + 1.2, 4.0), squeeze=False)

    def edges(v):
        logv = v.size > 1 and v.min() > 0 and v.max() / v.min() > 10
        w = np.log10(v) if logv else v
        if w.size == 1:
            e = np.array([w[0] - 0.5, w[0] + 0.5])
        else:
            mid = (w[1:] + w[:-1]) / 2
            e = np.concatenate([[w[0] - (mid[0] - w[0])], mid, [w[-1] + (w[-1] - mid[-1])]])
        return (10**e if logv else e), logv

    xe, logx = edges(x)
    ye, logy = edges(y)
    mesh = None
    for ax, (name, z) in zip(axs[0], panels.items(), strict=True):
        mesh = ax.pcolormesh(xe, ye, z, vmin=vmin, vmax=vmax, cmap="viridis", shading="flat")
        for i, yv in enumerate(y):
            for j, xv in enumerate(x):
                if np.isfinite(z[i, j]):
                    ax.text(xv, yv, f"{z[i, j]:.3g}", ha="center", va="center", fontsize=7,
                            color="w" if z[i, j] < (vmin + vmax) / 2 else "k")
        if logx:
            ax.set_xscale("log")
        if logy:
            ax.set_yscale("log")
        ax.set_xlabel(xlabel)
        ax.set_ylabel(ylabel)
        if name:
            ax.set_title(name)
    fig.colorbar(mesh, ax=list(axs[0]), label=zlabel)
    if title:
        fig.suptitle(title)
    return fig


# ============================================================================ output


def save(fig: Figure, path: str | os.PathLike, *, dpi: int = 150) -> Path:
    """Write ``fig`` to ``path`` (PNG at 150 dpi unless the suffix says otherwise) and close it.

    Parent folders are created. Returns the path written.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=dpi, format=path.suffix[1:] or "png", bbox_inches="tight")
    plt.close(fig)
    return path
