# ---
# jupyter:
#   jupytext:
#     formats: ipynb,py:percent
#     text_representation:
#       extension: .py
#       format_name: percent
#       format_version: '1.3'
#       jupytext_version: 1.19.7
#   kernelspec:
#     display_name: Python 3
#     language: python
#     name: python3
# ---

# %% [markdown]
# # 2 · Control-law derivation and the stability checks
#
# The sliding-mode laws of the paper are not typed in: they follow from two choices, the
# sliding surface σ(e, ė, ë) and the reaching law σ̇ = r(σ), once the reduced model
# `z⃛ = g3·u + A3·z3 + A2·z2 + A1·z1 + fd` of notebook 1 is known. This notebook
#
# 1. derives the classical SMC (Eq. 12–14) and the damping-variable DV-SMC (Eq. 19–21) laws
#    symbolically and checks that substituting them back gives σ̇ = r(σ) *exactly*;
# 2. shows the printed Eq. 21 beside the derived law and proves it drives σ away from zero
#    (σσ̇ > 0 arbitrarily close to the surface);
# 3. states the Routh–Hurwitz conditions of the sliding surface and of the extended state
#    observer (ESO) in symbols, and maps where the printed ESO gain τ·l1 is unstable;
# 4. forms the Lyapunov functions and the reaching-gain bound under observer errors;
# 5. runs the complete design check of the default design and exports the laws and the ESO
#    to C, compiles them with gcc and compares them with the Python evaluation.
#
# Units (SI): e [m], ωn [rad/s], δ [1/m²], ε [m/s³], φ [m/s²]; u is the motor-speed
# reference [rad/s].

# %%
import ctypes
import dataclasses
import json
import os
import shutil
import subprocess
import tempfile
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
import sympy as sp
from IPython.display import Markdown, display

from eha_design import checks, errata, export, lyapunov, observer, stability
from eha_design import laws as L
from eha_design.design import design_for
from eha_design.params import load_model
from eha_design.report import markdown_table

EHA_QUICK = os.environ.get("EHA_QUICK") == "1"
RNG = np.random.default_rng(20210103)


def show_table(header, rows, digits=4):
    """Render a Markdown table (numbers to ``digits`` significant digits)."""
    display(Markdown(markdown_table(header, rows, digits)))


model = load_model("wang2021")
design = design_for(model)
cm = dict(zip(L.MODEL_COEFFS, L.model_coefficients(model), strict=True))
print("model coefficients:", {k.name: round(float(v), 4) for k, v in cm.items()})
print("design:", design.source)

# %% [markdown]
# ## 2.1 Surfaces and reaching laws
#
# With e = z1 − xd (position error), the classical surface is σ = ë + 2ξωn·ė + ωn²·e; the
# damping-variable surface replaces the constant 2ξωn by
# γ(e) = 2ωn(ξmin + ξmax/(1 + δe²)), so the damping ratio moves from ξmin + ξmax at e = 0 to
# ξmin at large |e|.

# %%
E_DOT, E_DDOT = sp.Symbol(r"\dot{e}"), sp.Symbol(r"\ddot{e}")
PRETTY = {L.E1: E_DOT, L.E2: E_DDOT}


def pretty(expr):
    """The error symbols e_dot, e_ddot written with dots, for display."""
    return expr.xreplace(PRETTY)


smc_surface, dv_surface = L.classical_surface(), L.dv_surface()
display(sp.Eq(sp.Symbol(r"\sigma_{SMC}"), pretty(smc_surface.sigma)))
display(sp.Eq(sp.Symbol(r"\sigma_{DV}"), pretty(dv_surface.sigma)))
display(sp.Eq(sp.Symbol(r"\gamma(e)"), L.gamma()))
for kind in ("sign", "sat", "exponential"):
    display(sp.Eq(sp.Symbol(rf"\dot\sigma_{{\mathrm{{{kind}}}}}"), L.reaching_law(kind).rate))

