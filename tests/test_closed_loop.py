"""The closed-loop check (eha_design.verify.closed_loop): margins against hand cases and a second
method, the linear verdicts against the loop's own eigenvalues, and check verdicts against
nonlinear runs of the designs, good and bad, on several models."""

import dataclasses as dc
import json
import math
from pathlib import Path

import casadi as ca
import control as ct
import numpy as np
import pytest

from eha_design.cli import main
from eha_design.model.params import load_model
from eha_design.sim import graph
from eha_design.sim.metrics import settling_time_last_entry
from eha_design.sim.run import prepare
from eha_design.tuning.defaults import paper_design
from eha_design.tuning.resolve import design_for
from eha_design.verify import closed_loop as cl
from eha_design.verify.checks import check_all, failures

MODELS_DIR = Path(__file__).resolve().parents[1] / "models"


def _integrator_loop(kT: float):
    """Closed loop of L(z) = kT / (z - 1): x+ = x + u_p, u_c = -kT x (A = 1 - kT)."""
    return np.array([[1.0 - kT]]), np.array([1.0]), np.array([-kT])


def test_margins_of_a_discrete_integrator_loop_match_the_hand_derivation():
    # L(e^{j th}) = kT / (e^{j th} - 1): |L| = kT / (2 sin(th/2)), arg L = -(pi/2 + th/2);
    # S = (z - 1) / (z - 1 + kT) peaks at z = -1: Ms = 2 / (2 - kT); GM = 2 / kT at th = pi.
    kT, Ts = 0.5, 0.01
    A, B, C = _integrator_loop(kT)
    mg = cl.margins_from_loop(A, B, C, Ts)
    th_c = 2 * math.asin(kT / 2)
    pm = math.pi / 2 - th_c / 2
    assert mg.spectral_radius == pytest.approx(1 - kT, rel=1e-12)
    # tolerance: the crossings are bisected to 1e-12 relative, the Ms peak sits at the grid's
    # end (Nyquist), where the golden-section search converges to 1e-10 relative
    assert mg.ms == pytest.approx(2 / (2 - kT), rel=1e-9)
    assert mg.gain_margin == pytest.approx(2 / kT, rel=1e-9)
    assert mg.phase_margin_deg == pytest.approx(math.degrees(pm), rel=1e-9)
    assert mg.delay_margin_s == pytest.approx(pm / (th_c / Ts), rel=1e-9)
    # second method: python-control on the same loop transfer, dt = Ts (its gain margin
    # misses this phase crossing, which lies exactly at Nyquist: compared on the EHA below)
    L = ct.tf([kT], [1, -1], Ts)
    _, pm_deg, _, _, wgc, _ = ct.stability_margins(L)
    assert mg.phase_margin_deg == pytest.approx(pm_deg, rel=1e-6)
    assert mg.phase_margin_frequency == pytest.approx(wgc, rel=1e-6)


def test_ms_of_a_slow_real_pole_is_its_low_frequency_limit():
    # S = (z - a) / (z - p) (x+ = p x + du, u* = (p - a) x): |S(e^{j th})|^2 =
    # (1 + a^2 - 2 a cos th) / (1 + p^2 - 2 p cos th) falls with th for a < p, so
    # Ms = (1 - a) / (1 - p), approached as th -> 0. With p = 1 - 1e-6 the pole's frequency
    # is 1e-6 / Ts, far below the former grid's 1e-4 pi / Ts, where |S| reads 1.6e3, not 5e5.
    # The grid reaches 0.01 of the pole's frequency: |S| there is within 5e-5 of the limit
    # (tolerance 1e-4).
    a, p, Ts = 0.5, 1.0 - 1e-6, 0.01
    mg = cl.margins_from_loop(np.array([[p]]), np.array([1.0]), np.array([p - a]), Ts)
    assert mg.ms == pytest.approx((1 - a) / (1 - p), rel=1e-4)
    assert mg.ms_frequency < 1e-7 / Ts


def _resonant_pair(omega, zeta, gain, Ts):
    """``(A, B, C)`` of a 2-state block whose poles ``l, conj l`` are the ZOH of ``s^2 + 2 zeta
    omega s + omega^2`` (``A`` the rotation by ``arg l`` scaled by ``|l|``): input to its first
    state, output ``gain`` times its second, ``G = gain Im(l) / ((z - l)(z - conj l))``."""
    lam = complex(np.exp((-zeta * omega + 1j * omega * math.sqrt(1 - zeta**2)) * Ts))
    A = np.array([[lam.real, -lam.imag], [lam.imag, lam.real]])
    return A, np.array([1.0, 0.0]), np.array([0.0, gain])


