"""Tests of eha_design.results (SimResult) and of the figures eha_design.plots draws from it."""

import dataclasses
import json
import math

import matplotlib

matplotlib.use("Agg")  # headless: the plots must work without a display

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

from eha_design import plots  # noqa: E402
from eha_design.errors import ParameterError  # noqa: E402
from eha_design.metrics import StepMetrics, TrackingMetrics  # noqa: E402
from eha_design.results import STATE_NAMES, SimResult  # noqa: E402


@dataclasses.dataclass(frozen=True)
class _Design:
    omega_n: float
    gains: tuple


def make_result(reference="step", n=801, controller="DV-SMC", scale=1.0):
    """A synthetic run with every kind of field, values of realistic magnitude."""
    rng = np.random.default_rng(3)
    t = np.linspace(0.0, 2.0, n)
    if reference == "step":
        xd = np.full(n, 0.015)
        x = 0.015 * (1.0 - np.exp(-t / (0.1 * scale)))
    else:
        xd = 0.01 * np.sin(2 * np.pi * t)
        x = 0.01 * np.sin(2 * np.pi * t - 0.1)
    states = {
        "x": x,
        "v": np.gradient(x, t),
        "dp": 4.4e6 + 1e5 * rng.standard_normal(n),
        "omega": 150.0 * np.exp(-t),
        "i": 20.0 * np.cos(5 * t),
    }
    voltage = np.clip(300.0 * np.exp(-3 * t), -270.0, 270.0)
    outputs = {
        "u_star": states["omega"] * 1.05,
        "i_ref": states["i"] + 0.1,
        "voltage": voltage,
        "x_meas": x + 1e-6 * rng.standard_normal(n),
        "z_hat": np.column_stack([x, states["v"], np.gradient(states["v"], t), 0.0 * t]),
        "sigma": 1e-3 * np.exp(-t),
    }
    flags = {"voltage_saturated": voltage >= 270.0, "current_limited": np.zeros(n, bool)}
    return SimResult(
        time=t,
        states=states,
        reference=xd,
        outputs=outputs,
        flags=flags,
        events=[{"t": 0.0, "kind": "step", "value": 0.015}],
        meta={
            "controller": controller,
            "model": "wang2021",
            "sample_time_s": 0.005,
            "design": _Design(omega_n=np.float64(12.0), gains=(1, 2.5)),
            "never": math.inf,
        },
    )


# ----------------------------------------------------------------------------- construction


def test_states_by_name_and_as_array_agree():
    res = make_result()
    assert res.state_names == STATE_NAMES
    again = SimResult(time=res.time, states=np.array(res.states), reference=res.reference)
    for name in STATE_NAMES:
        np.testing.assert_array_equal(getattr(again, name), res.state(name))
    np.testing.assert_array_equal(res.omega, 150.0 * np.exp(-res.time))
    assert len(res) == 801 and "DV-SMC" in repr(res)


def test_result_is_frozen_and_arrays_read_only():
    res = make_result()
    with pytest.raises(dataclasses.FrozenInstanceError):
        res.time = np.zeros(3)
    with pytest.raises(ValueError, match="read-only"):
        res.x[0] = 1.0
    with pytest.raises(ValueError, match="read-only"):
        res.outputs["voltage"][0] = 1.0


def test_shape_errors_name_the_array():
    t = np.linspace(0, 1, 11)
    good = {s: np.zeros(11) for s in STATE_NAMES}
    with pytest.raises(ParameterError, match="reference has shape"):
        SimResult(time=t, states=good, reference=np.zeros(10))
    with pytest.raises(ParameterError, match=r"states\['v'\] has shape \(10,\)"):
        SimResult(time=t, states={**good, "v": np.zeros(10)}, reference=0.0)
    with pytest.raises(ParameterError, match=r"states \(columns"):
        SimResult(time=t, states=np.zeros((11, 4)), reference=0.0)
    with pytest.raises(ParameterError, match=r"outputs\['voltage'\] has shape"):
        SimResult(time=t, states=good, reference=0.0, outputs={"voltage": np.zeros(12)})
    with pytest.raises(ParameterError, match=r"flags\['voltage_saturated'\] has shape"):
        SimResult(time=t, states=good, reference=0.0, flags={"voltage_saturated": [True]})
    with pytest.raises(ParameterError, match="time must be non-decreasing"):
        SimResult(time=t[::-1], states=good, reference=0.0)
    with pytest.raises(ParameterError, match="output name 'x' clashes"):
        SimResult(time=t, states=good, reference=0.0, outputs={"x": np.zeros(11)})
    with pytest.raises(ParameterError, match="events\\[0\\] must be a dict"):
        SimResult(time=t, states=good, reference=0.0, events=["step"])
    with pytest.raises(ParameterError, match="signal 'nope' is not in this result"):
        make_result().signal("nope")