# %% [markdown]
# ## 2.2 Deriving the laws
#
# `laws.derive_law` differentiates σ along the reduced model,
# `σ̇ = σ_e·ė + σ_ė·ë + σ_ë·(g3·u + A3·z3 + A2·z2 + A1·z1 + fd − x⃛d)`, which is affine in u, and
# solves σ̇ = r(σ) for u. To read the result, write it as
# `g3·u* = x⃛d − h(z) + R(e, ė, ë)` with the model drift h = A1z1 + A2z2 + A3z3 + fd, and
# express the remainder R in the error coordinates (sign reaching law, S_σ = sign σ):

# %%
S = sp.Symbol(r"S_\sigma")
h_drift = L.A1 * L.z1 + L.A2 * L.z2 + L.A3 * L.z3 + L.fd
to_errors = {L.z1: L.xd + L.E0, L.z2: L.xd1 + L.E1, L.z3: L.xd2 + L.E2}
true_states = {L.zh1: L.z1, L.zh2: L.z2, L.zh3: L.z3, L.zh4: L.fd}


def remainder(u_law):
    """R = g3 u - x_d''' + h in error coordinates, with sign(sigma) written as S."""
    r = sp.expand(L.g3 * u_law - L.xd3 + h_drift).xreplace(to_errors)
    return sp.expand(sp.simplify(r.replace(sp.sign, lambda arg: S)))


smc = L.smc_law("sign")
dv = L.dvsmc_law("sign")
R_smc, R_dv = remainder(smc.u_exact), remainder(dv.u_exact)
display(Markdown("**SMC**:"))
display(sp.Eq(sp.Symbol("R_{SMC}"), pretty(R_smc)))

# The DV-SMC remainder against its textbook form in gamma and gamma' = d gamma / d e:
g_fn, dg_fn = sp.Function(r"\gamma")(L.E0), sp.Function(r"\gamma'")(L.E0)
R_dv_form = -L.omega_n**2 * L.E1 - g_fn * L.E2 - dg_fn * L.E1**2 - L.epsilon * S
check = sp.simplify(R_dv - R_dv_form.subs({g_fn: L.gamma(), dg_fn: sp.diff(L.gamma(), L.E0)}))
assert check == 0, check
display(Markdown("**DV-SMC** (the derived remainder equals, symbolically):"))
display(sp.Eq(sp.Symbol("R_{DV}"), pretty(R_dv_form)))
display(sp.Eq(dg_fn, sp.factor(sp.diff(L.gamma(), L.E0))))

# %% [markdown]
# **Check: substituting the law back gives the reaching law.** For every surface and reaching
# law, σ̇(u*) − r(σ) simplifies to zero symbolically (not merely at sample points).

# %%
rows = []
for surface, derive in ((smc_surface, L.smc_law), (dv_surface, L.dvsmc_law)):
    for kind in ("sign", "sat", "exponential"):
        law = derive(kind)
        closed = L.surface_rate(surface, law.u_exact)
        target = law.reaching.rate.subs(L.sigma, surface.sigma.subs(L.ERRORS))
        residual = sp.simplify(closed - target)
        rows.append([surface.name, kind, str(residual)])
        assert residual == 0, (surface.name, kind, residual)
show_table(["surface", "reaching law", "σ̇(u*) − r(σ), simplified"], rows)

# %% [markdown]
# ## 2.3 The printed Eq. 21 beside the derived law
#
# docs/equations.md §3 lists the slips of the printed Eq. 21: δ missing in γ', ė for ė², the
# sign of γ' flipped, γ·ė for −γ·ë, +ωn²·ė, and +ε·sign(σ) outside g3⁻¹. The printed law in the
# observer's estimates ẑ, then its difference from the derived law:

# %%
u_eq21 = L.printed_eq21("sign")
display(sp.Eq(sp.Symbol(r"u^*_{\mathrm{Eq.\,21}}"), u_eq21))
items = {i.key: i for i in errata.errata_report(model)}
display(Markdown(r"The errata report's difference $g_3(u_\mathrm{printed} - u_\mathrm{derived})$ "
                 r"(it must vanish for the law to be right):"
                 + "\n\n$$" + items["eq21"].details["difference_latex"] + "$$"))

