"""The delay margin of a sampled loop against the exact loop with a fractional extra delay.

The continuous number ``PM / omega_c`` on the sampled loop ``L(e^{j omega Ts})`` treats a delay
as ``e^{-j omega tau}``, exact only for whole samples. The truth here is independent of
``controller.margins``: a dense-time-grid RK4 simulation of the continuous linear cascade
(``loop_analysis``'s plant, ``X' = A X + B v(t)``) under the linearised cascade law, the plant
input ``v(t)`` switching from the previous command to the current one ``f Ts`` into each
sample. On tests/data/large_slow_press.toml the continuous number promised 1.63 samples; the
loop is unstable from 0.14 (measured: growth 0.963 per sample at 0.1, 1.116 at 0.2).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from eha_design.controller import cascade_design as cd
from eha_design.controller import laws
from eha_design.controller.cascade_law import NK
from eha_design.controller.margins import (
    delayed_loop,
    delayed_spectral_radius,
    exact_delay_margin,
    split_zoh,
)
from eha_design.params import load_model
from eha_design.tuning.resolve import design_for


def test_split_zoh_is_astrom_wittenmark_for_a_scalar_plant():
    # x' = a x + b u, delay f Ts (A&W 2.3): Gamma_0 = b/a (e^{a(1-f)T} - 1),
    # Gamma_1 = e^{a(1-f)T} b/a (e^{a f T} - 1)
    a, b, T = -3.0, 2.0, 0.1
    split = split_zoh(np.array([[a]]), np.array([b]), T)
    for f in (0.0, 0.3, 0.75):
        g0, g1 = split(f)
        e = math.exp(a * (1 - f) * T)
        assert g0[0] == pytest.approx(b / a * (e - 1), rel=1e-12)
        assert g1[0] == pytest.approx(e * b / a * (math.exp(a * f * T) - 1), rel=1e-12, abs=1e-15)
        # the two parts add up to the whole sample's ZOH
        assert g0[0] + g1[0] == pytest.approx(b / a * (math.exp(a * T) - 1), rel=1e-12)


def test_delayed_loop_whole_samples_are_the_known_loops():
    # x+ = x + u, u = -0.5 x: z - 0.5; with one more sample z^2 - z + 0.5, |z| = 0.7071;
    # with two z^3 - z^2 + 0.5: its roots by numpy
    A, B, C = np.array([[0.5]]), np.array([1.0]), np.array([-0.5])
    split = split_zoh(np.array([[0.0]]), np.array([10.0]), 0.1)  # x' = 10 u over 0.1 s: B = 1
    r0 = np.max(np.abs(np.linalg.eigvals(delayed_loop(A, B, C, 0.0, split))))
    r1 = np.max(np.abs(np.linalg.eigvals(delayed_loop(A, B, C, 1.0, split))))
    r2 = np.max(np.abs(np.linalg.eigvals(delayed_loop(A, B, C, 2.0, split))))
    assert r0 == pytest.approx(0.5, abs=1e-12)
    assert r1 == pytest.approx(delayed_spectral_radius(A, B, C), abs=1e-12)
    assert r1 == pytest.approx(math.sqrt(0.5), abs=1e-12)
    assert r2 == pytest.approx(np.max(np.abs(np.roots([1, -1, 0, 0.5]))), abs=1e-12)
    # and the margin: x+ = x - 0.5 u_{k-d}; stable up to the d where the radius reaches 1
    d, _ = exact_delay_margin(A, B, C, split)
    r_in = np.max(np.abs(np.linalg.eigvals(delayed_loop(A, B, C, d, split))))
    r_out = np.max(np.abs(np.linalg.eigvals(delayed_loop(A, B, C, d + 2e-3, split))))
    assert r_in < 1 <= r_out


def _loop_pieces(model, design):
    kb = design.cascade
    cm = cd.cascade_model(model, design)
    data = cd.cascade_data(model, design, "dvsmc")
    block = design.dvsmc
    gains = [getattr(block, str(s)) for s in laws.GAINS["dvsmc"]]
    J = cd._loop_jacobian("dvsmc", block.reaching, kb.horizon, design.sample_time, cm.filtered)
    Ju, Jx, _ = (np.asarray(v, dtype=float) for v in J(
        np.zeros(3), np.zeros(NK), 0.0, 1e-9 * model.cylinder.stroke, data, gains,
        kb.move_weight, design.speed_loop.kp))
    return cm, (Ju[0, :3] @ cm.C, Ju[0, 3:3 + NK], Ju[0, -1], Jx[:, :3] @ cm.C,
                Jx[:, 3:3 + NK], Jx[:, -1])


def _rk4_growth(cm, ctrl, d, samples=3000, n=200):
    """Growth per sample of the simulated loop (dense RK4 grid, ``n`` steps a sample) with
    ``d`` more samples of delay at the plant input: the slope of the log of the envelope of
    ``|(X, u)|`` over the last half of the run."""
    uX, ux, uu, xX, xx, xu = ctrl
    h = cm.Ts / n
    m = int(math.floor(d))
    j = int(round((d - m) * n))
    hA = h * cm.A
    Id = np.eye(NK)

    def rk4(x, v):
        k1 = cm.A @ x + cm.B * v
        k2 = cm.A @ (x + h / 2 * k1) + cm.B * v
        k3 = cm.A @ (x + h / 2 * k2) + cm.B * v
        k4 = cm.A @ (x + h * k3) + cm.B * v
        return x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)

    # the same RK4 steps composed once per constant-input stretch (linear in (x, v))
    def stretch(k):
        M = np.column_stack([rk4(e, 0.0) for e in Id])
        g = rk4(np.zeros(NK), 1.0)
        P, G = np.eye(NK), np.zeros(NK)
        for _ in range(k):
            P, G = M @ P, M @ G + g
        return P, G

    assert np.allclose(stretch(1)[0], Id + hA + hA @ hA / 2 + hA @ hA @ hA / 6
                       + hA @ hA @ hA @ hA / 24, rtol=1e-12, atol=1e-14)
    Pa, Ga = stretch(j)
    Pb, Gb = stretch(n - j)
    rng = np.random.default_rng(1)
    X = np.zeros(NK)
    X[:9] = 1e-3 * rng.standard_normal(9)
    H, u_prev = np.zeros(NK), 0.0
    past = [0.0] * (m + 2)  # past[i] = u_{k-i}
    logs = []
    for _ in range(samples):
        u = uX @ X + ux @ H + uu * u_prev
        H = xX @ X + xx @ H + xu * u_prev
        u_prev = u
        past = [u] + past[:-1]
        X = Pb @ (Pa @ X + Ga * past[m + 1]) + Gb * past[m]
        logs.append(math.log(np.linalg.norm(np.r_[X[:9], u])))
    ln = np.array(logs)
    w = 50
    idx = np.arange(samples // 2, samples - w, w)
    env = np.array([ln[i:i + w].max() for i in idx])
    return math.exp(np.polyfit(idx, env, 1)[0])


@pytest.fixture(scope="module")
def press():
    # the press's whole-model cell (its default until the same session residualised its
    # 163.5 rad/s mode, 10.4 omega_n above the surface: tests/test_cascade_law.py)
    import dataclasses

    model = load_model("tests/data/large_slow_press.toml")
    d = design_for(model)
    design = d.replace(cascade=dataclasses.replace(
        d.cascade, residual_damping=0.0, residual_frequency=0.0, horizon=5, move_weight=1.5,
        disturbance_rate=d.dvsmc.omega_n))
    return model, design, cd.loop_analysis(model, model, design, "dvsmc")


def test_press_delay_margin_is_where_the_simulated_loop_goes_unstable(press):
    model, design, la = press
    cm, ctrl = _loop_pieces(model, design)
    dm = la.delay_margin_samples
    # measured: 0.137 samples (the continuous number was 1.63)
    assert 0.1 < dm < 0.2
    # the simulated loop (growth estimated to 1e-4 against the eigenvalues, measured) decays
    # at 0.1 samples (0.963) and grows at 0.2 (1.116) and at 1.2 (1.068), stable at exactly 1
    # (0.944, the whole sample the perturbed run tests)
    assert _rk4_growth(cm, ctrl, 0.1) < 0.99
    assert _rk4_growth(cm, ctrl, 0.2) > 1.05
    assert _rk4_growth(cm, ctrl, 1.2) > 1.03
    assert _rk4_growth(cm, ctrl, 1.0) < 0.97
    # the margin agrees with the simulation at its own boundary (bisection to 1e-3 samples;
    # the growth rate changes by about 1.5 per sample there, so 0.02 samples is 0.03)
    assert _rk4_growth(cm, ctrl, math.floor((dm - 0.02) * 200) / 200) < 1.0
    assert _rk4_growth(cm, ctrl, math.ceil((dm + 0.02) * 200) / 200) > 1.0


def test_check_delay_margin_is_the_graphs_fractional_delay():
    # the check's own loop (the RK4 graph linearised at half stroke) with the delay split on
    # its substeps: wang2021's DV-SMC stable up to 1.4 samples (substeps of 0.1 sample), where
    # the exact cascade loop is unstable from 1.43 and the continuous number said 3.86
    from eha_design.verify.closed_loop import linearise_loop, loop_margins

    model = load_model("wang2021")
    design = design_for(model)
    lin = linearise_loop(model, design, "dvsmc")
    assert lin.plant_substep is not None
    mg = loop_margins(lin)
    la = cd.loop_analysis(model, model, design, "dvsmc")
    assert mg.delay_margin_samples == pytest.approx(1.4, abs=1e-9)
    assert 0 <= la.delay_margin_samples - mg.delay_margin_samples < 0.1
    assert mg.continuous_delay_margin_s / mg.sample_time > 3.5