# ----------------------------------------------------------------------------- metrics


def test_metrics_step_and_tracking():
    step = make_result().metrics()
    assert isinstance(step, StepMetrics)
    # x = 15 mm (1 - e^{-t/0.1}): ±1 % settling at 0.1 ln 100; sampled every 2.5 ms, so the
    # interpolated crossing errs by ~dt²/(8 T) ~ 1e-5 s.
    np.testing.assert_allclose(step.settling_time_s, 0.1 * math.log(100), atol=1e-4, rtol=0)
    np.testing.assert_allclose(step.max_voltage_V, 270.0, rtol=1e-12, atol=0)
    assert step.overshoot_m == 0.0 and step.max_current_A == pytest.approx(20.0)
    track = make_result(reference="sine").metrics()
    assert isinstance(track, TrackingMetrics)
    # Phase lag 0.1 rad: |e| = 2 A sin(0.05) |cos(...)|, so max error = 2 A sin(0.05).
    np.testing.assert_allclose(track.max_error_m, 0.02 * math.sin(0.05), rtol=1e-4, atol=0)
    with pytest.raises(ParameterError, match="not a single step"):
        make_result(reference="sine").metrics(step=True)
    assert isinstance(make_result().metrics(step=False), TrackingMetrics)


# ----------------------------------------------------------------------------- CSV and JSON


def test_csv_round_trip(tmp_path):
    res = make_result()
    path = res.to_csv(tmp_path / "run.csv")
    header = path.read_text().splitlines()[0].split(",")
    assert header[:7] == ["t_s", "x_m", "v_m_s", "dp_Pa", "omega_rad_s", "i_A", "xd_m"]
    for col in ("u_star_rad_s", "i_ref_A", "voltage_V", "x_meas_m", "z_hat0_m", "z_hat2_m_s2",
                "z_hat3_m_s3", "sigma_m_s2", "flag_voltage_saturated"):  # fmt: skip
        assert col in header
    data = np.loadtxt(path, delimiter=",", skiprows=1)
    assert data.shape == (len(res), len(header))
    # %.17g writes 17 significant digits, enough to identify every float64, so the values come
    # back exactly; rtol 1e-12 only allows for a reader that parses with less care.
    for j, (name, values) in enumerate(res.columns().items()):
        np.testing.assert_allclose(data[:, j], values, rtol=1e-12, atol=0, err_msg=name)
    np.testing.assert_array_equal(data[:, header.index("flag_voltage_saturated")] == 1.0,
                                  res.flags["voltage_saturated"])  # fmt: skip


def test_csv_writes_non_finite_values_readably(tmp_path):
    t = np.linspace(0, 1, 4)
    states = {s: np.zeros(4) for s in STATE_NAMES}
    res = SimResult(time=t, states=states, reference=0.0, outputs={"sigma": [0, np.inf, np.nan, 1]})
    data = np.loadtxt(res.to_csv(tmp_path / "r.csv"), delimiter=",", skiprows=1)
    col = res.csv_header().index("sigma_m_s2")
    assert data[1, col] == np.inf and np.isnan(data[2, col])


def test_json_round_trip(tmp_path):
    res = make_result()
    text = res.to_json(tmp_path / "run.json", indent=1)

    def no_constants(token):
        raise AssertionError(f"non-standard JSON token {token}")

    data = json.loads(text, parse_constant=no_constants)  # strict JSON: no Infinity/NaN
    assert data["meta"]["never"] == "inf"
    assert data["meta"]["design"] == {"omega_n": 12.0, "gains": [1, 2.5]}
    for back in (SimResult.from_json(text), SimResult.from_json(tmp_path / "run.json")):
        # json writes floats with repr, which round-trips float64 exactly.
        np.testing.assert_array_equal(back.time, res.time)
        np.testing.assert_array_equal(back.states, res.states)
        np.testing.assert_array_equal(back.reference, res.reference)
        assert back.outputs.keys() == res.outputs.keys()
        for k in res.outputs:
            np.testing.assert_array_equal(back.outputs[k], res.outputs[k])
        for k in res.flags:
            np.testing.assert_array_equal(back.flags[k], res.flags[k])
        assert back.events == res.events
        assert back.meta["controller"] == "DV-SMC" and back.meta["sample_time_s"] == 0.005


