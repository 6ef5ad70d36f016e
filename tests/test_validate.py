"""One validator (eha_design.validate) and one set of named options (eha_design.choices).

The truth here is the message format every check promises: the field, the requirement and the
value received, and one error class per kind of mistake.
"""

import argparse
import json
import math

import numpy as np
import pytest

from eha_design import choices
from eha_design.choices import Backend, Controller, Law, ObserverVariant, Placement, Reaching
from eha_design.controller import laws, observer
from eha_design.controller.design import Design, ObserverGains, PIDGains
from eha_design.errors import ChoiceError, DesignError, ParameterError
from eha_design.model.params import load_model
from eha_design.sim import graph
from eha_design.validate import integer, number
from eha_design.verify import lyapunov


@pytest.mark.parametrize(("kwargs", "value", "message"), [
    ({"unit": "m^2"}, "2", r"^area must be a number \[m\^2\]; received '2'$"),
    ({}, True, r"^area must be a number; received True$"),
    ({}, float("nan"), r"^area must be finite; received nan$"),
    ({}, float("inf"), r"^area must be finite; received inf$"),
    ({"allow_inf": True}, float("nan"), r"^area must be finite; received nan$"),
    ({"unit": "m^2", "positive": True}, 0.0, r"^area must be > 0 m\^2; received 0.0$"),
    ({"positive": True}, -1, r"^area must be > 0; received -1$"),
    ({"unit": "m^2", "nonneg": True}, -1e-9, r"^area must be >= 0 m\^2; received -1e-09$"),
])
def test_number_messages_name_field_requirement_and_value(kwargs, value, message):
    with pytest.raises(ParameterError, match=message):
        number("area", value, **kwargs)


def test_number_accepts_real_numbers_and_returns_floats():
    # numpy scalars are numbers.Real; inf passes only when asked for.
    assert number("x", np.float32(0.5)) == 0.5 and isinstance(number("x", np.int64(3)), float)
    assert number("hold", math.inf, allow_inf=True, nonneg=True) == math.inf
    with pytest.raises(DesignError, match="n must be a number"):
        number("n", None, error=DesignError)


def test_integer_rejects_bools_floats_and_small_values():
    assert integer("n", np.int64(4), 1) == 4
    for bad in (True, 2.0, 0):
        with pytest.raises(ParameterError, match=rf"^n must be an integer >= 1; received {bad!r}$"):
            integer("n", bad, 1)


def test_design_top_level_fields_are_validated_not_a_type_error():
    with pytest.raises(DesignError, match="design.dvsmc must be a DVSMCGains; received None"):
        Design(**{name: None for name in ("dvsmc", "smc", "observer", "position_loop",
                                          "speed_loop", "current_loop")})
    d = _design()
    # 0.1.0: Design(sample_time="x") raised a bare TypeError from math.isfinite.
    with pytest.raises(DesignError, match=r"^design.sample_time must be a number \[s\]; "
                                          r"received 'x'$"):
        d.replace(sample_time="x")
    with pytest.raises(DesignError, match=r"^design.feedback_filter_hz must be >= 0 Hz; "):
        d.replace(feedback_filter_hz=-1.0)
    with pytest.raises(DesignError, match=r"^design.controller_time_scale must be in \(0, 1\]"):
        d.replace(controller_time_scale=0)
    with pytest.raises(DesignError, match=r"^design.loop.kp must be >= 0 -; received -1.0$"):
        PIDGains(kp=-1.0)


def _design() -> Design:
    from eha_design.controller.design import DVSMCGains, SMCGains

    return Design(
        dvsmc=DVSMCGains(omega_n=20.0, xi_min=0.0, xi_max=1.0, delta=1e4, epsilon=1.0, phi=1.0),
        smc=SMCGains(omega_n=20.0, xi=0.707, epsilon=1.0, phi=1.0),
        observer=ObserverGains(omega0=80.0),
        position_loop=PIDGains(kp=1.0, ki=0.0, kd=0.0),
        speed_loop=PIDGains(kp=0.05, ki=2.0, kd=0.0),
        current_loop=PIDGains(kp=3.0, ki=500.0, kd=0.0),
    )


def test_observer_gains_l_and_tau_name_the_element():
    with pytest.raises(DesignError, match=r"design.observer.l\[2\] must be a number; received 'a'"):
        ObserverGains(omega0=80.0, l=(1.0, 2.0, "a", 4.0))
    with pytest.raises(DesignError, match="design.observer.l must be 4 finite numbers"):
        ObserverGains(omega0=80.0, l=(1.0, 2.0))
    with pytest.raises(DesignError, match="design.observer.tau must be > 0; received -1"):
        ObserverGains(omega0=80.0, tau=-1)


