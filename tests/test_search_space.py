"""Search space: tunable parameters read from a model description, subset, bounds, errors."""

from __future__ import annotations

import numpy as np
import pytest
from fmpy.model_description import ModelDescription, ScalarVariable, SimpleType

from mcatune.errors import ConfigError
from mcatune.fmu.parameters import Parameter, tunable_parameters
from mcatune.tuning.space import (
    SearchSpace,
    search_space_from_fmu,
    search_space_from_parameters,
)


def _var(name, causality="parameter", variability="tunable", type_="Real", **kw):
    v = ScalarVariable(name=name, valueReference=len(name), type=type_)
    v.causality, v.variability = causality, variability
    for k, val in kw.items():
        setattr(v, k, val)
    return v


def _model_description() -> ModelDescription:
    md = ModelDescription()
    angle = SimpleType(name="Angle", type="Real", unit="rad", min="-1", max="1")
    md.modelVariables = [
        _var("k_a", min="0", max="2", start="0.5", unit="1", description="gain a"),
        _var("w_b", min="0.1", max="10", start="3", unit="rad/s", description="break b"),
        _var("tilt", start="0.2", declaredType=angle, description="typed"),  # min/max from type
        _var("solver_step_s", min="1e-6", max="0.1", start="1e-3", unit="s"),  # exporter's
        _var("unbounded", start="1.0"),  # no min/max
        _var("half", min="0", start="1.0"),  # no max
        _var("fixed_p", variability="fixed", min="0", max="1", start="0.5"),
        _var("derived", causality="calculatedParameter", min="0", max="1", start="0.5"),
        _var("n_int", type_="Integer", min="0", max="5", start="2"),
        _var("f_y", causality="input", variability="continuous", start="0"),
    ]
    return md


def test_tunable_parameters_reads_only_bounded_tunable_reals():
    params = tunable_parameters(_model_description())
    assert [p.name for p in params] == ["k_a", "w_b", "tilt"]
    k_a, w_b, tilt = params
    assert (k_a.lower, k_a.upper, k_a.default, k_a.unit) == (0.0, 2.0, 0.5, "1")
    assert k_a.description == "gain a"
    assert (w_b.lower, w_b.upper, w_b.default, w_b.unit) == (0.1, 10.0, 3.0, "rad/s")
    assert (tilt.lower, tilt.upper, tilt.unit) == (-1.0, 1.0, "rad")


def _params():
    return [
        Parameter("a", 0.0, 2.0, 0.5, "1"),
        Parameter("b", 0.1, 10.0, 3.0, "rad/s"),
        Parameter("c", -1.0, 1.0, 0.2, "rad"),
    ]


def test_subset_narrowing_and_fixed_defaults():
    space = search_space_from_parameters(_params(), free=["c", "a"], bounds={"a": (0.5, 1.5)})
    assert space.names == ("c", "a")
    assert space.dim == 2
    np.testing.assert_array_equal(space.lower, [-1.0, 0.5])
    np.testing.assert_array_equal(space.upper, [1.0, 1.5])
    assert space.fixed == {"b": 3.0}
    assert space.to_params([0.25, 1.0]) == {"c": 0.25, "a": 1.0, "b": 3.0}


def test_all_free_by_default_and_fixed_values_override():
    assert search_space_from_parameters(_params()).names == ("a", "b", "c")
    space = search_space_from_parameters(_params(), free=["a"], values={"b": 7.0})
    assert space.fixed == {"b": 7.0, "c": 0.2}


def test_unit_coordinates_round_trip_and_clip():
    space = search_space_from_parameters(_params())
    u = np.array([[0.0, 0.5, 1.0], [0.25, 0.75, 0.1]])
    x = space.from_unit(u)
    np.testing.assert_allclose(x[0], [0.0, 5.05, 1.0])
    np.testing.assert_allclose(space.to_unit(x), u)
    np.testing.assert_array_equal(space.clip([-5.0, 50.0, 0.3]), [0.0, 10.0, 0.3])
    assert space.contains([1.0, 1.0, 0.0]) and not space.contains([3.0, 1.0, 0.0])
    with pytest.raises(ValueError, match="length 3"):
        space.to_params([1.0, 2.0])


