"""Parameter specs without ROS: coercion, ranges, checks, params-file sections resolved."""
from __future__ import annotations

import math

import pytest

from fblin_ros.params.spec import Param, flatten, one_of, resolve, unknown

KP = Param("kp", None, "gains", kind="double_array", minimum=0.0)
MODE = Param("mode", "a", "mode", kind="string", check=one_of("a", "b"))
N = Param("n", 1, "count", kind="int", minimum=0, maximum=10)
DT = Param("dt", 0.001, "step", minimum=1e-6)


def test_numbers_are_coerced_as_a_params_file_gives_them():
    assert DT.coerce(1) == 1.0 and isinstance(DT.coerce(1), float)  # YAML 1 for a double
    assert KP.coerce([1, 2.5]) == [1.0, 2.5]
    assert KP.coerce(3) == [3.0]  # one number for an array: one for all
    assert N.coerce(3) == 3


@pytest.mark.parametrize("spec, value, match", [
    (DT, "fast", "must be double"), (DT, True, "must be double"), (N, 2.5, "must be int"),
    (KP, ["a"], "must be double array"), (KP, [-1.0], ">= 0.0"), (N, 11, "<= 10"),
    (DT, math.nan, "finite"), (DT, 1e400, "finite"), (MODE, "c", "one of"),
])
def test_a_bad_value_is_refused_with_the_name_and_the_reason(spec, value, match):
    with pytest.raises(ValueError, match=match) as exc:
        spec.coerce(value)
    assert f"'{spec.name}'" in str(exc.value)


def test_a_range_needs_a_number():
    with pytest.raises(ValueError, match="numeric"):
        Param("name", "", "text", kind="string", minimum=0.0)


def test_a_section_resolves_to_every_spec_with_defaults():
    section = {"kp": [4], "reference": {"type": "setpoint"}, "typo": 1}
    assert flatten(section) == {"kp": [4], "reference.type": "setpoint", "typo": 1}
    ref = Param("reference.type", "sinusoid", "kind", kind="string")
    values = resolve((KP, MODE, ref), section)
    assert values == {"kp": [4.0], "mode": "a", "reference.type": "setpoint"}
    assert unknown((KP, MODE, ref), section) == ["typo"]
    assert resolve((DT,), None) == {"dt": 0.001}