def test_ms_finds_a_sharp_resonance_beside_a_broad_peak():
    # Two resonant pairs in parallel (S = 1 + G1 + G2): a broad one (damping 0.3) and one of
    # damping 1e-4, whose peak is 2e-4 wide in relative frequency, placed halfway between two
    # points of the 4000-point grid (relative step 2.3e-3). There the grid reads the sharp peak
    # (100.5) at 8.8, below the broad one (17.1), and a search refining only the grid's
    # maximum returned 17.1. Truth: 1e5 points over +-50 dampings of the sharp pole's
    # frequency (relative step 1e-7, far below its width 2e-4; it reads 1e-7 below the
    # refined peak): tolerance 1e-6.
    Ts = 0.001
    wN = math.pi / Ts
    grid = np.logspace(math.log10(1e-4 * wN), math.log10(wN), 4000)
    w2 = math.sqrt(grid[2500] * grid[2501])
    A1, B1, C1 = _resonant_pair(0.3 * w2, 0.3, 0.3, Ts)
    A2, B2, C2 = _resonant_pair(w2, 1e-4, 0.002, Ts)
    A = np.block([[A1, np.zeros((2, 2))], [np.zeros((2, 2)), A2]])
    B, C = np.concatenate([B1, B2]), np.concatenate([C1, C2])

    def S(w):
        z = np.exp(1j * w * Ts)
        return np.abs(1.0 + np.array([C @ np.linalg.solve(zi * np.eye(4) - A, B) for zi in z]))

    dense = np.linspace(w2 * (1 - 5e-3), w2 * (1 + 5e-3), 100_000)
    top = float(np.max(S(dense)))
    assert top > 3 * float(np.max(S(grid)))  # what a fixed grid sees of it
    mg = cl.margins_from_loop(A, B, C, Ts)
    assert mg.ms == pytest.approx(top, rel=1e-6)
    assert mg.ms_frequency == pytest.approx(w2, rel=1e-3)


@pytest.fixture(scope="module")
def wang():
    return load_model("wang2021")


@pytest.fixture(scope="module")
def pid_lin(wang):
    return cl.linearise_loop(wang, design_for(wang), "pid")


def test_equilibrium_holds_the_position_under_the_load(wang, pid_lin):
    # plant at rest at mid-stroke; force balance A dp = FL + Ff (Ks = 0 in wang2021)
    x = pid_lin.xc
    assert x[0] == pytest.approx(0.5 * wang.cylinder.stroke, rel=1e-9)
    assert abs(x[1]) < 1e-12
    assert wang.cylinder.area * x[2] == pytest.approx(
        wang.load.force + wang.load.static_friction, rel=1e-9)
    assert pid_lin.residual <= 1e-9
    # the ESO is no part of the PID loop: its states were taken out as unused
    assert {"zh1", "zh2", "zh3", "zh4"} <= {r[1] for r in pid_lin.removed}


def test_margins_of_the_eha_loop_agree_with_python_control(pid_lin):
    mg = cl.loop_margins(pid_lin)
    A, B, C, Ts = pid_lin.A, pid_lin.B, pid_lin.C, pid_lin.sample_time
    L = ct.ss(A - B @ C, B, -C, 0, Ts)
    gm, pm, _, _, wgc, _ = ct.stability_margins(L)
    # python-control finds its crossings on its own grid / polynomial roots: 1e-4 relative
    assert mg.gain_margin == pytest.approx(gm, rel=1e-4)
    assert mg.phase_margin_deg == pytest.approx(pm, rel=1e-4)
    assert mg.phase_margin_frequency == pytest.approx(wgc, rel=1e-4)
    w = np.logspace(-2, math.log10(math.pi / Ts), 3000)
    S = ct.ss(A, B, C, 1, Ts)
    resp = ct.frequency_response(S, w)
    # the grid maximum is a lower bound of the refined peak, within 1e-3 on this grid
    assert np.max(np.abs(resp.complex).ravel()) <= mg.ms * (1 + 1e-9)
    assert np.max(np.abs(resp.complex).ravel()) == pytest.approx(mg.ms, rel=1e-3)


def _with_delay(A, B, C, d):
    """Closed loop with d extra samples of delay at the plant input (shift register)."""
    n = A.shape[0]
    A_ol = A - B @ C
    if d == 0:
        return A
    Ad = np.zeros((n + d, n + d))
    Ad[:n, :n] = A_ol
    Ad[:n, n + d - 1] = B.ravel()            # plant gets the oldest command
    Ad[n, :n] = C.ravel()                     # newest command enters the register
    for k in range(1, d):
        Ad[n + k, n + k - 1] = 1.0
    return Ad


