"""simulate_batch's result: a sequence of the runs (each the SimResult simulate gives for the
same inputs), their metrics and one plot, and the raw arrays for fast paths."""

import matplotlib

matplotlib.use("Agg")  # headless

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

from eha_design.controller.design import (  # noqa: E402
    Design,
    DVSMCGains,
    ObserverGains,
    PIDGains,
    SMCGains,
)
from eha_design.sim.engine import compiler_available  # noqa: E402
from eha_design.sim.results import BatchResult  # noqa: E402
from eha_design.sim.run import simulate, simulate_batch  # noqa: E402

pytestmark = pytest.mark.skipif(not compiler_available(), reason="the batch runs compiled C")

DESIGN = Design(  # the hand-built design of tests/test_simulate.py
    dvsmc=DVSMCGains(omega_n=10.0, xi_min=0.3, xi_max=0.7, delta=4e5, epsilon=300.0, phi=1.0),
    smc=SMCGains(omega_n=10.0, xi=0.707, epsilon=300.0, phi=1.0),
    observer=ObserverGains(omega0=100.0, variant="model"),
    position_loop=PIDGains(kp=2e4, ki=1e5),
    speed_loop=PIDGains(kp=0.3, ki=50.0),
    current_loop=PIDGains(kp=2.7, ki=4500.0),
)


@pytest.fixture(scope="module")
def batch(model):
    models = [model.with_values({"load.force": f}) for f in (3000.0, 6000.0)]
    return models, simulate_batch(model, "dvsmc", 0.015, 0.3, DESIGN, models=models, threads=2)


