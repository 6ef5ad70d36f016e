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
# # 1 · The EHA model, its plausibility and the derived third-order form
#
# A design study starts with the plant. This notebook answers four questions before any
# controller is designed:
#
# 1. **What are the numbers, and where do they come from?** The paper's Table 1 and Table 2,
#    with every value's source, in SI units.
# 2. **Is the parameter set physically plausible?** It is not, as printed: the elastic load
#    coefficient Ks = 8·10⁸ N/m makes every step of the paper unreachable. We quantify why and
#    what the default model `wang2021` assumes instead.
# 3. **What is the reduced form `z⃛ = g3·ω + A3·ẍ + A2·ẋ + A1·x + fd`** the sliding-mode laws
#    are built on? It is *derived* symbolically from the 5-state model and compared with the
#    paper's Eq. 8–10, which are wrong in several places (errata).
# 4. **Is the derivation right?** A numeric check against the third derivative of the position
#    along the 5-state vector field, by two routes that do not use the reduction.
#
# Finally the open-loop dynamics: poles of the linearised plant and the frequency response of
# the motor-speed → position path that the outer controller sees.
#
# Units: SI throughout (m, s, Pa, rad/s, A, V, N).

# %%
import os

import casadi as ca
import control
import matplotlib.pyplot as plt
import numpy as np
import sympy as sp
from IPython.display import Markdown, display
from scipy.integrate import solve_ivp

from eha_design import derived, errata, plant
from eha_design.params import load_model, parameter_keys, parameter_unit
from eha_design.report import markdown_table

EHA_QUICK = os.environ.get("EHA_QUICK") == "1"
RNG = np.random.default_rng(20210103)


def show_table(header, rows, digits=4):
    """Render a Markdown table (numbers to ``digits`` significant digits)."""
    display(Markdown(markdown_table(header, rows, digits)))


# %% [markdown]
# ## 1.1 Parameters and their sources
#
# Two model files ship with the toolkit: `wang2021_as_printed` holds Table 1 exactly as
# printed; `wang2021` (the default) differs in one value, the elastic load coefficient Ks,
# for the reason shown in §1.3. Every value carries its source in the file.

# %%
model = load_model("wang2021")
printed = load_model("wang2021_as_printed")
print(model.name, "-", model.source)
print(printed.name, "-", printed.source)

rows = []
for key in parameter_keys():
    a, b = model.value(key), printed.value(key)
    source = model.sources.get(key, "–")
    if len(source) > 110:
        source = source[:107] + "..."
    rows.append([f"`{key}`", parameter_unit(key), a, b if b != a else "same", source])
show_table(["parameter", "unit", "wang2021", "as printed", "source (wang2021)"], rows)

# %% [markdown]
# ## 1.2 Derived quantities
#
# What an engineer computes first from the parameters: the oil column's stiffness
# 4βe·A²/V0, the hydraulic natural frequency and damping (motor speed held), the electrical
# time constant L/R, the speed and voltage limits, what holding the 5 kN load costs, and the
# motor inertia reflected to the piston, Ja·(A/Dp)².

# %%
q, qp = derived.derived_quantities(model), derived.derived_quantities(printed)
skip = {"model_name", "open_loop_poles_rad_s"}
rows = []
for name, unit in derived.UNITS.items():
    if name in skip:
        continue
    rows.append([f"`{name}`", unit, getattr(q, name), getattr(qp, name)])
show_table(["quantity", "unit", "wang2021 (Ks = 0)", "as printed (Ks = 8e8 N/m)"], rows)

# %% [markdown]
# Two facts stand out even for the default model:
#
# * **Leakage is large.** The pump must turn at about a third of the speed needed for the
#   rated piston speed just to make up the leakage Lc·Δp at the holding pressure, and the motor
#   draws several amperes at standstill. A controller that cannot hold a non-zero motor speed
#   in steady state (a P-only position loop) sags under load.
# * **The motor dominates the inertia.** Reflected to the piston, the motor inertia is an order
#   of magnitude above the 243 kg load: the mass the controller accelerates is mostly rotor.

# %% [markdown]
# ## 1.3 Plausibility: why Ks = 8·10⁸ N/m is replaced
#
# `derived.plausibility` turns the numbers into quantified findings: *warning* for a
# parameter set that cannot do what it claims, *info* for facts the designer must know.

# %%
for m in (printed, model):
    display(Markdown(f"**{m.name}**"))
    findings = derived.plausibility(m)
    show_table(["severity", "code", "finding"],
               [[f.severity, f"`{f.code}`", f.message] for f in findings])