def test_delay_and_gain_margins_predict_the_eigenvalues_of_the_perturbed_loop(pid_lin):
    # independent truth: the eigenvalues of the loop with the delay / gain actually inserted
    mg = cl.loop_margins(pid_lin)
    A, B, C = pid_lin.A, pid_lin.B, pid_lin.C
    # whole samples: the continuous number is exact for them (the delay margin itself is the
    # fractional one, tests/test_delay_margin.py)
    d = int(math.floor(mg.continuous_delay_margin_s / mg.sample_time))
    rho = [np.max(np.abs(np.linalg.eigvals(_with_delay(A, B, C, k)))) for k in (d, d + 1)]
    assert rho[0] < 1 < rho[1]
    A_ol = A - B @ C
    for k, stable in ((0.99 * mg.gain_margin, True), (1.01 * mg.gain_margin, False)):
        r = np.max(np.abs(np.linalg.eigvals(A_ol + k * B @ C)))
        assert (r < 1) == stable


# --------------------------------------------------------------------------- truth by runs


@pytest.fixture(scope="module")
def fast_model(tmp_path_factory):
    """compact_eha with a 2.5 kg load: hydraulic mode ~3500 rad/s, far above the 628 rad/s
    Nyquist frequency of the 200 Hz controller."""
    src = (MODELS_DIR / "compact_eha.toml").read_text()
    src = src.replace('name = "compact_eha"', 'name = "fast_eha"').replace(
        "mass = 50.0 ", "mass = 2.5 ")
    path = tmp_path_factory.mktemp("models") / "fast_eha.toml"
    path.write_text(src)
    return load_model(path)


def perturbed_runs_settle(model, design, controller, *, duration=3.0,
                          fractions=cl.STEP_FRACTIONS):
    """The truth the check must predict, from nonlinear runs only: every stroke-relative step
    settles (last entry ±1 % within ``duration``, no limit cycle over the last 10 % of it)
    inside the stroke, nominally and with what
    the stated limits promise to tolerate at the plant input: a gain of 0.75 or 1.5 (inside
    (2/3, 2), the range Ms <= 2 guarantees) and one extra sample of delay.

    ``duration`` is at least three times the step's travel at the model's command speed (a
    step of half the press's 0.5 m stroke travels for 1.9 s at its command speed, and a plant
    gain of 0.75 slows that by a third: 3 s was the model's time scale of a small EHA, not of a
    press)."""
    Ts = design.sample_time
    for fr in fractions:
        target = fr * model.cylinder.stroke
        run = max(duration, 3.0 * target / cl.command_speed(model))
        K = int(round(run / Ts))
        t = np.arange(K + 1) * Ts
        step, _ = cl.loop_step(model, design, controller, target)  # the graph with du_star
        prep = prepare(model, controller, target, duration=run, design=design)
        xs, up = ca.SX.sym("xc", step.size1_in("xc")), ca.SX.sym("u_prev")
        ins = {"xc": xs, "ref": ca.SX.sym("ref", 4), "F_L": ca.SX.sym("fl"), "noise": 0,
               "p": prep.p, "gains": prep.gains, "cm": prep.cm, "aux": prep.aux}
        u_c = step(**ins, du_star=0)["out"][graph.OUT["u_star"]]
        for gain, delay in ((1.0, 0), (0.75, 0), (1.5, 0), (1.0, 1)):
            u_p = up if delay else gain * u_c
            nxt = step(**ins, du_star=u_p - u_c)["xc_next"]
            f = ca.Function("f", [ca.vertcat(xs, up), ins["ref"], ins["F_L"]],
                            [ca.vertcat(nxt, u_c)])
            X = np.asarray(f.mapaccum(K)(np.r_[prep.xc0, prep.xc0[graph.IDX["previous_u_star"]]],
                                         prep.ref[:K].T, prep.F_L[None, :K]))
            x = np.r_[prep.xc0[0], X[0]]
            if not np.isfinite(X).all():
                return False
            # within the stroke to 0.1 % of it: the runs start on the retracted end, into
            # which a hold command off by the gain error sinks by micrometres
            tol = 1e-3 * model.cylinder.stroke
            if x.min() < -tol or x.max() > model.cylinder.stroke + tol:
                return False
            if not math.isfinite(settling_time_last_entry(t, x, target, band=0.01)):
                return False
            # and no limit cycle inside the ±1 % band: over the last 10 % of the run the
            # motion beyond a monotone creep (peak to peak less the net change) stays below a
            # tenth of the band
            tail = x[int(0.9 * len(x)):]
            if np.ptp(tail) - abs(tail[-1] - tail[0]) > 0.1 * 0.01 * target:
                return False
    return True


