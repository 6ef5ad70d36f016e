"""The default PID baseline: the 2-DOF position PI (eha_design.tuning.pid.tune_pi_2dof).

Truths used: the hand derivation on an integrating plant K/s (where the dominant poles meet,
the setpoint weight that cancels one of them); the phase margin measured two ways (python-
control's stability_margins on a loop assembled here with control.interconnect, and the
crossing of |L| = 1 found here with numpy); the linear discrete closed loop (python-control
step response) against the nonlinear simulator for a small step; and, under saturation, the
definition of overshoot against the same gains with the speed-limit-only anti-windup and the
paper's 1-DOF PI, which do overshoot.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import control
import numpy as np
import pytest

from eha_design.design import PIDGains
from eha_design.errors import DesignError
from eha_design.params import load_model
from eha_design.simulate import simulate
from eha_design.tuning import (
    CascadeTargets,
    LoopTarget,
    design_from_tuning,
    loop_margins,
    tune_cascade,
)
from eha_design.tuning.defaults import default_design, default_targets, paper_design
from eha_design.tuning.pid import tune_pi_2dof


def test_2dof_pi_on_an_integrator_is_the_hand_derivation():
    # K/s with PI kp (1 + (wc/N)/s), |C G(j wc)| = 1: kp = wc / (K sqrt(1 + 1/N^2)); the closed
    # loop s^2 + kp K s + ki K has a double root where (kp K)^2 = 4 ki K, i.e.
    # N^4 - 16 N^2 - 16 = 0; b = ki / (kp p1) with p1 = kp K / 2 is then 2 wc / (N kp K) = 1/2.
    k, wc = 3.0, 10.0
    g = tune_pi_2dof(control.tf([k], [1.0, 0.0]), wc)
    n_star = math.sqrt(8.0 + math.sqrt(80.0))
    # N is bisected to 1e-6 relative on the real-pole side of the boundary
    assert wc * g.kp / g.ki == pytest.approx(n_star, rel=1e-5)
    assert g.kp == pytest.approx(wc / (k * math.sqrt(1 + 1 / n_star**2)), rel=1e-5)
    # within 1e-6 of the double root the two real poles are split by ~sqrt(1e-6): b to 1e-2
    assert g.setpoint_weight == pytest.approx(0.5, rel=1e-2)
    assert g.anti_windup == "drive"
    # the tuner's closed loop is the 2-DOF transfer K (b kp s + ki) / (s^2 + kp K s + ki K)
    m = loop_margins(control.tf([k], [1.0, 0.0]), g)
    expected = control.tf([k * g.setpoint_weight * g.kp, k * g.ki], [1.0, k * g.kp, k * g.ki])
    w = np.geomspace(0.1, 1e3, 30)
    np.testing.assert_allclose(m["closed_loop"](1j * w), expected(1j * w), rtol=1e-9)
    # ... and, the zero cancelling one pole, the first-order (kp K/2)/(s + kp K/2) (to the
    # pole split above)
    first = control.tf([k * g.kp / 2], [1.0, k * g.kp / 2])
    np.testing.assert_allclose(np.abs(m["closed_loop"](1j * w)), np.abs(first(1j * w)),
                               rtol=1e-2)


def _position_loop_two_ways(model, t):
    """(crossover [rad/s], PM [deg]) of the position loop by control.stability_margins on a
    loop assembled with control.interconnect, and by numpy bisection of |L| = 1."""
    from test_tuning import _interconnect_cascade  # the drive loops by control.interconnect

    cur, spd, pos = (t.loops[k].gains for k in ("current", "speed", "position"))
    outer = _interconnect_cascade(model, cur, spd)[1][1, 0]
    ts, wf = t.targets.position.sample_time, 2 * math.pi * t.targets.feedback_filter_hz
    filt = control.tf([wf**2], [1, math.sqrt(2) * wf, wf**2])
    g_x = control.sample_system(control.ss(filt) * outer, ts, method="zoh")
    z = control.tf([1, 0], [1], ts)
    loop = (pos.kp + pos.ki * ts / (z - 1)) * g_x
    _, pm, _, _, wgc, _ = control.stability_margins(loop, method="frd")

    def mag(w):
        return abs(complex(loop(np.exp(1j * w * ts)))) - 1.0

    lo, hi = 0.2 * wgc, 5.0 * wgc  # |L| falls through 1 once in this band (checked below)
    assert mag(lo) > 0 > mag(hi)
    for _ in range(60):
        mid = math.sqrt(lo * hi)
        lo, hi = (mid, hi) if mag(mid) > 0 else (lo, mid)
    w2 = math.sqrt(lo * hi)
    # the phase unwrapped from low frequency, where PI x integrator sits near -180 deg
    ws = np.geomspace(1e-3 * w2, w2, 4000)
    ph = np.unwrap(np.angle([complex(loop(np.exp(1j * w * ts))) for w in ws]))
    pm2 = 180.0 + math.degrees(ph[-1]) + 360.0 * round((-180.0 - math.degrees(ph[0])) / 360.0)
    return (wgc, pm), (w2, pm2)


@pytest.mark.parametrize("name", ["wang2021", "industrial_press_100kn"])
def test_default_position_loop_margin_measured_two_ways(name):
    model = load_model(name)
    t = tune_cascade(model, default_targets(model), adapt=True)
    lp = t.loops["position"]
    assert lp.target.structure == "pi2dof"
    (w1, pm1), (w2, pm2) = _position_loop_two_ways(model, t)
    # stability_margins' "frd" interpolation and the bisection agree to ~1e-8 (measured);
    # the tolerances of tests/test_tuning.py (1e-4 relative, 0.01 deg)
    np.testing.assert_allclose([w1, w2], lp.crossover_rad_s, rtol=1e-4)
    np.testing.assert_allclose([pm1, pm2], lp.phase_margin_deg, atol=0.01)
    # the PM follows from the integral zero and is at least the stated minimum
    assert lp.phase_margin_deg >= lp.target.phase_margin_deg - 1.0


def test_2dof_closed_loop_matches_the_simulator_small_step(model):
    # The simulator (nonlinear plant, RK4 substeps, limits, anti-windup, setpoint weight in the
    # graph) for a 0.5 mm step from the holding point must follow the linear discrete 2-DOF
    # closed loop (python-control) at every sample: no limit is reached, so the difference is
    # the RK4 error (measured 2e-7 of the step, as for the 1-DOF PI in tests/test_tuning.py).
    t = tune_cascade(model, CascadeTargets(position=LoopTarget(
        20.0, 50.0, structure="pi2dof", sample_time=0.005)))
    lp = t.loops["position"]
    assert 0.3 < lp.gains.setpoint_weight < 0.9  # a real 2-DOF loop, not b = 1 or b = 0
    step = 5e-4
    res = simulate(model, "pid", step, 0.5, design_from_tuning(model, t), backend="casadi")
    assert not any(res.flags[f].any() for f in ("current_limited", "speed_limited",
                                                "voltage_saturated"))
    lin = control.step_response(lp.closed_loop, T=res.time)
    np.testing.assert_allclose(np.asarray(res.outputs["x_meas"]), step * np.ravel(lin.outputs),
                               rtol=0, atol=1e-5 * step)
    # the linear 2-DOF step does not overshoot (the zero on the slowest pole)
    assert np.max(np.ravel(lin.outputs)) <= 1.0 + 1e-4


def _overshoot_pct(res, target):
    return 100.0 * max(0.0, float(np.max(res.x)) - target) / target


def test_default_pid_does_not_overshoot_a_speed_limited_step(model):
    # 50 mm on wang2021: u* at the speed limit and the current at its limit; the default 2-DOF
    # PI must not overshoot (<= 0.05 %, a tenth of the benchmark's 0.5 %) and must settle,
    # where the paper's 1-DOF PI on the same drive loops overshoots (1.3 %, measured).
    step, dur = 0.05, 2.0
    res = simulate(model, "pid", step, dur, default_design(model), backend="casadi")
    assert res.flags["speed_limited"].any() and res.flags["current_limited"].any()
    assert _overshoot_pct(res, step) <= 0.05
    assert abs(res.x[-1] - step) <= 1e-3 * step
    paper = simulate(model, "pid", step, dur, paper_design(model), backend="casadi")
    assert _overshoot_pct(paper, step) > 1.0


def test_drive_anti_windup_prevents_the_overshoot_at_the_current_limit():
    # compact_eha 9 mm (15 % of the stroke): the current reference reaches its limit but u* not
    # its speed limit; freezing the integral only at the speed limit lets it wind up through
    # the saturated drive (13 % overshoot, measured), freezing it also at the drive limits not.
    m = load_model("compact_eha")
    d = default_design(m)
    step, dur = 0.15 * m.cylinder.stroke, 0.8
    res = simulate(m, "pid", step, dur, d, backend="casadi")
    assert res.flags["current_limited"].any()
    assert _overshoot_pct(res, step) <= 0.05
    out = d.replace(position_loop=dataclasses.replace(d.position_loop, anti_windup="output"))
    assert _overshoot_pct(simulate(m, "pid", step, dur, out, backend="casadi"), step) > 5.0


def test_rest_with_setpoint_weight_holds_position(model):
    # with b < 1 the integral holds kp (1 - b) x0 + omega_hold at rest (sim.run.initial_state):
    # holding 50 mm under the load must not move the piston (RK4 of an equilibrium: < 1 nm)
    d = default_design(model)
    assert d.position_loop.setpoint_weight < 1
    res = simulate(model, "pid", 0.05, 0.3, d, x0=0.05, backend="casadi")
    assert np.max(np.abs(res.x - 0.05)) < 1e-9


def test_paper_design_keeps_the_papers_1dof_pi(model):
    # the reproduction study runs the 1-DOF PI at PM 70 deg as before; the default design the
    # 2-DOF one, on the same drive loops
    p, d = paper_design(model), default_design(model)
    assert p.position_loop.setpoint_weight == 1.0 and p.position_loop.anti_windup == "output"
    t = tune_cascade(model, default_targets(model, position="paper"), adapt=True)
    assert p.position_loop == t.loops["position"].gains
    assert t.loops["position"].phase_margin_deg == pytest.approx(70.0, abs=0.01)
    assert d.position_loop.setpoint_weight < 1 and d.position_loop.anti_windup == "drive"
    assert (p.speed_loop, p.current_loop) == (d.speed_loop, d.current_loop)


@pytest.mark.parametrize("kwargs, match", [
    ({"kp": 1.0, "ki": 1.0, "setpoint_weight": 1.5}, r"setpoint_weight must lie in \[0, 1\]"),
    ({"kp": 1.0, "ki": 0.0, "setpoint_weight": 0.5}, "needs integral action"),
    ({"kp": 1.0, "anti_windup": "clamp"}, r"anti_windup must be one of \('output', 'drive'\)"),
])
def test_bad_2dof_fields_are_named(kwargs, match):
    with pytest.raises(DesignError, match=match):
        PIDGains(**kwargs)


def test_2dof_target_errors_name_the_problem():
    with pytest.raises(DesignError, match="integral_ratio must lie in"):
        tune_pi_2dof(control.tf([1.0], [1.0, 0.0]), 10.0, integral_ratio=0.5)
    with pytest.raises(DesignError, match="Nyquist"):
        tune_pi_2dof(control.tf([1.0], [1.0, 0.0], 0.01), 400.0)
    with pytest.raises(DesignError, match="default_targets: position must be one of"):
        default_targets(load_model("wang2021"), position="pid")


def test_sensitivity_peak_is_the_dense_grid_maximum():
    # A lightly damped loop L = wn^2 / (s (s + 2 zeta wn)): the truth is a 2e6-point grid
    # (spacing 8e-6 relative); the routine's 2000-point log grid plus two local grids must
    # find the same peak within 1e-6 relative (|S| is flat to second order at its maximum).
    from eha_design.tuning.pid import sensitivity_peak

    for zeta, wn in ((0.1, 1.0), (0.02, 35.0)):
        L = control.tf([wn**2], [1.0, 2 * zeta * wn, 0.0])
        w = np.geomspace(1e-4 * wn, 1e3 * wn, 2_000_000)
        S = np.abs(1 / (1 + L(1j * w)))
        ms, w_ms = sensitivity_peak(L)
        assert ms == pytest.approx(S.max(), rel=1e-6)
        assert w_ms == pytest.approx(w[S.argmax()], rel=1e-3)


CRANE = Path(__file__).parent / "data" / "crane_boom_eha.toml"


def test_the_default_position_loop_is_relaxed_until_the_check_passes_its_ms():
    """A crane EHA (tests/data/crane_boom_eha.toml: 8 t, 1.8 m, hydraulic mode 40 rad/s with
    damping 0.081). Its default position target, 8.59 rad/s, gave no 2-DOF PI with a real
    slowest pole, and that error was not relaxed: no default design at all (every command
    exited 2). Relaxed to 6.01 rad/s, the PI keeps PM 72 deg yet the loop's sensitivity peak
    is 4.37 at 35.9 rad/s, on the hydraulic mode, and `eha-design check` failed it. The truth
    here is the check's own Ms row (its linearisation of the sampled closed loop)."""
    from eha_design.verify.closed_loop import closed_loop_checks

    model = load_model(CRANE)
    targets = default_targets(model)
    with pytest.raises(DesignError, match="no integral ratio"):
        tune_cascade(model, targets)  # the target itself is infeasible
    notes = tune_cascade(model, targets, adapt=True).loops["position"].notes
    assert any("no integral ratio" in n for n in notes)
    assert any("sensitivity peak is Ms = 4.37" in n for n in notes), notes
    rows, _ = closed_loop_checks(model, default_design(model), ("pid",), runs=False)
    (ms,) = [r for r in rows if "input sensitivity peak" in r.name]
    # re-tuned to 0.95 of the limit, within the bisection's 3.7 % in crossover
    assert ms.passed and 1.7 < ms.value <= 2.0, (ms.value, notes)