# %% [markdown]
# With the printed Ks the load spring is about 90× stiffer than the oil column, and the
# rated 11 MPa against the 5 kN load moves the piston only micrometres: none of the paper's
# 5/15/50 mm steps could be reached. The rig of Section 5.2 applies a constant 5000 N force,
# so the default model sets Ks = 0 (a pure force load) and says so in its `sources` table.
# Below: the pressure needed to hold each step position with either Ks.

# %%
steps = np.array(derived.PAPER_STEPS_M)
show_table(
    ["step [mm]", "Δp needed, wang2021 [MPa]", "Δp needed, as printed [MPa]", "rated [MPa]"],
    [[1e3 * s, derived.pressure_needed_for_position(model, s) / 1e6,
      derived.pressure_needed_for_position(printed, s) / 1e6, model.ratings.pressure / 1e6]
     for s in steps],
)

# %% [markdown]
# ## 1.4 The symbolic 5-state model
#
# States x = [x, ẋ, Δp, ω, i] (position m, velocity m/s, pressure difference Pa, motor speed
# rad/s, current A), input U [V]; exogenous load force F_L, friction F_f [N] and unmodelled flow
# loss Q_un [m³/s] (a *flow* lost from the pump delivery here; the paper's Eq. 6 adds it as a
# pressure rate). The load torque enters as −Dp·Δp (Eq. 6; Eq. 1 prints a + sign, an erratum).

# %%
f = plant.rhs()
RATE_UNITS = ("m/s", "m/s²", "Pa/s", "rad/s²", "A/s")
for k, (name, unit) in enumerate(zip(plant.STATE_NAMES, RATE_UNITS, strict=True)):
    lhs = sp.Symbol(rf"\dot{{x}}_{k + 1}")
    display(Markdown(f"d{name}/dt [{unit}]:"))
    display(sp.Eq(lhs, f[k]))

# %% [markdown]
# ## 1.5 The derived reduced form beside the printed Eq. 8–10
#
# With z = [x, ẋ, ẍ] and the motor speed u = ω as virtual input,
# `plant.reduced_form()` differentiates the acceleration ẋ2 along the vector field, eliminates
# Δp through z3 = ẋ2(x), and reads off the coefficients of u, z3, z2, z1; the rest is fd. Nothing
# of it is typed in. `plant.printed_reduced_form()` is the paper's text, transcribed.

# %%
red = plant.reduced_form()
red_printed = plant.printed_reduced_form()
for name in ("g3", "A1", "A2", "A3", "fd"):
    display(Markdown(f"**{name}** — derived, then as printed (Eq. 8–10):"))
    display(sp.Eq(sp.Symbol(name), red.as_dict()[name]))
    display(sp.Eq(sp.Symbol(name + r"_{\mathrm{printed}}"), red_printed.as_dict()[name]))

# %% [markdown]
# The errata report compares the two symbolically (difference, ratio, and a dimensional check
# in which every symbol is replaced by its SI dimension) and evaluates both for the model.

# %%
items = errata.errata_report(model)
show_table(
    ["coef.", "where", "printed value", "derived value", "unit", "verdict"],
    [[i.key, i.where, i.printed_value, i.derived_value, i.unit, i.verdict] for i in items[:6]],
)

# %% [markdown]
# The factor 4 of the chamber gain 4βe/V0 is missing throughout the printed equations, so the
# printed g3 is exactly a quarter of the derived one: a law built on Eq. 8 commands four times
# the motor speed it should. The printed fd puts the force *rate* where the force belongs, which
# the unit check catches (m/s⁴ instead of m/s³).
#
# Numbers for the default model (constant 5 kN load, Q_un = 0):

# %%
num = red.numeric(model)
units = errata.COEFFICIENT_UNITS
show_table(["coefficient", "value", "unit"],
           [[k, float(v), units[k]] for k, v in num.items()])

# %% [markdown]
# ## 1.6 Numeric check of the reduction
#
# The reduced form claims that along every trajectory of the 5-state model
# `x⃛ = g3·ω + A3·ẍ + A2·ẋ + A1·x + fd`. Two checks that do not use the reduction:
#
# * **Jacobian route.** With time-varying loads, `x⃛ = d(ẋ2)/dt = ∇ẋ2 · f(x) + ∂ẋ2/∂F_L · Ḟ_L +
#   ∂ẋ2/∂F_f · Ḟ_f`, evaluated with the CasADi Jacobian of the plant function (generated from
#   the same `rhs()`, but no symbolic elimination), at random states, loads, load rates and flow
#   losses, for both models (Ks = 0 and Ks = 8·10⁸ N/m, where A1 ≠ 0).
# * **Trajectory route.** Integrate the 5-state ODE forward and backward a short time h from a
#   random state (constant load) and take the central difference of the acceleration.