def test_each_run_is_the_single_simulation(batch):
    models, runs = batch
    assert isinstance(runs, BatchResult) and len(runs) == 2 and runs[-1] is runs[1]
    for k, m in enumerate(models):
        one = simulate(m, "dvsmc", 0.015, 0.3, DESIGN)
        # the same compiled graph, a batch of two instead of one run: round-off only
        np.testing.assert_allclose(runs[k].states, one.states, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(runs[k].outputs["voltage"], one.outputs["voltage"],
                                   rtol=1e-12, atol=1e-9)
        a, b = runs[k].metrics().to_dict(), one.metrics().to_dict()
        assert a.keys() == b.keys()
        np.testing.assert_allclose([a[n] for n in a], [b[n] for n in a], rtol=1e-9, atol=1e-12)
    assert runs.metrics() == [r.metrics() for r in runs]
    with pytest.raises(IndexError, match="out of range for 2 runs"):
        runs[2]


def test_raw_arrays_are_the_same_numbers(batch, model):
    models, runs = batch
    t, X, O = simulate_batch(model, "dvsmc", 0.015, 0.3, DESIGN, models=models, threads=2,
                             raw=True)
    bt, bX, bO = runs.arrays()
    np.testing.assert_array_equal(t, bt)
    np.testing.assert_array_equal(X, bX)
    np.testing.assert_array_equal(O, bO)
    np.testing.assert_array_equal(runs[1].states, X[1, :, :runs[1].states.shape[1]])


def test_gain_variations_carry_their_gains(model):
    base = simulate(model, "smc", 0.01, 0.1, DESIGN)
    gains = np.array([base.meta["gains"], base.meta["gains"]])
    gains[1, 0] *= 1.5  # omega_n
    runs = simulate_batch(model, "smc", 0.01, 0.1, DESIGN, gains=gains)
    assert runs[0].meta["gains"] == base.meta["gains"]
    assert runs[1].meta["gains"][0] == pytest.approx(1.5 * base.meta["gains"][0], rel=1e-15)


def test_plot_shows_every_run(batch):
    _, runs = batch
    fig = runs.plot(["x"])
    labels = [t.get_text() for ax in fig.axes if ax.get_legend() for t in
              ax.get_legend().get_texts()]
    assert {"run 0", "run 1"} <= set(labels)
    plt.close(fig)


# --------------------------------------------------------------------------- variants as arrays


def _variant_values(model):
    # every kind of per-plant input: parameters of p, of the equilibrium (load force, leakage,
    # friction torque), of the limits (bus voltage) and of the friction check (mass)
    return {"load.force": [3000.0, 6500.0, 0.0], "load.mass": [180.0, 250.0, 320.0],
            "cylinder.leakage": [1e-12, 3e-12, 0.0], "motor.bus_voltage": [200.0, 270.0, 310.0],
            "motor.friction_torque": [0.0, 0.05, 0.1]}


@pytest.mark.parametrize("options", [
    {},
    {"load": 4000.0, "friction": {"coulomb": 50.0, "static": 80.0}},
    {"load": "step:6000:0.1", "x0": 0.02, "speed_limit": 300.0},
    {"plant_state": [0.01, 0.0, 3e6, 1.0, 2.0]},
])
def test_variant_arrays_equal_each_variant_model(model, options):
    # Independent path: prepare_variant on each variant's own validated Model; the array form
    # must give the same numbers bit for bit (same arithmetic, elementwise).
    from eha_design.model.params import ModelArrays
    from eha_design.sim.run import prepare, prepare_variant

    tpl = prepare(model, "dvsmc", 0.03, 0.2, DESIGN, **options)
    arrays = ModelArrays(model, _variant_values(model))
    assert arrays.first_invalid() is None
    got = prepare_variant(tpl, arrays)
    for k in range(arrays.size):
        want = prepare_variant(tpl, arrays.variant(k))
        for name in ("xc0", "p", "aux", "F_L"):
            a = getattr(got, name)
            row = a[k] if a.ndim == getattr(want, name).ndim + 1 else a
            assert np.array_equal(row, getattr(want, name)), (k, name)


@pytest.mark.parametrize("key, value, message", [
    ("load.mass", -1.0, "load.mass must be > 0"),
    ("load.mass", 0.0, "load.mass must be > 0"),
    ("cylinder.leakage", -1e-12, "cylinder.leakage must be >= 0"),
    ("load.force", float("nan"), "load.force must be finite"),
    ("motor.inertia", 1e-19, "magnitude"),
    ("load.force", 1e19, "magnitude"),
])
def test_first_invalid_is_the_models_own_rule(model, key, value, message):
    # Truth: Model.with_values (the dataclass validation) refuses the value, with its message;
    # first_invalid finds that variant and accepts the valid ones beside it
    from eha_design.errors import ParameterError
    from eha_design.model.params import ModelArrays

    nominal = model.value(key)
    arrays = ModelArrays(model, {key: [nominal, value, nominal]})
    assert arrays.first_invalid() == 1
    with pytest.raises(ParameterError, match=message):
        arrays.variant(1)
    arrays.variant(0)
    edge = ModelArrays(model, {key: [1e-18, 1e18]})
    assert edge.first_invalid() is None  # the bounds of MAGNITUDE_RANGE are allowed
    for k in range(2):
        edge.variant(k)
    zero = ModelArrays(model, {"cylinder.leakage": [0.0]})  # >= 0 fields allow 0
    assert zero.first_invalid() is None
    zero.variant(0)


def test_rollout_into_reused_buffers_gives_the_same_numbers(model):
    from eha_design.sim.engine import N_OUT
    from eha_design.sim.graph import N_STATE
    from eha_design.sim.run import prepare

    tpl = prepare(model, "dvsmc", 0.03, 0.2, DESIGN)
    r = tpl.runner()
    B, K = 3, tpl.time.size
    p = np.stack([tpl.p * s for s in (1.0, 1.1, 0.9)])
    X, O, d = r.run(tpl.xc0, tpl.ref, tpl.F_L, tpl.noise, p, tpl.gains, tpl.cm, tpl.aux)
    bufs = (np.full((B + 2, K, N_STATE), np.nan), np.full((B + 2, K, N_OUT), np.nan))
    X2, O2, d2 = r.run(tpl.xc0, tpl.ref, tpl.F_L, tpl.noise, p, tpl.gains, tpl.cm, tpl.aux,
                       out=bufs)
    assert np.array_equal(X, X2) and np.array_equal(O, O2) and np.array_equal(d, d2)
    assert np.shares_memory(X2, bufs[0])


def test_batch_of_plants_under_one_controller_model(model):
    # the array preparation of simulate_batch(controller_model=...) against its truth, one
    # simulate() per plant with the same controller's model (tolerances as
    # test_each_run_is_the_single_simulation: the same compiled graph, round-off only)
    models = [model.with_values({"load.force": f, "load.mass": m})
              for f, m in ((3000.0, 200.0), (6000.0, 280.0), (4500.0, 320.0))]
    runs = simulate_batch(model, "dvsmc", 0.015, 0.2, DESIGN, models=models,
                          controller_model=model, threads=2)
    for k, m in enumerate(models):
        one = simulate(m, "dvsmc", 0.015, 0.2, DESIGN, controller_model=model)
        np.testing.assert_allclose(runs[k].states, one.states, rtol=1e-12, atol=1e-12)
        assert runs[k].outputs["F_L"][0] == m.load.force
