"""Would a chamber-pressure sensor help the cascade law reject a load step? The linear loop says.

The cascade law's Kalman filter measures position (through the feedback filter), motor speed
and current (``controller.cascade_design``). This script adds a fourth measurement, the
pressure difference ``dp`` [Pa], with a stated noise (fractions of ``ratings.pressure``), and
closes the same linear sampled loop as ``cascade_design.loop_analysis`` (exact ZOH of plant,
inner loops and filter; limits inactive) around the *same law*:

- the law's map from the estimate, ``u = L_x x_hat + L_u u_prev``, is recovered from the
  controller's exact Jacobians (``du/dx_prev = L_x (I - M C) Phi``; the check
  ``L_x M = du/dy`` is printed), so the law is the default design's, unchanged;
- the Kalman gain is redesigned with the extra row of ``C`` and ``R``, with the design's own
  process noise ``Q``, and with ``Q``'s disturbance weights scaled by ``--weights`` (faster
  disturbance estimates).

Printed: the peak deviation after a load step of ``--step`` of the model's load [mm], Ms and
the spectral radius of the loop, for three measurements (the default filter and its faster
variants) and with the pressure sensor. The first row (weight 1, three measurements) equals
``loop_analysis(plant, model, design).load_deviation`` (printed beside it as a check).

    python benchmarks/bench_pressure_sensor.py [MODEL] [--plant cylinder.leakage=2]
        [--sigma 0.01,0.001] [--weights 1,3,10,30,100] [--step 0.6]

The last line::

    model=NAME plant=SPEC default_mm=X best_3meas_mm=X best_pressure_mm=X
"""

from __future__ import annotations

import argparse
import dataclasses as dc
import math

import numpy as np
from bench_cascade_grid import scaled_plant

from eha_design.controller import cascade_design as cd
from eha_design.controller import laws
from eha_design.controller.cascade_law import KALMAN_IDX, NK
from eha_design.model.params import load_model
from eha_design.tuning.resolve import design_for

#: The disturbance states of the Kalman filter (their process-noise weight is scaled).
DISTURBANCES = ("force", "flow", "command_offset")


def law_map(model, design):
    """``(L_x, L_u, kalman, cascade model)`` of the design's DV-SMC cascade law, with the
    relative error of ``L_x M`` against ``du/dy``."""
    kb, block = design.cascade, design.dvsmc
    cm = cd.cascade_model(model, design)
    data = cd.cascade_data(model, design, "dvsmc")
    gains = [getattr(block, str(s)) for s in laws.GAINS["dvsmc"]]
    J = cd._loop_jacobian("dvsmc", block.reaching, kb.horizon, design.sample_time, cm.filtered)
    Ju = np.asarray(J(np.zeros(3), np.zeros(NK), 0.0, 1e-9 * model.cylinder.stroke, data, gains,
                      kb.move_weight, design.speed_loop.kp)[0], dtype=float)
    uy, ux, uu = Ju[0, :3], Ju[0, 3:3 + NK], Ju[0, -1]
    kal = cd._kalman_cached(model, cm, kb)
    imc = np.eye(NK) - kal.M @ cm.C
    Lx = np.linalg.solve((imc @ cm.Phi).T, ux)
    Lu = uu - Lx @ imc @ cm.Gamma
    err = float(np.max(np.abs(Lx @ kal.M - uy)) / np.max(np.abs(uy)))
    return Lx, Lu, kal, cm, err