# %%
xs, Fs = ca.SX.sym("x", 5), ca.SX.sym("F", 2)
p_sym = ca.SX.sym("p", len(plant.DYNAMIC_KEYS))
q_sym = ca.SX.sym("q")
dx_sym = plant.plant_function()(xs, ca.SX.sym("U"), p_sym, Fs[0], Fs[1], q_sym)[0]
# acceleration's gradient w.r.t. the state and the two forces (U does not enter the acceleration)
grad = ca.Function("grad", [xs, Fs, p_sym, q_sym],
                   [ca.jacobian(dx_sym[1], xs), ca.jacobian(dx_sym[1], Fs)])


def jerk_jacobian(m, x, FL, Ff, dFL, dFf, Qun):
    p = plant.parameter_vector(m)
    dx = np.asarray(plant.plant_function()(x, 0.0, p, FL, Ff, Qun)[0], dtype=float).ravel()
    gx, gF = (np.asarray(a, dtype=float).ravel() for a in grad(x, [FL, Ff], p, Qun))
    return gx @ dx + gF @ [dFL, dFf]


def jerk_reduced(m, x, FL, Ff, dFL, dFf, Qun):
    subs = plant.parameter_subs(m)
    subs.update({plant.F_L: FL, plant.F_f: Ff, plant.dF_L: dFL, plant.dF_f: dFf,
                 plant.Q_un: Qun})
    c = {k: float(v.subs(subs)) for k, v in red.as_dict().items()}
    acc = plant.rhs_numeric(0.0, x, 0.0, m, FL, Ff, Qun)[1]
    return c["g3"] * x[3] + c["A3"] * acc + c["A2"] * x[1] + c["A1"] * x[0] + c["fd"]


n_points = 5 if EHA_QUICK else 50
rows, worst = [], 0.0
for m in (model, printed):
    for _ in range(n_points):
        x = np.array([RNG.uniform(0, 0.1), RNG.uniform(-0.3, 0.3), RNG.uniform(-11e6, 11e6),
                      RNG.uniform(-1000, 1000), RNG.uniform(-30, 30)])
        FL, Ff = RNG.uniform(-12e3, 12e3), RNG.uniform(0, 500)
        dFL, dFf, Qun = RNG.uniform(-1e5, 1e5), RNG.uniform(-1e3, 1e3), RNG.uniform(-1e-5, 1e-5)
        a = jerk_jacobian(m, x, FL, Ff, dFL, dFf, Qun)
        b = jerk_reduced(m, x, FL, Ff, dFL, dFf, Qun)
        worst = max(worst, abs(a - b) / max(abs(a), 1.0))
    rows.append([m.name, n_points, f"{a:.6g}", f"{b:.6g}", worst])
show_table(["model", "random points", "x⃛ Jacobian (last point) [m/s³]",
            "x⃛ reduced form [m/s³]", "worst relative difference"], rows)
# Both routes evaluate the same floating-point quantities in a different order: agreement to
# ~1e-9 relative (cancellation between the large A2*v and g3*omega terms) is the expected level.
assert worst < 1e-8, worst

# %%
def jerk_trajectory(m, x0, h=1e-6):
    """Central difference of the acceleration along the integrated 5-state trajectory."""
    def fun(t, x):
        return plant.rhs_numeric(t, x, 100.0, m)

    acc = []
    for span in ((0.0, h), (0.0, -h)):
        sol = solve_ivp(fun, span, x0, method="DOP853", rtol=1e-13, atol=1e-15)
        acc.append(plant.rhs_numeric(0.0, sol.y[:, -1], 100.0, m)[1])
    return (acc[0] - acc[1]) / (2 * h)


rows = []
for m in (model, printed):
    x0 = np.array([0.02, 0.05, 5e6, 300.0, 6.0])
    a = jerk_trajectory(m, x0)
    b = jerk_reduced(m, x0, m.load.force, m.load.static_friction, 0.0, 0.0, 0.0)
    rows.append([m.name, a, b, abs(a - b) / abs(b)])
show_table(["model", "x⃛ central difference [m/s³]", "x⃛ reduced form [m/s³]",
            "relative difference"], rows, digits=8)
assert all(r[3] < 1e-4 for r in rows), rows

# %% [markdown]
# The central difference has truncation error O(h²·x⁽⁵⁾) and integration error of the order of
# the tolerances; a relative agreement of 1e-5 or better confirms the reduction independently
# of the symbolic machinery (the stiff Ks = 8·10⁸ N/m model has much faster dynamics and so a
# larger truncation error for the same h).

