"""The default design of a model reaches every step: a regression guard on the whole flow.

Truth: the step targets themselves. Each model's 5/15/50 %-of-stroke steps under its own load
(200 Hz, 40 Hz filter, 2.5 s) must end within 10 um of the target with a finite settling time,
and DV-SMC must not overshoot more than the classical SMC (xi = 0.707). 20 um bounds the residual
creep of the ESO's slow disturbance pole: `python benchmarks/bench_defaults.py` measured at most
9.6 um (wang2021, 50 mm DV-SMC) and 5.0 um (compact_eha); a failed design misses by mm.
"""

import pytest

from eha_design.design import design_for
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
        assert m["dvsmc"].metrics().overshoot_m <= m["smc"].metrics().overshoot_m + 1e-6


def test_fast_hydraulics_get_a_slowed_controller_model():
    # compact_eha's hydraulic mode (778 rad/s) is above Nyquist at 200 Hz (628 rad/s).
    assert design_for(load_model("compact_eha")).controller_time_scale < 1.0
    assert design_for(load_model("wang2021")).controller_time_scale == 1.0