def test_json_keeps_signed_infinities_and_nan_in_arrays():
    t = np.linspace(0, 1, 3)
    states = {s: np.array([0.0, -np.inf, np.nan]) for s in STATE_NAMES}
    back = SimResult.from_json(SimResult(time=t, states=states, reference=np.inf).to_json())
    assert back.x[1] == -np.inf and np.isnan(back.x[2]) and back.reference[0] == np.inf


def test_to_pandas_needs_pandas_only_when_called():
    res = make_result()
    try:
        import pandas  # noqa: F401
    except ImportError:
        with pytest.raises(ImportError, match="pandas"):
            res.to_pandas()
    else:
        assert list(res.to_pandas().columns) == res.csv_header()


# ----------------------------------------------------------------------------- plots


def test_plot_has_labelled_axes_with_units():
    fig = make_result().plot()
    labels = [ax.get_ylabel() for ax in fig.axes]
    assert labels == [
        "Position [mm]",
        "Velocity [mm/s]",
        "Pressure difference [MPa]",
        "Motor speed [rad/s]",
        "Current [A]",
        "Voltage [V]",
    ]
    assert fig.axes[-1].get_xlabel() == "Time [s]"
    # Position drawn in mm: the final value of a 15 mm step reads 15.
    x_line = fig.axes[0].get_lines()[0]
    np.testing.assert_allclose(x_line.get_ydata()[-1], 15.0, rtol=1e-6, atol=0)
    assert fig.axes[0].get_legend() is not None
    plots.close(fig)


def test_plot_several_runs_and_chosen_signals(tmp_path):
    runs = [make_result(controller="DV-SMC"), make_result(controller="PID", scale=2.0)]
    fig = plots.plot_response(runs, signals=["x", "z_hat", "voltage_saturated"], title="cmp")
    assert len(fig.axes) == 3
    legend = [t.get_text() for t in fig.axes[0].get_legend().get_texts()]
    assert legend == ["DV-SMC", "PID", "reference"]
    assert "m/s^2" in fig.axes[1].get_ylabel()
    path = plots.save(fig, tmp_path / "sub" / "cmp.png")
    assert path.stat().st_size > 0 and not plt.fignum_exists(fig.number)
    with pytest.raises(ParameterError, match="signal 'nope' is in none of the results"):
        plots.plot_response(runs, signals=["nope"])
    with pytest.raises(ParameterError, match="labels has 1 entries; expected 2"):
        plots.plot_response(runs, labels=["a"])


def test_step_comparison_with_zoom_and_bars(tmp_path):
    runs = {"DV-SMC": make_result(), "SMC": make_result(scale=3.0)}
    fig = plots.plot_step_comparison(runs, "15 mm step", zoom=True)
    ax = fig.axes[0]
    assert ax.get_ylabel() == "Position [mm]" and ax.get_xlabel() == "Time [s]"
    (inset,) = ax.child_axes
    t0, t1 = inset.get_xlim()
    y0, y1 = inset.get_ylim()
    # The inset frames the settling region: after the first band entry, around the 15 mm target.
    assert 0.2 < t0 < 0.5 and t1 == pytest.approx(2.0) and y0 < 15.0 < y1 and y1 - y0 < 2.0
    assert plots.save(fig, tmp_path / "step.png").exists()
    values = {
        "DV-SMC": {"5 mm": 0.0, "15 mm": 0.0, "50 mm": 0.0},
        "SMC": {"5 mm": 0.1, "15 mm": 0.23, "50 mm": 1.45},
        "PID": {"5 mm": math.inf, "15 mm": 0.37, "50 mm": 1.44},
    }
    fig = plots.plot_bars(values, "Overshoot [mm]", "Fig. 8")
    ax = fig.axes[0]
    assert [t.get_text() for t in ax.get_xticklabels()] == ["5 mm", "15 mm", "50 mm"]
    assert ax.get_ylabel() == "Overshoot [mm]"
    assert "∞" in [t.get_text() for t in ax.texts]
    assert len(ax.patches) == 9
    plots.close(fig)
