"""The default design of a model reaches every step: a regression guard on the whole flow.

Truth: the step targets themselves. Each model's 5/15/50 %-of-stroke steps under its own load
(200 Hz, 40 Hz filter, 2.5 s) must end within 20 um of the target with a finite settling time,
and DV-SMC must not overshoot more than the classical SMC with the paper's xi = 0.707 (the
default SMC has xi = 1, the DV surface's value at e = 0; far from the target the DV surface is
less damped, xi_min = 0.7, by design). 20 um was the bound of the paper laws' residual creep
(ESO slow pole, 9.6 um measured); the default cascade law ends within 1e-14 m (measured), so
the bound is loose for it: a failed design misses by mm.
"""

import dataclasses
import re
from pathlib import Path

import pytest

import eha_design
from eha_design.design import design_for
from eha_design.errors import DesignError
from eha_design.params import load_model
from eha_design.simulate import simulate


@pytest.mark.parametrize("name", ["wang2021", "compact_eha"])
def test_default_design_reaches_every_step(name):
    model = load_model(name)
    design = design_for(model)
    for frac in (0.05, 0.15, 0.5):
        step = frac * model.cylinder.stroke
        m = {c: simulate(model, c, step, duration=2.5, design=design) for c in ("smc", "dvsmc")}
        for c, res in m.items():
            assert abs(res.x[-1] - step) < 20e-6, (name, c, step, res.x[-1])
            assert res.metrics().settling_time_s < 2.5, (name, c, step)
        paper_smc = design.replace(smc=dataclasses.replace(design.smc, xi=0.707))
        smc707 = simulate(model, "smc", step, duration=2.5, design=paper_smc)
        assert m["dvsmc"].metrics().overshoot_m <= smc707.metrics().overshoot_m + 1e-6


def test_fast_hydraulics_get_a_slowed_controller_model():
    # (the paper laws only: the cascade law models the sampled plant exactly)
    # compact_eha's hydraulic mode (778 rad/s) is above Nyquist at 200 Hz (628 rad/s).
    assert design_for(load_model("compact_eha")).controller_time_scale < 1.0
    assert design_for(load_model("wang2021")).controller_time_scale == 1.0


def test_default_cascade_design_meets_the_wang2021_goals(model):
    """The issue-10 goals on wang2021 at 200 Hz with the 40 Hz filter (truth: the step target,
    the held position, and the PID baseline on the same load step): DV-SMC settles the 50 mm
    step (last entry into ±1 %) within 0.4 s with at most 0.5 % overshoot; a 5 -> 8 kN load
    step while holding 50 mm moves the piston less than the PID baseline does (measured 2.00
    against 2.34 mm for the 2-DOF PID baseline, ``python benchmarks/bench_robustness.py
    wang2021 --controllers dvsmc,pid``; the 0.34 mm between them is far above the
    integrator's 1 um) and is recovered (deviation below 5 % of its peak) within 0.5 s."""
    import numpy as np

    from eha_design.sim.references import Step

    design = design_for(model)
    assert design.law == "cascade"
    res = simulate(model, "dvsmc", 0.05, duration=1.0, design=design)
    m = res.metrics()
    assert m.settling_time_s <= 0.4 and m.overshoot_m <= 0.005 * 0.05
    k0 = int(0.3 / design.sample_time)
    dev = {}
    for c in ("dvsmc", "pid"):
        r = simulate(model, c, 0.05, duration=1.0, design=design, x0=0.05,
                     load=Step(8000.0, 0.3, 5000.0))
        dev[c] = np.abs(r.x - 0.05)[k0:]
    assert dev["dvsmc"].max() < dev["pid"].max()
    late = np.flatnonzero(dev["dvsmc"] > 0.05 * dev["dvsmc"].max())
    assert late[-1] * design.sample_time <= 0.5


#: A model nothing had been tuned on, whose motor inertia dominates (tests/data): its default
#: SMC / DV-SMC overshot every step by 2.4-4.8 % until the two fixes the tests below pin.
HEAVY_PRESS = Path(__file__).parent / "data" / "large_slow_press.toml"


def test_the_critically_damped_surface_peaks_at_omega_n_v_over_e():
    """The derivation behind the braking bound of the default omega_n, against a numerical
    integration: ``e'' + 2 w e' + w^2 e = 0`` entered at ``e = 2 v / w, e' = -v`` (where the
    surface meets motion at speed ``v``) decelerates at most ``w v / e``. Tolerance 1e-6
    relative: the integrator's (rtol 1e-10) and the sampled maximum's (grid 1e-4 / w)."""
    import math

    import numpy as np
    from scipy.integrate import solve_ivp

    for w, v in ((15.8, 0.12), (48.1, 0.3)):
        sol = solve_ivp(lambda t, y, w=w: [y[1], -2 * w * y[1] - w * w * y[0]], (0, 10 / w),
                        [2 * v / w, -v], t_eval=np.linspace(0, 10 / w, 100_001), rtol=1e-10,
                        atol=1e-14)
        decel = -(2 * w * sol.y[1] + w * w * sol.y[0])  # e'' (the motion is at -v)
        assert decel.max() == pytest.approx(w * v / math.e, rel=1e-6)
        assert sol.t[decel.argmax()] == pytest.approx(1 / w, rel=1e-3)