# %% [markdown]
# **σσ̇ under the printed law.** Put the state on the error point e = ė = 0, ë = s, where
# σ = s: arbitrarily close to the sliding surface for small s. With exact estimates the printed
# law gives, along the true reduced model (`lyapunov.printed_law_counterexample`):

# %%
cex = lyapunov.printed_law_counterexample("eq21")
s = sp.Symbol("s", real=True)
display(sp.Eq(sp.Symbol(r"\sigma\dot\sigma\,|_{\mathrm{Eq.\,21}}"), cex.Vdot))
display(Markdown(r"which is $> 0$ for every $s \neq 0$: **σ is pushed away from the surface on "
                 r"both sides**, so the loop cannot converge. The derived law gives "
                 r"$\sigma\dot\sigma = -\varepsilon|\sigma|$."))

# %% [markdown]
# A direct numeric check, independent of that helper: substitute the printed and the derived
# laws (true states) into σ̇ along the reduced model and evaluate σσ̇ at random points near the
# surface (|σ| ≤ 1 mm/s², |e| ≤ 50 mm, |ė| ≤ 0.2 m/s) with the default design's gains.

# %%
gains = {L.omega_n: design.dvsmc.omega_n, L.xi_min: design.dvsmc.xi_min,
         L.xi_max: design.dvsmc.xi_max, L.delta: design.dvsmc.delta,
         L.epsilon: design.dvsmc.epsilon}
sig = dv_surface.sigma.subs(L.ERRORS)
vdot_fns = {}
for name, u_law in (("Eq. 21 printed", L.printed_eq21("sign").xreplace(true_states)),
                    ("derived", dv.u_exact)):
    step_ref = {L.xd1: 0, L.xd2: 0, L.xd3: 0}  # a step reference at rest
    vdot = (sig * L.surface_rate(dv_surface, u_law)).xreplace({**gains, **cm, **step_ref})
    vdot_fns[name] = sp.lambdify([L.z1, L.z2, L.z3, L.xd, L.fd], vdot, "numpy")

n = 200 if EHA_QUICK else 5000
e, edot = RNG.uniform(-0.05, 0.05, n), RNG.uniform(-0.2, 0.2, n)
sigma_target = RNG.uniform(-1e-3, 1e-3, n)
g_e = 2 * gains[L.omega_n] * (gains[L.xi_min] + gains[L.xi_max] / (1 + gains[L.delta] * e**2))
eddot = sigma_target - g_e * edot - gains[L.omega_n] ** 2 * e  # puts the point at sigma_target
xd_val, fd_val = 0.05, -3528.8
rows = []
for name, fn in vdot_fns.items():
    v = fn(xd_val + e, edot, eddot, xd_val, fd_val)
    rows.append([name, n, 100 * np.mean(v > 0), float(np.max(v))])
show_table(["law", "points", "share with σσ̇ > 0 [%]", "max σσ̇ [m²/s⁵]"], rows)

# %%
s_grid = np.linspace(-0.05, 0.05, 401)
vd_printed = sp.lambdify(s, cex.Vdot.xreplace({**gains, **cm}), "numpy")(s_grid)
vd_derived = -gains[L.epsilon] * np.abs(s_grid)
fig, ax = plt.subplots(figsize=(7, 4))
ax.plot(s_grid, vd_printed, label="Eq. 21 as printed")
ax.plot(s_grid, vd_derived, label="derived law")
ax.axhline(0.0, color="k", linewidth=0.8)
ax.set_xlabel("σ = ë at e = ė = 0 [m/s²]")
ax.set_ylabel("V̇ = σσ̇ [m²/s⁵]")
ax.set_title(f"Lyapunov derivative near the surface (ε = {gains[L.epsilon]:g} m/s³)")
ax.grid(True, alpha=0.4)
ax.legend()
plt.show()