def test_unknown_name_lists_close_matches():
    with pytest.raises(ConfigError, match=r"unknown parameter 'lpf_wn_yy'.*'lpf_wn_y'"):
        search_space_from_parameters(
            [Parameter("lpf_wn_y", 0, 60, 3), Parameter("lpf_wn_x", 0, 60, 3)], free=["lpf_wn_yy"]
        )
    with pytest.raises(ConfigError, match="unknown parameter 'zz' in the bounds"):
        search_space_from_parameters(_params(), free=["a"], bounds={"zz": (0, 1)})


def test_inverted_bounds_name_parameter_and_numbers():
    with pytest.raises(ConfigError, match=r"bounds\.a: lower 1\.5 must be below upper 0\.5"):
        search_space_from_parameters(_params(), free=["a"], bounds={"a": (1.5, 0.5)})
    # numbers as numbers (%g), the key as the config spells it
    with pytest.raises(ConfigError, match=r"^\[search\] bounds\.b: \[0, 5\] lies outside its "
                                          r"declared range \[0\.1, 10\]$"):
        search_space_from_parameters(_params(), free=["b"], bounds={"b": (0.0, 5.0)})
    with pytest.raises(ConfigError, match="'q'.*lower bound 2.0 must be below"):
        Parameter("q", 2.0, 1.0, 1.5)


def test_other_config_mistakes_are_clear():
    with pytest.raises(ConfigError, match="not a free parameter"):
        search_space_from_parameters(_params(), free=["a"], bounds={"b": (1.0, 2.0)})
    with pytest.raises(ConfigError, match="'a', which is a free parameter"):
        search_space_from_parameters(_params(), free=["a"], values={"a": 1.0})
    with pytest.raises(ConfigError, match=r"\[search\] values\.b: fixed value 20 lies outside"):
        search_space_from_parameters(_params(), free=["a"], values={"b": 20.0})
    with pytest.raises(ConfigError, match="listed twice: a"):
        search_space_from_parameters(_params(), free=["a", "a"])


def test_space_is_hashable_and_equal_by_value():
    s1 = search_space_from_parameters(_params(), free=["a"])
    s2 = search_space_from_parameters(_params(), free=["a"])
    assert s1 == s2 and hash(s1) == hash(s2)
    assert s1 != search_space_from_parameters(_params(), free=["b"])
    assert isinstance(SearchSpace((Parameter("a", 0, 1, 0.5),)).fixed, dict)


def test_real_washout_fmu():
    from mcatune.builder import ensure_fmu

    fmu = ensure_fmu("MCATune.ClassicalWashout")
    space = search_space_from_fmu(fmu, free=["tc_tilt_limit_y", "lpf_wn_y"])
    # numerical settings (exported as fixed) are neither genes nor fixed genes
    assert "solver_step_s" not in space.fixed and "tilt_track_T" not in space.fixed
    assert "tilt_track_T" not in search_space_from_fmu(fmu).names
    assert space.names == ("tc_tilt_limit_y", "lpf_wn_y")
    # Table 2 of the paper: tilt limit 0-20 deg, LPF break frequency 0-10 Hz
    np.testing.assert_allclose(space.upper, [np.deg2rad(20.0), 2 * np.pi * 10.0], rtol=1e-5)
    assert len(space.fixed) >= 34  # the 36 parameters of Table 1 minus the two free ones
    everything = search_space_from_fmu(fmu)
    assert everything.dim == len(space.fixed) + 2
    with pytest.raises(ConfigError, match="did you mean"):
        search_space_from_fmu(fmu, free=["lpf_wn_yy"])