# %% [markdown]
# ## 1.7 Open-loop dynamics
#
# `plant.linearize` linearises the 5-state model at the holding point (at rest at x = 0 holding
# the load). The model is linear in the states, so the holding point fixes only the operating
# values. The integrator pole at 0 is the position; the two complex pairs are the hydraulic
# (pressure–velocity) mode coupled with the motor's mechanical and electrical dynamics.

# %%
lin, lin_p = plant.linearize(model), plant.linearize(printed)
rows = []
for m, sys in ((model, lin), (printed, lin_p)):
    for pole in sorted(np.linalg.eigvals(sys.A), key=lambda z: (abs(z), z.imag)):
        wn = abs(pole)
        zeta = -pole.real / wn if wn > 0 else float("nan")
        rows.append([m.name, f"{pole.real:.4g} {'+' if pole.imag >= 0 else '-'} "
                     f"{abs(pole.imag):.4g}j", wn, wn / (2 * np.pi), zeta])
show_table(["model", "pole [1/s]", "|p| [rad/s]", "|p| [Hz]", "ζ [-]"], rows)

fig, ax = plt.subplots(figsize=(7, 4.5))
for (m, sys), marker in (((model, lin), "x"), ((printed, lin_p), "+")):
    poles = np.linalg.eigvals(sys.A)
    ax.plot(poles.real, poles.imag, marker, markersize=10, mew=2, linestyle="none",
            label=f"{m.name} (Ks = {m.load.stiffness:.3g} N/m)")
ax.axvline(0.0, color="k", linewidth=0.8)
ax.axhline(0.0, color="k", linewidth=0.8)
ax.set_xlabel("Re(p) [1/s]")
ax.set_ylabel("Im(p) [rad/s]")
ax.set_title("Open-loop poles of the linearised 5-state plant (input U)")
ax.grid(True, alpha=0.4)
ax.legend()
plt.show()

# %% [markdown]
# ### The motor-speed → position path
#
# The outer controller (SMC, DV-SMC or the PID position loop) commands a motor speed; the
# plant it sees is ω → x. Two routes give its transfer function:
#
# * from the reduced form: `x/ω = g3 / (s³ − A3·s² − A2·s − A1)`;
# * from the linearised 5-state model: the (x, v, Δp) block driven by the ω column of A.
#
# They must coincide (the reduced form is exact for this model, not an approximation); the
# figure overlays them for both models.
# (The printed model's mode is at ~1800 rad/s with ζ ≈ 0.002: the grid below must resolve it.)

# %%
omega = np.geomspace(1.0, 1e4, 4000)
fig, (am, ap) = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
for m, sys, color in ((model, lin, "C0"), (printed, lin_p, "C1")):
    c = {k: float(v) for k, v in red.numeric(m).items()}
    g_red = control.tf([c["g3"]], [1.0, -c["A3"], -c["A2"], -c["A1"]])
    g_lin = control.ss(sys.A[:3, :3], sys.A[:3, 3:4], [[1.0, 0.0, 0.0]], [[0.0]])
    for g, style, label in ((g_red, "-", "reduced form"), (g_lin, "--", "5-state block")):
        resp = np.asarray(g(1j * omega)).ravel()
        am.loglog(omega, np.abs(resp), style, color=color, label=f"{m.name}: {label}")
        ap.semilogx(omega, np.degrees(np.unwrap(np.angle(resp))), style, color=color)
    dev = np.max(np.abs(np.asarray(g_red(1j * omega)).ravel()
                        / np.asarray(g_lin(1j * omega)).ravel() - 1))
    print(f"{m.name}: max relative difference of the two routes on the grid: {dev:.2e}")
am.set_ylabel("|x/ω| [m/rad]")
ap.set_ylabel("Phase [deg]")
ap.set_xlabel("Frequency [rad/s]")
am.set_title("Motor speed → piston position")
for ax in (am, ap):
    ax.grid(True, which="both", alpha=0.3)
am.legend(fontsize="small")
plt.show()

# %% [markdown]
# With Ks = 0 the path is an integrator (Dp/A per rad of motor rotation, less the leakage)
# with the hydraulic mode near 190 rad/s on top (ζ ≈ 0.46, damped mostly by the leakage, see
# the table of §1.2): a position controller with a crossover well below it sees an
# integrator. With the printed Ks the low-frequency gain is finite and tiny — the spring
# holds the piston — and the resonance moves up by an order of magnitude, almost undamped: a
# different plant altogether, which is why the rest of the study uses `wang2021`.
