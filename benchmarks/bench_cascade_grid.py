"""The default cascade design's grid on a model: Ms, delay margin, overshoot and load rejection.

For each prediction horizon N of ``tuning.defaults.CASCADE_HORIZONS``, each move weight lambda of
``CASCADE_MOVE_WEIGHTS`` and each disturbance factor kd (default: the grid
``CASCADE_DISTURBANCE_FACTORS``), the linear sampled loop of
``controller.cascade_design.loop_analysis`` on the model (exact ZOH plant, inner loops, filter,
Kalman, DV-SMC law): ``Ms / delay margin [samples] / linear step overshoot [%] / peak deviation
after a force step of 10 % of the rated force [um] / linear step settling (1 % band) [ms]``;
``U`` marks an unstable loop, ``R`` a robust cell (stable, overshoot <=
``CASCADE_LINEAR_OVERSHOOT``, Ms <= ``CASCADE_MS_TARGET``, delay margin >=
``CASCADE_DELAY_MARGIN_TARGET``), ``*`` the cell the default design took. With
``--graph``, the whole-graph linearisation of ``eha-design check`` adds its Ms and delay margin
(the second route; slower). ``--wn`` repeats the grid for factors of the default surface
bandwidth (``phi`` and ``epsilon`` follow it by the default's rules); ``--plant`` evaluates
every cell on a plant that differs from the controller's model (parameter factors, e.g.
``cylinder.leakage=2``: the controller keeps its model, every column is the plant's).

    python benchmarks/bench_cascade_grid.py [MODEL] [--kd 1,1.5,2] [--wn 1,1.3] [--graph]
        [--plant cylinder.leakage=2[,load.mass=1.5]]

The last line::

    model=NAME picked_horizon=N picked_lambda=X picked_kd=X picked_ms=X picked_dm=X robust=N
"""

from __future__ import annotations

import argparse
import dataclasses as dc

from eha_design.controller.cascade_design import loop_analysis
from eha_design.model.params import load_model
from eha_design.tuning import defaults
from eha_design.tuning.resolve import design_for


def trial_design(design, horizon: int, lam: float, kd: float):
    """``design`` with the horizon, the move weight ``lam`` and the disturbance rate
    ``kd * omega_n``."""
    return design.replace(cascade=dc.replace(design.cascade, horizon=horizon, move_weight=lam,
                                             disturbance_rate=kd * design.dvsmc.omega_n))


def faster_surface(design, model, factor: float):
    """``design`` with its surface bandwidth times ``factor`` [-] and the boundary layer and
    reaching rate of :func:`eha_design.tuning.defaults.default_cascade_gains`
    (``phi = omega_n^2 0.25 stroke``, ``epsilon = 3 omega_n phi``)."""
    if factor == 1.0:
        return design
    wn = factor * design.dvsmc.omega_n
    phi = wn**2 * 0.25 * model.cylinder.stroke
    g = {"omega_n": wn, "phi": phi, "epsilon": 3.0 * wn * phi}
    return design.replace(dvsmc=dc.replace(design.dvsmc, **g), smc=dc.replace(design.smc, **g))


def scaled_plant(model, spec: str):
    """``model`` with parameters multiplied by factors, ``"cylinder.leakage=2,load.mass=1.5"``."""
    if not spec:
        return model
    vals = {}
    for item in spec.split(","):
        key, _, factor = item.partition("=")
        vals[key.strip()] = model.value(key.strip()) * float(factor)
    return model.with_values(vals, name=f"{model.name} variant")


def robust(la) -> bool:
    """The default design's robustness class (:func:`defaults.robustness`)."""
    return defaults.robustness(la)["robust"]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("model", nargs="?", default="wang2021")
    ap.add_argument("--kd", default=",".join(f"{k:g}" for k in
                                             defaults.CASCADE_DISTURBANCE_FACTORS))
    ap.add_argument("--wn", default="1", help="factors of the default omega_n (default 1)")
    ap.add_argument("--plant", default="", metavar="KEY=FACTOR[,...]",
                    help="evaluate on a plant with these parameter factors")
    ap.add_argument("--graph", action="store_true")
    a = ap.parse_args(argv)
    model = load_model(a.model)
    plant = scaled_plant(model, a.plant)
    base = design_for(model)
    kds = [float(k) for k in a.kd.split(",")]
    kb = base.cascade
    # kd to 3 digits: the design stores the rate rounded (tuning.defaults._round)
    picked = (1.0, kb.horizon, kb.move_weight,
              round(kb.disturbance_rate / base.dvsmc.omega_n, 3))
    force = 0.1 * model.ratings.force
    n_robust, pick = 0, None
    for factor in (float(f) for f in a.wn.split(",")):
        design = faster_surface(base, model, factor)
        print(f"# {model.name}: omega_n = {design.dvsmc.omega_n:g} rad/s"
              + (f" ({factor:g} x the default)" if factor != 1 else "")
              + (f"; plant: {a.plant}" if a.plant else "")
              + "; cells: Ms / delay margin [samples] / linear step overshoot [%] / peak "
              f"deviation after a {force:g} N force step [um] / linear step settling [ms]"
              + (" | graph Ms, delay margin [samples]" if a.graph else ""))
        print("| N | lambda | " + " | ".join(f"kd = {k:g}" for k in kds) + " |")
        print("|---|---|" + "---|" * len(kds))
        n_robust, pick = _grid(a, model, plant, design, factor, kds, picked, force, n_robust,
                               pick)
    ms, dm = (pick.ms, pick.delay_margin_samples) if pick else (float("nan"),) * 2
    print(f"model={model.name} picked_horizon={picked[1]} picked_lambda={picked[2]:g} "
          f"picked_kd={picked[3]:g} picked_ms={ms:.4g} picked_dm={dm:.4g} robust={n_robust}")
    return 0


def _grid(a, model, plant, design, factor, kds, picked, force, n_robust, pick):
    """One table of cells; returns the running count of robust cells and the picked loop."""
    for horizon in defaults.CASCADE_HORIZONS:
        for lam in defaults.CASCADE_MOVE_WEIGHTS:
            cells = []
            for kd in kds:
                d = trial_design(design, horizon, lam, kd)
                la = loop_analysis(plant, model, d, "dvsmc")
                mark = "*" if (factor, horizon, lam, round(kd, 3)) == picked else ""
                ok = robust(la)
                n_robust += ok
                cell = (f"{mark}{la.ms:.3f} / {la.delay_margin_samples:.2f} / "
                        f"{100 * la.step_overshoot:.2g} / {1e6 * force * la.load_deviation:.3g} / "
                        f"{1e3 * la.step_settling_s:.0f}"
                        + (" U" if la.spectral_radius >= 1 else "") + (" R" if ok else ""))
                if a.graph:
                    from eha_design.verify import closed_loop as cl

                    mg = cl.loop_margins(cl.linearise_loop(plant, d, "dvsmc",
                                                           controller_model=model))
                    cell += f" | {mg.ms:.3f}, {mg.delay_margin_samples:.2f}"
                cells.append(cell)
                if mark:
                    pick = la
            print(f"| {horizon} | {lam:g} | " + " | ".join(cells) + " |")
    return n_robust, pick


if __name__ == "__main__":
    raise SystemExit(main())