# %% [markdown]
# ## 2.4 Routh–Hurwitz conditions in symbols
#
# **Sliding surface.** On σ = 0 the error obeys ë + D·ė + K·e = 0, characteristic polynomial
# s² + D·s + K. For the classical surface D = 2ξωn, K = ωn²; for the DV surface D = γ(e) varies
# between its limits, so the conditions are checked at both ends (and a Lyapunov argument,
# §2.5, covers everything in between).

# %%
for what, coeffs in (("SMC surface", stability.sliding_surface_polynomial(L.xi, L.omega_n)),
                     ("DV surface at e = 0", [1, 2 * L.omega_n * (L.xi_min + L.xi_max),
                                              L.omega_n**2]),
                     ("DV surface as |e| → ∞", [1, 2 * L.omega_n * L.xi_min, L.omega_n**2])):
    conds = stability.hurwitz_conditions(coeffs)
    display(Markdown(f"**{what}**: " + ", ".join(f"${sp.latex(c.expr)} > 0$" for c in conds)))

# %% [markdown]
# **ESO.** The fourth-order observer's error polynomial with gains l_i/τ^i is
# s⁴ + (l1/τ)s³ + (l2/τ²)s² + (l3/τ³)s + l4/τ⁴; its roots are those of
# s⁴ + l1s³ + l2s² + l3s + l4 divided by τ. Routh–Hurwitz for a quartic:

# %%
l_sym = sp.symbols("l1:5", positive=True)
tau = sp.Symbol("tau", positive=True)
for name, poly in (("corrected, l1/τ", stability.eso_polynomial(l_sym, tau)),
                   ("printed, τ·l1", stability.eso_polynomial_as_printed(l_sym, tau))):
    display(Markdown(f"**ESO {name}**: coefficients "
                     + ", ".join(f"${sp.latex(c)}$" for c in poly)))
    for c in stability.hurwitz_conditions(poly):
        display(Markdown(f"- `{c.name}`: ${sp.latex(c.expr)} > 0$"))

# %% [markdown]
# With the bandwidth parameterisation l = [4ω0, 6ω0², 4ω0³, ω0⁴] (all roots at −ω0/τ), the
# corrected conditions hold for every τ > 0. For the printed τ·l1 the last condition depends on
# τ alone; solving it gives the only τ window in which the printed observer is stable:

# %%
w0 = sp.Symbol("omega_0", positive=True)
printed_bw = stability.eso_polynomial_as_printed(stability.bandwidth_gains(w0), tau)
conds = stability.hurwitz_conditions(printed_bw)
for c in conds:
    display(Markdown(f"- `{c.name}`: ${sp.latex(sp.factor(c.expr))} > 0$"))
# Each condition times a positive power of tau and omega_0 is a polynomial in tau: solve them
# on the real line and intersect with tau > 0.
t_real = sp.Symbol("t", real=True)
window = sp.Interval.open(0, sp.oo)
for c in conds:
    poly_form = sp.factor(c.expr * tau**6 / w0**6).subs(tau, t_real)
    window = window & sp.solve_univariate_inequality(poly_form > 0, t_real, relational=False)
display(Markdown(f"Printed ESO Hurwitz exactly for τ ∈ ${sp.latex(window)}$ "
                 f"≈ ({float(window.start):.4f}, {float(window.end):.4f}), whatever ω0."))

# %%
omega0 = design.observer.omega0
taus = np.geomspace(0.05, 5.0, 120 if EHA_QUICK else 600)
max_re = {"printed τ·l1": [], "corrected l1/τ": []}
bw = [float(g) for g in stability.bandwidth_gains(omega0)]
for t_ in taus:
    for name, builder in (("printed τ·l1", stability.eso_polynomial_as_printed),
                          ("corrected l1/τ", stability.eso_polynomial)):
        coeffs = [float(c) for c in builder(bw, t_)]
        max_re[name].append(np.roots(coeffs).real.max())
fig, ax = plt.subplots(figsize=(7.5, 4.2))
for name, vals in max_re.items():
    ax.semilogx(taus, vals, label=name)