def closed_loop(cm_ctrl, cm_plant, Lx, Lu, M, C, Cp, n_freq: int = 400):
    """Peak |x| after a unit force step [m/N], Ms and the spectral radius of the loop of
    ``loop_analysis`` with the Kalman gain ``M`` on measurements ``C`` (plant side ``Cp``)."""
    kxp = (np.eye(NK) - M @ C) @ cm_ctrl.Phi
    kup = (np.eye(NK) - M @ C) @ cm_ctrl.Gamma
    # the controller as loop_analysis linearises it: u = L_x x_hat + L_u u_prev with
    # x_hat = M y + kxp x_hat_prev + kup u_prev
    A, B, Cu = cd.loop_matrices(cm_plant, Cp, Lx @ M, Lx @ kxp, Lx @ kup + Lu, M, kxp, kup)
    n = A.shape[0]
    z = np.zeros(n)
    z[KALMAN_IDX["force"]] = 1.0
    load = 0.0
    for _ in range(400):
        z = A @ z
        load = max(load, abs(z[KALMAN_IDX["x"]]))
    ev = np.linalg.eigvals(A)
    ev = ev[np.abs(ev - 1.0) > 1e-9]  # the plant's constant disturbances
    ms = max(abs(1.0 + Cu @ np.linalg.solve(np.exp(1j * w) * np.eye(n) - A, B))
             for w in np.linspace(1e-3, math.pi, n_freq))
    return load, float(ms), float(np.max(np.abs(ev)))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("model", nargs="?", default="wang2021")
    ap.add_argument("--plant", default="", metavar="KEY=FACTOR[,...]",
                    help="the plant's parameter factors (the controller keeps the model)")
    ap.add_argument("--sigma", default="0.01,0.001",
                    help="pressure noise, fractions of ratings.pressure (default 0.01,0.001)")
    ap.add_argument("--weights", default="1,3,10,30,100",
                    help="factors on the disturbance process noise (default 1,3,10,30,100)")
    ap.add_argument("--step", type=float, default=0.6,
                    help="load step as a fraction of the model's load [-] (default 0.6)")
    a = ap.parse_args(argv)
    model = load_model(a.model)
    plant = scaled_plant(model, a.plant)
    design = design_for(model)
    dF = a.step * model.load.force
    Lx, Lu, kal, cm, err = law_map(model, design)
    cm_p = cd.cascade_model(plant, design)
    ref = dF * cd.loop_analysis(plant, model, design).load_deviation
    s = cd._scales(model)
    w0 = np.full(NK, 1e-4)  # kalman_design's plant_noise on the drive states
    for name in DISTURBANCES:
        w0[KALMAN_IDX[name]] = kal.disturbance_weight
    Q0 = np.diag((w0 * s) ** 2)
    if not np.allclose(cd._kalman(cm, Q0, kal.R)[0], kal.M, rtol=1e-9, atol=0):
        raise SystemExit("the rebuilt process noise does not give the design's Kalman gain")
    ip = KALMAN_IDX["dp"]
    C4 = np.vstack([cm.C, np.eye(NK)[ip]])
    Cp4 = np.vstack([cm_p.C, np.eye(NK)[ip]])
    sigmas = [float(v) for v in a.sigma.split(",")]
    print(f"# {model.name}{'; plant: ' + a.plant if a.plant else ''}: load step {dF:g} N; "
          f"law map check |L_x M - du/dy| / |du/dy| = {err:.1e}; loop_analysis: "
          f"{ref * 1e3:.4g} mm")
    print(f"{'weight x':>9} | {'3 meas: load mm  Ms   rho':>26} | "
          + " | ".join(f"{'+dp ' + format(100 * sg, 'g') + ' %: load mm  Ms   rho':>30}"
                       for sg in sigmas))
    best3, bestp, default = math.inf, math.inf, math.nan
    for fw in (float(v) for v in a.weights.split(",")):
        w = w0.copy()
        for name in DISTURBANCES:
            w[KALMAN_IDX[name]] *= fw
        Q = np.diag((w * s) ** 2)
        M3, _ = cd._kalman(cm, Q, kal.R)
        l3, ms3, r3 = closed_loop(cm, cm_p, Lx, Lu, M3, cm.C, cm_p.C)
        if fw == 1.0:
            default = l3 * dF
        row = [f"{fw:>9g} | {l3 * dF * 1e3:>15.4g} {ms3:5.2f} {r3:5.3f}"]
        best3 = min(best3, l3 * dF) if r3 < 1 and ms3 <= cd_ms_limit() else best3
        for sg in sigmas:
            R4 = np.diag(np.r_[np.diag(kal.R), (sg * model.ratings.pressure) ** 2])
            M4, _ = cd._kalman(dc.replace(cm, C=C4), Q, R4)
            l4, ms4, r4 = closed_loop(cm, cm_p, Lx, Lu, M4, C4, Cp4)
            row.append(f"{l4 * dF * 1e3:>19.4g} {ms4:5.2f} {r4:5.3f}")
            bestp = min(bestp, l4 * dF) if r4 < 1 and ms4 <= cd_ms_limit() else bestp
        print(" | ".join(row))
    print(f"model={model.name} plant={a.plant or 'nominal'} default_mm={default * 1e3:.4g} "
          f"best_3meas_mm={best3 * 1e3:.4g} best_pressure_mm={bestp * 1e3:.4g}")
    return 0


def cd_ms_limit() -> float:
    """The Ms a loop may have to count as a candidate: the default design's target."""
    from eha_design.tuning.defaults import CASCADE_MS_TARGET

    return CASCADE_MS_TARGET


if __name__ == "__main__":
    raise SystemExit(main())