HIGH_INERTIA = Path(__file__).parent / "data" / "high_inertia_current_limited_eha.toml"


@pytest.mark.parametrize("name", ["wang2021", "compact_eha", "industrial_press_100kn",
                                  str(HEAVY_PRESS), str(HIGH_INERTIA)])
def test_the_surface_never_asks_more_deceleration_than_the_current_gives(name):
    """The default omega_n keeps the peak deceleration ``omega_n v / e`` of its surface, at the
    fastest speed the law may travel (the bus's, or the law's speed limit), within what the
    current limit gives; on the shipped models the bound does not bind, on the heavy press it
    sets omega_n (truth: the derivation tested above, and the other bounds, which give the
    press 28.55 rad/s). On the high-inertia EHA the law's speed limit holds it instead, and
    omega_n is the quarter-stroke step's optimum ``sqrt(c k / s)`` (8.29 rad/s, above
    ``k / v_travel`` = 3.87 rad/s: ``tuning.defaults.braking_tradeoff``)."""
    import math

    from eha_design.tuning.defaults import (
        SURFACE_SETTLING_PRODUCT,
        braking_acceleration,
        travel_speed,
    )

    model = load_model(name)
    design = design_for(model)
    wn, k = design.dvsmc.omega_n, math.e * braking_acceleration(model)
    r = model.pump.displacement / model.cylinder.area
    cap = design.cascade.speed_limit
    v = travel_speed(model) if cap == 0 else min(travel_speed(model), r * cap)
    assert wn * v <= k * (1 + 1e-5)
    if name == str(HEAVY_PRESS):
        assert wn == pytest.approx(k / v, rel=1e-6) and cap == 0
    elif name == str(HIGH_INERTIA):
        s = 0.25 * model.cylinder.stroke
        assert wn == pytest.approx(math.sqrt(SURFACE_SETTLING_PRODUCT * k / s), rel=1e-5)
        assert wn > 2 * k / travel_speed(model) and wn * v == pytest.approx(k, rel=1e-5)
    else:
        assert wn < 0.97 * k / v and cap == 0


def test_the_settling_product_is_the_critically_damped_one_percent_time():
    """``SURFACE_SETTLING_PRODUCT`` solves ``(1 + x) exp(-x) = 0.01``: the critically damped
    surface from rest at ``e = 1`` is within 1 % after ``x / omega_n``."""
    import math

    from eha_design.tuning.defaults import SURFACE_SETTLING_PRODUCT as c

    assert (1 + c) * math.exp(-c) == pytest.approx(0.01, rel=1e-4)


def test_a_high_inertia_current_limited_eha_settles_within_the_bench_horizons():
    """The high-inertia EHA of tests/data (8e-3 kg m^2 on a 20 A drive, braking at 0.286
    m/s^2) on the runs of benchmarks/scenarios.py: the 5 % step within its 1.77 s horizon and
    the load step's recovery, and a 50 % retraction (the load aiding the motion, braking
    against it at the current limit) without overshoot. With ``omega_n = k / v_travel`` = 3.87
    rad/s and no speed limit the 5 % step was 2.2 % short at 1.77 s (settling at 2.05 s) and
    the load step had not recovered (1.63 s after it, horizon 1.57 s); with 8.29 rad/s and the
    speed command at 234 rad/s: on target (0.03 %), settled at 1.07 s, recovered at 0.70 s,
    the retraction at 1.75 s with no overshoot (the PID's overshoots 22 %)."""
    import sys

    import numpy as np

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
    from scenarios import scenarios

    from eha_design.sim.metrics import settling_time_last_entry

    model = load_model(HIGH_INERTIA)
    design = design_for(model)
    runs = {sc.name: sc for sc in scenarios(model, design)}
    sc = runs["step5%"]
    res = simulate(model, "dvsmc", sc.reference, sc.duration, design)
    m = res.metrics(step=True, ss_window_s=0.0)
    assert abs(res.x[-1] - sc.target) <= 0.005 * sc.target, (res.x[-1] - sc.target) / sc.target
    assert m.settling_time_s < sc.duration and m.overshoot_pct <= 0.5
    sc = runs["load+50%"]
    res = simulate(model, "dvsmc", sc.reference, sc.duration, design, **sc.options)
    peak = float(np.max(np.abs(res.x[res.time >= sc.t_event] - sc.target)))
    rec = settling_time_last_entry(res.time, res.x, sc.target, band=0.1, step=peak,
                                   t_step=sc.t_event)
    assert rec < sc.duration - sc.t_event - 0.2
    s = 0.5 * model.cylinder.stroke
    res = simulate(model, "dvsmc", s, duration=6.0, design=design, x0=model.cylinder.stroke)
    m = res.metrics(step=True, ss_window_s=0.0)
    assert m.overshoot_pct <= 0.01 and abs(res.x[-1] - s) < 1e-3 * s