ax.axhline(0.0, color="k", linewidth=0.8)
ax.axvspan(float(window.start), float(window.end), color="C2", alpha=0.15,
           label="printed ESO stable")
ax.set_yscale("symlog", linthresh=10.0)
ax.set_xlabel("τ [-]")
ax.set_ylabel("max Re(root) [1/s]")
ax.set_title(f"ESO error poles vs τ (bandwidth gains, ω0 = {omega0:g} rad/s)")
ax.grid(True, which="both", alpha=0.3)
ax.legend()
plt.show()

# %% [markdown]
# The paper states 0 < τ < 1 for its observer; with τ·l1 the whole range τ < √2 − 1 ≈ 0.41 of
# it gives right-half-plane poles. With l1/τ (the corrected gain) every τ is stable and τ
# simply scales the observer bandwidth ω0/τ.

# %% [markdown]
# ## 2.5 Lyapunov functions
#
# **Reaching.** V = σ²/2 with the derived law substituted along the exact model
# (`lyapunov.reaching_rate`): the residual σ̇ − r(σ) and V̇.

# %%
rows = []
for kind in ("smc", "dvsmc"):
    for reaching in ("sign", "sat", "exponential"):
        r = lyapunov.reaching_rate(kind, reaching)
        rows.append([kind, reaching, f"${sp.latex(r.residual)}$", f"${sp.latex(r.Vdot)}$",
                     f"${sp.latex(r.Vdot_layer)}$" if r.Vdot_layer is not None else "–"])
show_table(["surface", "reaching", "σ̇ − r(σ)", "V̇", "V̇ inside |σ| ≤ φ"], rows)

# %% [markdown]
# **Sliding.** On σ = 0, W = (ė² + ωn²e²)/2 gives W' = −γ(e)·ė² (`lyapunov.surface_lyapunov`):
# the DV surface is stable for every γ(e) > 0, i.e. ξmin ≥ 0 with ξmin + ξmax > 0 — whatever
# the value of δ.

# %%
for kind in ("smc", "dvsmc"):
    W, Wdot = lyapunov.surface_lyapunov(kind)
    display(Markdown(f"**{kind}**: $W = {sp.latex(W)}$, $\\dot W = {sp.latex(Wdot)}$"))

# %% [markdown]
# **With observer errors** the law sees ẑ instead of z, and
# σ̇ = r(σ̂) + G1 + E1 (docs/equations.md §5): the reaching gain must exceed a bound on |G1 + E1|.
# `lyapunov.epsilon_bound` bounds the ESO errors by the L1 norm of the error dynamics' impulse
# response times the rate D of the estimated disturbance. Under the model's constant load
# D = 0 (the errors decay to zero), so the bound only bites for a changing load; below, the ε
# needed against load-force ramps of the given rate, compared with the default design's ε.

# %%
rates = [0.0, 1e4, 1e5] if EHA_QUICK else [0.0, 1e3, 1e4, 3e4, 1e5, 3e5]
rows = []
for rate in rates:
    D = lyapunov.disturbance_rate_bound(model, design.observer.variant, load_rate=rate)
    for kind in ("smc", "dvsmc"):
        b = lyapunov.epsilon_bound(model, design, kind, disturbance_rate=D)
        rows.append([rate, D, kind, b.required, b.epsilon, "yes" if b.passed else "NO"])
show_table(["Ḟ_L [N/s]", "D [m/s⁴]", "law", "ε needed [m/s³]", "ε design [m/s³]", "ε > bound"],
           rows)

# %% [markdown]
# ## 2.6 The design check of the default design
#
# `checks.check_design` collects every condition with its value and verdict: surface and ESO
# Hurwitz conditions, the discrete ESO at the 200 Hz sample rate, the discrete reaching law,
# the Lyapunov bound, and advisory sampling rules of thumb (`required = no`).

