"""`eha-design check` / `export` and eha_design.checks: verdicts, exit codes, named failures."""

import json

import numpy as np
import pytest

from eha_design import checks
from eha_design.cli import main
from eha_design.design import Design, DVSMCGains, ObserverGains, PIDGains, SMCGains
from eha_design.errors import DesignError
from eha_design.stability import bandwidth_gains, eso_polynomial_as_printed


def _design(observer=None, dvsmc=None, **top):
    return Design(dvsmc or DVSMCGains(omega_n=15.0, xi_min=0.3, xi_max=0.7, delta=1e5,
                                      epsilon=0.5, phi=0.02),
                  SMCGains(omega_n=15.0, xi=0.707, epsilon=0.5, phi=0.02),
                  observer or ObserverGains(omega0=60.0, placement="error"), PIDGains(kp=1e4),
                  PIDGains(kp=0.05),
                  PIDGains(kp=3.0), **top)


#: The paper's tau*l1 first gain with bandwidth l (omega0 = 1) at tau = 0.3: l1 -> tau^2 l1 so
#: that the toolkit's l1/tau equals the printed tau*l1.
PRINTED_TAU = 0.3
PRINTED_L = (PRINTED_TAU**2 * 4.0, 6.0, 4.0, 1.0)


def test_good_design_passes_with_exit_0(tmp_path, capsys):
    path = _design().write(tmp_path / "good.toml")
    assert main(["check", "wang2021", "--design", str(path), "--json",
                 "--no-closed-loop"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["passed"] and out["failed"] == []
    names = [c["name"] for c in out["checks"]]
    assert any(n.startswith("smc surface Hurwitz") for n in names)
    assert any(n.startswith("ESO error dynamics Hurwitz (model)") for n in names)
    assert any(n.startswith("Lyapunov (dvsmc") for n in names)


def test_printed_tau_l1_observer_fails_naming_the_condition(tmp_path, capsys):
    obs = ObserverGains(omega0=1.0, variant="integrator", l=PRINTED_L, tau=PRINTED_TAU)
    path = _design(obs).write(tmp_path / "printed.toml")
    assert main(["check", "wang2021", "--design", str(path), "--no-closed-loop"]) == 1
    out = capsys.readouterr().out
    line = next(ln for ln in out.splitlines()
                if "ESO error dynamics Hurwitz (integrator): a1*a2 - a3 > 0" in ln)
    assert line.startswith("FAIL")
    # Independent truth: the printed polynomial (stability module) and its roots.
    poly = [float(c) for c in eso_polynomial_as_printed(bandwidth_gains(1.0), PRINTED_TAU)]
    a1, a2, a3 = poly[1:4]
    assert f"{a1 * a2 - a3:.6g}" in line
    assert np.roots(poly).real.max() > 0


def test_require_valid_names_condition_and_value(model):
    obs = ObserverGains(omega0=1.0, variant="integrator", l=PRINTED_L, tau=PRINTED_TAU)
    with pytest.raises(DesignError, match=r"design fails ESO error dynamics Hurwitz "
                                          r"\(integrator\): a1\*a2 - a3 > 0: value -68\.1"):
        checks.require_valid(model, _design(obs), closed_loop=False)
    assert checks.require_valid(model, _design(), closed_loop=False)


def test_zero_xi_min_fails_the_far_end_of_the_dv_surface(model):
    dv = DVSMCGains(omega_n=15.0, xi_min=0.0, xi_max=0.7, delta=1e5, epsilon=0.5, phi=0.02)
    results = {r.name: r for r in checks.check_design(model, _design(dvsmc=dv), closed_loop=False)}
    far = results["dvsmc surface Hurwitz as |e| -> oo (xi = xi_min): a1 > 0"]
    assert not far.passed and far.value == 0.0
    near = results["dvsmc surface Hurwitz at e = 0 (xi = xi_min + xi_max): a1 > 0"]
    assert near.passed and near.value == pytest.approx(2 * 15.0 * 0.7)
    # gamma(e) = 2 wn 0.7/(1 + delta e^2) > 0 at every finite e, but inf gamma = 0: the
    # uniform condition must not pass (advisory: it does not fail the design)
    uni = results["dvsmc surface dynamics: inf_e gamma(e) > 0 (W' <= -inf gamma e'^2)"]
    assert not uni.passed and uni.value == 0.0 and not uni.required


def test_negative_xi_is_rejected_when_the_design_is_built():
    with pytest.raises(DesignError, match=r"design\.smc\.xi must be > 0"):
        SMCGains(omega_n=15.0, xi=-0.5, epsilon=0.5, phi=0.02)


def test_boundary_layer_too_thin_for_the_sample_time_fails(model):
    dv = DVSMCGains(omega_n=15.0, xi_min=0.3, xi_max=0.7, delta=1e5, epsilon=50.0, phi=0.1)
    bad = checks.failures(checks.check_design(model, _design(dvsmc=dv), closed_loop=False))
    assert [r.name for r in bad] == ["discrete reaching law (dvsmc): 0 < (k_exp + epsilon/phi) "
                                     "Ts < 2"]
    assert bad[0].value == pytest.approx(50.0 / 0.1 * 0.005)


def test_lyapunov_bound_fails_for_a_large_disturbance_rate(tmp_path, capsys):
    path = _design().write(tmp_path / "d.toml")
    assert main(["check", "wang2021", "--design", str(path), "--json", "--no-closed-loop",
                 "--disturbance-rate", "1e5"]) == 0
    out = json.loads(capsys.readouterr().out)
    rows = {c["name"]: c for c in out["checks"]}
    for kind in ("smc", "dvsmc"):
        r = rows[f"Lyapunov ({kind}, model ESO): epsilon > |G1 + E1| bound"]
        # advisory (sufficient, not necessary for a boundary-layer law): fails, reported
        assert not r["passed"] and not r["required"]
        assert "D = 1e+05 m/s^4" in r["detail"]


def test_discrete_eso_radius_is_exp_of_the_slowest_pole(model):
    r = {x.name: x for x in checks.check_design(model, _design(), closed_loop=False)}
    rho = r["discrete ESO (exact ZOH, Ts = 0.005 s): spectral radius < 1"]
    # bandwidth gains: every pole at -omega0 = -60 rad/s; 4-fold root, eigenvalue scatter 1e-4
    assert rho.value == pytest.approx(np.exp(-60.0 * 0.005), rel=1e-3)


def test_export_cli_writes_the_files(tmp_path, capsys):
    path = _design().write(tmp_path / "d.toml")
    out = tmp_path / "out"
    assert main(["export", "wang2021", "--lang", "python", "--out", str(out), "--design",
                 str(path), "--vectors", "2"]) == 0
    assert {p.name for p in out.iterdir()} == {"eha_controller.py", "manifest.json",
                                               "test_vectors.json"}
    assert "manifest" in capsys.readouterr().out


def test_cli_bad_inputs(tmp_path, capsys):
    path = _design().write(tmp_path / "d.toml")
    with pytest.raises(SystemExit):
        main(["export", "wang2021", "--lang", "fortran", "--out", str(tmp_path)])
    assert main(["export", "wang2021", "--lang", "c", "--out", str(tmp_path), "--design",
                 str(path), "--vectors", "0"]) == 2
    assert "--vectors must be >= 1" in capsys.readouterr().err
    assert main(["check", "wang2021", "--design", str(tmp_path / "missing.toml")]) == 2
    assert "not found" in capsys.readouterr().err