def test_choice_error_is_one_class_for_every_unknown_option():
    # 0.1.0 raised DesignError for a controller and ParameterError for a backend; ChoiceError is
    # both, so old handlers still catch it.
    assert issubclass(ChoiceError, DesignError) and issubclass(ChoiceError, ParameterError)


VARIANT_SITES = {
    "design": lambda v: ObserverGains(omega0=80.0, variant=v),
    "laws.law_expressions": lambda v: laws.law_expressions("smc", "sat", v),
    "laws.law_for_observer": lambda v: laws.law_for_observer(laws.smc_law("sat"), v),
    "laws.zoh_reduced": lambda v: laws.zoh_reduced(np.ones(4), 0.005, v),
    "observer.eso_rhs": lambda v: observer.eso_rhs(v),
    "observer.error_matrix_numeric": lambda v: observer.error_matrix_numeric(v, np.ones(4),
                                                                            np.ones(4)),
    "lyapunov.disturbance_rate_bound": lambda v: lyapunov.disturbance_rate_bound(
        load_model("wang2021"), v),
    "graph.Structure": lambda v: graph.Structure("dvsmc", variant=v),
}


@pytest.mark.parametrize("site", sorted(VARIANT_SITES))
def test_every_observer_variant_check_says_the_same(site):
    with pytest.raises(ChoiceError, match=r"variant must be one of \('model', 'integrator'\); "
                                          r"received 'luenberger'$"):
        VARIANT_SITES[site]("luenberger")


def test_unknown_controller_backend_law_reaching_all_raise_choice_error():
    with pytest.raises(ChoiceError, match=r"^controller must be one of \('pid', 'smc', 'dvsmc', "
                                          r"'open-loop'\); received 'dvsmcc'$"):
        graph.check_controller("dvsmcc")
    with pytest.raises(ChoiceError, match=r"^law must be one of"):
        graph.Structure("dvsmc", law="discrete")
    with pytest.raises(ChoiceError, match=r"^reaching law must be one of"):
        laws.reaching_law("saturation")
    with pytest.raises(ChoiceError, match=r"^design.smc.reaching must be one of"):
        _design().smc.__class__(omega_n=20.0, xi=0.7, epsilon=1.0, phi=1.0, reaching="tanh")


def test_choices_are_strings_and_defined_once():
    # A member is its string: comparisons, JSON and f-strings see the plain value.
    assert Controller.DVSMC == "dvsmc" and json.dumps(Backend.C) == '"c"' and f"{Law.SAMPLED}" \
        == "sampled"
    assert graph.CONTROLLERS == Controller.values() and graph.LAWS == Law.values()
    assert observer.VARIANTS == ObserverVariant.values()
    assert Placement.values() == ("base", "error") and Reaching.values() == ("sign", "sat",
                                                                             "exponential")
    # The CLI offers exactly the enum's names.
    from eha_design.cli import simulate as cli_simulate

    parser = argparse.ArgumentParser()
    cli_simulate.add_parser(parser.add_subparsers())
    sim = parser._subparsers._group_actions[0].choices["simulate"]
    by_dest = {a.dest: a.choices for a in sim._actions}
    assert tuple(by_dest["controller"]) == Controller.values()
    assert tuple(by_dest["backend"]) == Backend.values()
    assert tuple(by_dest["law"]) == Law.values()
    assert all(isinstance(c, type) and issubclass(c, choices.Choice)
               for c in (Backend, Controller, Law, ObserverVariant, Placement, Reaching))


def test_eso_gain_rule_default_is_the_designs():
    # 0.1.0: observer_gains fell back to placement "error" for a block without one, while the
    # design's default is "base"; with the model variant the two give different gains.
    from types import SimpleNamespace

    cm = np.array([12.74, 0.0, -37008.9, -175.6])  # wang2021's g3, A1..A3 (rounded)
    block = ObserverGains(omega0=80.0, variant="model")
    duck = SimpleNamespace(**{k: getattr(block, k) for k in ("omega0", "tau", "l", "variant")},
                           gains=block.gains, scaled_gains=block.scaled_gains)
    np.testing.assert_array_equal(observer.observer_gains(duck, cm),
                                  observer.observer_gains(block, cm))
    error = observer.observer_gains(ObserverGains(omega0=80.0, variant="model",
                                                  placement="error"), cm)
    assert not np.allclose(error, observer.observer_gains(block, cm))