def _loop_verdict(model, design, controller):
    rows, data = check_all(model, design, controllers=(controller,), closed_loop=True)
    loop = [r for r in rows if r.name.startswith(f"closed loop ({controller})")]
    return not failures(loop), loop, data


def _bad_and_good_designs(model):
    d0 = design_for(model)
    dp = paper_design(model)
    pl = d0.position_loop
    return {
        ("pid", "default"): d0,
        ("pid", "kp x4: limit cycle at the current limit"): d0.replace(
            position_loop=dc.replace(pl, kp=4 * pl.kp)),
        ("pid", "kp x8: unstable"): d0.replace(position_loop=dc.replace(pl, kp=8 * pl.kp)),
        ("smc", "default"): d0,
        ("dvsmc", "default"): d0,
        # the paper's laws with the ESO (paper_design), made bad through the observer
        ("smc", "paper law, ESO omega0 = 320 rad/s, omega_n = 10 rad/s"): dp.replace(
            observer=dc.replace(dp.observer, omega0=320.0),
            smc=dc.replace(dp.smc, omega_n=10.0)),
        ("dvsmc", "paper law, ESO error placement at 40 rad/s: unstable"): dp.replace(
            observer=dc.replace(dp.observer, omega0=40.0, placement="error")),
    }


#: Models that get the whole design set; every other model in models/ gets a cheaper subset
#: (CI time): the default PID, a PID at the current limit, the default SMC.
FULL_SET = ("wang2021", "compact_eha", "fast_eha")
CHEAP_SET = (("pid", "default"), ("pid", "kp x4: limit cycle at the current limit"),
             ("smc", "default"))


@pytest.mark.parametrize("model_name", sorted({*FULL_SET, *(p.stem for p in
                                                            MODELS_DIR.glob("*.toml"))}))
def test_check_passes_exactly_the_designs_whose_runs_settle_in_the_stroke(model_name,
                                                                          fast_model):
    model = fast_model if model_name == "fast_eha" else load_model(MODELS_DIR /
                                                                   f"{model_name}.toml")
    seen = set()
    for (controller, label), design in _bad_and_good_designs(model).items():
        if model_name not in FULL_SET and (controller, label) not in CHEAP_SET:
            continue
        ok, loop, _ = _loop_verdict(model, design, controller)
        truth = perturbed_runs_settle(model, design, controller)
        seen.add(ok)
        assert ok == truth, (model_name, controller, label, [
            (r.name, r.value, r.detail) for r in failures(loop)])
    # the bad designs fail everywhere; on the main models a good design passes too
    assert False in seen
    if model_name in FULL_SET:
        assert True in seen


def test_bad_designs_fail_naming_quantity_value_and_limit(wang):
    d0 = design_for(wang)
    pl = d0.position_loop
    ok, loop, _ = _loop_verdict(wang, d0.replace(position_loop=dc.replace(pl, kp=8 * pl.kp)),
                                "pid")
    bad = {r.name: r for r in failures(loop)}
    r = bad["closed loop (pid): spectral radius < 1"]
    assert r.value > 1 and "limit 1" in r.detail
    ok, loop, data = _loop_verdict(wang, d0.replace(position_loop=dc.replace(pl, kp=4 * pl.kp)),
                                   "pid")
    names = [r.name for r in failures(loop)]
    assert any("off the limits over the last third" in n for n in names)
    tail = data["pid"]["runs"][1]["limits_at_end"]["current_limited"]
    assert tail > 0.5   # at the current limit most of the time: the limit cycle


def test_too_little_delay_margin_fails(fast_model):
    # the paper's SMC (continuous law, ESO; paper_design) on compact_eha-like plants settles
    # nominally but not with one more sample of delay; the check names the delay margin
    d0 = paper_design(fast_model)
    ok, loop, data = _loop_verdict(fast_model, d0, "smc")
    r = {x.name: x for x in loop}["closed loop (smc): delay margin >= 1 sample(s)"]
    assert not r.passed and r.value < d0.sample_time
    assert "limit 0.005 s" in r.detail
    assert not perturbed_runs_settle(fast_model, d0, "smc", fractions=(0.15,))