def test_the_dvsmc_retracts_half_the_stroke_without_overshoot():
    """wang2021's default DV-SMC on the 50 % retraction of ``bench_controllers.py
    --retraction`` (from rest at the stroke's far end down by half the stroke: the 5 kN load
    aids the motion, so the braking works against it), truth the nonlinear simulation, the
    bench's criterion (overshoot <= 0.5 %, settled, on target). With the far damping 0.8 it
    overshot 2.46 % (the classical SMC, damping 1, none); with
    ``CASCADE_FAR_DAMPING`` 0.9 it does not (measured 7e-11 %, settling 0.166 s), and the
    extension steps stay as they were (0 %; 0.165 / 0.166 / 0.254 s against 0.163 / 0.160 /
    0.249 s)."""
    import sys

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
    from scenarios import scenarios

    model = load_model("wang2021")
    design = design_for(model)
    (sc,) = [s for s in scenarios(model, design, retraction=True) if s.name == "ret50%"]
    assert sc.options["x0"] == model.cylinder.stroke and sc.step_m == 0.5 * sc.options["x0"]
    res = simulate(model, "dvsmc", sc.reference, sc.duration, design, **sc.options)
    m = res.metrics(step=True, ss_window_s=0.0)
    assert m.overshoot_pct <= 0.5, m.overshoot_pct
    assert m.settling_time_s < sc.duration and abs(res.x[-1] - sc.target) <= 0.005 * sc.step_m


def test_a_press_whose_motor_inertia_dominates_settles_without_overshoot():
    """The heavy press's default DV-SMC on 5 % and 50 % of its stroke: within the
    bench_controllers.py criterion (overshoot <= 0.5 %, settled, on target). Measured 0.003 %
    and 0.0003 %; before the braking bound 0.66 % and 0.06 %, and before the bus bound was made
    one-sided (tests/test_cascade_law.py) 4.75 % and 2.39 %."""
    model = load_model(HEAVY_PRESS)
    design = design_for(model)
    for frac, T in ((0.05, 3.0), (0.5, 7.0)):
        step = frac * model.cylinder.stroke
        res = simulate(model, "dvsmc", step, duration=T, design=design)
        m = res.metrics()
        assert m.overshoot_m <= 0.005 * step, (frac, m.overshoot_m / step)
        assert m.settling_time_s < 0.8 * T and abs(res.x[-1] - step) < 1e-3 * step


def test_a_model_stating_its_rate_gets_the_default_design_of_that_rate(tmp_path):
    """A model whose [design] section states 100 Hz and a 20 Hz filter: its design used to be
    the 200 Hz / 40 Hz default with only those two numbers replaced, so the position PI kept
    gains sampled at 5 ms and the surface the 14.4 ms loop delay of 200 Hz. The truth for the
    gains is the public tuning route at that rate (tune_cascade on default_targets)."""
    from eha_design.tuning import tune_cascade
    from eha_design.tuning.defaults import default_design, default_targets
    from eha_design.tuning.resolve import design_for

    text = (Path(eha_design.__file__).parent / "model" / "files" / "wang2021.toml").read_text()
    path = tmp_path / "wang2021_100hz.toml"
    path.write_text(text + "\n[design]\nsample_time = 0.01\nfeedback_filter_hz = 20.0\n")
    model = load_model(path)
    d = design_for(model)
    assert (d.sample_time, d.feedback_filter_hz) == (0.01, 20.0)
    assert d.position_loop.sample_time == 0.01
    tuned = tune_cascade(model, default_targets(model, 0.01, 20.0), adapt=True)
    assert d.position_loop == tuned.loops["position"].gains
    assert d.source == default_design(model, 0.01, 20.0).source

    def delay_ms(design):
        return float(re.search(r"loop delay ([0-9.]+) ms", design.source).group(1))

    # a longer hold and a slower filter: the surface is designed on a longer loop delay
    assert delay_ms(d) > 1.5 * delay_ms(default_design(model))
    with pytest.raises(DesignError, match="default_design: sample_time must be > 0 s"):
        default_design(model, -0.01)
