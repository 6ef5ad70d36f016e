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