def test_check_json_carries_every_number(tmp_path, capsys):
    assert main(["check", "compact_eha", "--controller", "pid", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    lin = out["closed_loop"]["pid"]["linear"]
    for key in ("spectral_radius", "ms", "gain_margin", "phase_margin_deg", "delay_margin_s",
                "delay_margin_samples", "slowest_controller_pole_abs"):
        assert key in lin
    runs = out["closed_loop"]["pid"]["runs"]
    assert [r["fraction_of_stroke"] for r in runs] == list(cl.STEP_FRACTIONS)
    assert all(isinstance(r["settling_time_s"], float) for r in runs)
    assert out["limits"] == {"ms_max": 2.0, "delay_margin_samples": 1.0, "overshoot_pct": 25.0,
                             "settle_band": 0.01, "bandwidth_fraction": 0.05}
    # a stricter Ms limit than the loop has fails it, naming the limit
    assert main(["check", "compact_eha", "--controller", "pid", "--json", "--no-runs",
                 "--ms-max", "1.1"]) == 1
    out = json.loads(capsys.readouterr().out)
    assert out["failed"] == ["closed loop (pid): input sensitivity peak Ms <= 1.1"]


def test_bad_limits_are_rejected():
    with pytest.raises(Exception, match="ms_max must be > 1"):
        cl.LoopLimits(ms_max=0.5)
    with pytest.raises(Exception, match="delay_margin_samples must be a finite number > 0"):
        cl.LoopLimits(delay_margin_samples=-1)


def test_the_internal_pole_row_says_what_it_found():
    """The advisory "slowest controller-internal pole" row: for the PID, whose only internal
    pole is its integrator's at 1 (closed by the loop), it says there is none besides integral
    action instead of a time constant of nan; for the cascade DV-SMC, whose Kalman filter has
    error poles inside the unit circle, it gives their time constant (truth: the definition,
    ``-Ts / ln|z|``)."""
    model = load_model("wang2021")
    design = design_for(model)
    rows, _ = cl.closed_loop_checks(model, design, ("pid", "dvsmc"), runs=False)
    pole = {r.name.split(":")[0]: r for r in rows if "controller-internal pole" in r.name}
    pid, dv = pole["closed loop (pid)"], pole["closed loop (dvsmc)"]
    assert math.isnan(pid.value) and pid.passed and "none besides integral action" in pid.detail
    assert 0 < dv.value < 1 and dv.passed
    tc = -design.sample_time / math.log(dv.value)
    assert f"time constant {tc:.4g} s" in dv.detail


def test_a_whole_sample_of_delay_is_tested_where_the_delay_margin_promises_it_wrongly():
    """An elastic-load EHA whose hydraulic mode sits at 0.96 of the Nyquist rate
    (benchmarks/unseen_models): with the disturbance rate 2 omega_n its linear loop has a delay
    margin of 1.35 samples, yet with one more whole sample it is unstable (an eigenvalue near
    z = -1.03), and the nonlinear run with that sample, the check's own, never settles
    (truth). The check's new (advisory) row reports it and the default design no longer takes it;
    the default's loop is stable with the extra sample, and its run settles (its exact
    fractional-delay margin is below one sample all the same)."""
    from eha_design.controller.cascade_design import loop_analysis
    from eha_design.tuning.defaults import robustness

    path = Path(__file__).resolve().parents[1] / "benchmarks" / "unseen_models"
    model = load_model(path / "elastic_load_eha.toml")
    default = design_for(model)
    fast = default.replace(cascade=dc.replace(
        default.cascade, horizon=5, move_weight=0.3,
        disturbance_rate=2.0 * default.dvsmc.omega_n))
    delay = (("one more sample of delay", 1.0, 1),)
    la = loop_analysis(model, model, fast)
    assert la.continuous_delay_margin_samples > 1.2 and la.delayed_spectral_radius > 1.0
    assert not robustness(la)["robust"]
    run = cl.perturbed_runs(model, fast, "dvsmc", fractions=(0.05,), cases=delay)[0]
    assert not (run.settling_time_s <= run.duration_s and run.still)
    rows, _ = cl.closed_loop_checks(model, fast, ("dvsmc",), runs=False)
    row = next(r for r in rows if "one more sample of delay" in r.name)
    assert not row.passed and row.value > 1.0 and not row.required
    la0 = loop_analysis(model, model, default)
    # stable with the whole sample; but by the exact fractional-delay margin no cell of its
    # grid is robust (the default's: 0.72 samples, continuous number 3.56; unstable between,
    # tests/test_delay_margin.py), so the default is the most robust cell and check fails it
    assert la0.delayed_spectral_radius < 1.0
    assert la0.delay_margin_samples < 1.0 < la0.continuous_delay_margin_samples
    assert not robustness(la0)["robust"]
    run0 = cl.perturbed_runs(model, default, "dvsmc", fractions=(0.05,), cases=delay)[0]
    assert run0.settling_time_s <= run0.duration_s and run0.still