# %%
results = checks.check_design(model, design)
show_table(["condition", "value", "passed", "required", "detail"],
           [[r.name, r.value, "yes" if r.passed else "NO", "yes" if r.required else "no",
             r.detail if len(r.detail) < 160 else r.detail[:157] + "..."] for r in results])
failed = checks.failures(results)
print(f"{len(results)} conditions, {len(failed)} required failed")

# %% [markdown]
# A Hurwitz verdict says nothing about *how* stable. The ESO's error poles for the design's
# observer variant, with the gains placed as the design says (`placement`: "base" puts the
# roots of s⁴ + l1s³ + l2s² + l3s + l4 at −ω0, the paper's reading; "error" puts the
# estimation-error poles themselves at −ω0/τ). With the "model" variant the two differ, and
# the slowest error pole sets how fast the estimates recover from a disturbance.

# %%
cm_vec = L.model_coefficients(model)
rows = []
for placement in ("base", "error"):
    obs_p = dataclasses.replace(design.observer, placement=placement)
    Lv = observer.observer_gains(obs_p, cm_vec)
    poles = np.linalg.eigvals(observer.error_matrix_numeric(obs_p.variant, cm_vec, Lv))
    rows.append([placement + (" (design)" if placement == design.observer.placement else ""),
                 obs_p.variant, ", ".join(f"{v:.4g}" for v in Lv),
                 ", ".join(f"{p.real:.4g}{p.imag:+.3g}j" for p in sorted(poles, key=abs)),
                 float(np.max(poles.real))])
show_table(["placement", "variant", "L = l_i/τ^i", "error poles [1/s]", "slowest Re [1/s]"],
           rows)

# %% [markdown]
# ## 2.7 Export to C, compile, compare with Python
#
# `export.export` writes the laws (continuous and sampled-data), the ESO right-hand side and
# its exact-ZOH step as C99 from the same SymPy expressions, with a manifest and seeded test
# vectors computed by the Python callables. We compile the C with gcc (warnings as errors)
# into a shared library, call every function through ctypes on the test vectors, and compare.

# %%
tmp = Path(tempfile.mkdtemp(prefix="eha_export_"))
paths = export.export(model, design, "c", tmp)
print({k: p.name for k, p in paths.items()})
c_text = paths["c"].read_text()
start = c_text.index("int eha_smc_law(")
print(c_text[start:start + 900], "...")

# %%
gcc = shutil.which("gcc")
if gcc is None:
    print("gcc not found: the compile check is skipped")
else:
    lib_path = tmp / "libeha.so"
    cmd = [gcc, "-std=c99", "-O2", "-Wall", "-Wextra", "-pedantic", "-Werror", "-fPIC",
           "-shared", "-o", str(lib_path), str(paths["c"]), "-lm"]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    print(" ".join(cmd[:8]), "...: exit", proc.returncode, proc.stderr[:500])
    assert proc.returncode == 0
    lib = ctypes.CDLL(str(lib_path))
    vectors = json.loads(paths["test_vectors"].read_text())["functions"]
    pyfns = export.python_functions(model, design)
    rows = []
    for name, cases in vectors.items():
        fn = getattr(lib, name)
        fn.restype = ctypes.c_int
        n_out = len(pyfns[name].outputs)
        worst = 0.0
        for case in cases:
            inp = (ctypes.c_double * len(case["in"]))(*case["in"])
            out = (ctypes.c_double * n_out)()
            assert fn(inp, out) == 0
            c_out = np.array(out[:])
            ref = np.array(pyfns[name].python(case["in"]))
            worst = max(worst, float(np.max(np.abs(c_out - ref) / np.maximum(np.abs(ref), 1.0))))
        rows.append([f"`{name}`", len(cases), worst])
    show_table(["function", "test vectors", "max |C − Python| / max(|Python|, 1)"], rows)
    # Same expressions, double precision, different operation order (cse): agreement to
    # ~1e-12 relative is expected; 1e-9 leaves room for cancellation in the sampled laws.
    assert max(r[2] for r in rows) < 1e-9
shutil.rmtree(tmp, ignore_errors=True)
