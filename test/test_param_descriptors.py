"""Every node's parameters are declared with the range and read-only flag of their spec, so
``ros2 param describe`` shows what the node accepts, and rclpy itself refuses what it does not."""
from __future__ import annotations

import importlib
import math

import pytest

from conftest import CONFIG
from fblin_ros.ros.executables import NODES

#: a params file that configures each node
CONFIGS = {
    "computed_torque": "two_link_computed_torque.yaml",
    "manipulator_sim": "two_link_computed_torque.yaml",
    "pfl_controller": "acrobot_collocated.yaml",
    "swingup_controller": "acrobot_swingup.yaml",
    "unicycle_controller": "unicycle.yaml",
    "unicycle_sim": "unicycle.yaml",
    "planar_uav_controller": "planar_uav.yaml",
    "planar_uav_sim": "planar_uav.yaml",
    "quadrotor_controller": "quadrotor.yaml",
    "quadrotor_sim": "quadrotor.yaml",
    "model_controller": "model_example3.yaml",
    "model_sim": "model_example3.yaml",
    "recorder": "two_link_computed_torque.yaml",
    "link_faults": "link_faults.yaml",
}


def _node_class(executable: str):
    from rclpy.node import Node

    module = importlib.import_module(NODES[executable].split(":")[0])
    classes = [c for c in vars(module).values() if isinstance(c, type) and issubclass(c, Node)
               and c.__module__ == module.__name__]
    assert len(classes) == 1, f"{executable}: one node class expected, found {classes}"
    return classes[0]


def test_every_executable_has_a_config_here():
    assert set(CONFIGS) == set(NODES)


@pytest.mark.parametrize("executable", sorted(CONFIGS))
def test_descriptors_carry_the_specs_ranges_and_read_only(executable, params_context, tmp_path,
                                                          monkeypatch):
    monkeypatch.chdir(tmp_path)  # the recorder writes its bag here
    from rcl_interfaces.msg import ParameterType

    node = _node_class(executable)(context=params_context(CONFIG / CONFIGS[executable]))
    try:
        specs = node.params.specs
        assert specs, f"{executable} declares no parameters"
        for name, spec in specs.items():
            d = node.describe_parameter(name)
            assert d.description == spec.description
            assert d.read_only == (not spec.dynamic), name
            ranged = spec.minimum is not None or spec.maximum is not None
            lo = -math.inf if spec.minimum is None else spec.minimum
            hi = math.inf if spec.maximum is None else spec.maximum
            if not ranged:
                assert not d.floating_point_range and not d.integer_range, name
            elif spec.kind in ("double", "double_array"):
                (r,) = d.floating_point_range
                assert (r.from_value, r.to_value) == (lo, hi), name
                assert not d.integer_range
            else:
                (r,) = d.integer_range
                assert r.from_value == (lo if math.isfinite(lo) else -(2**63)), name
                assert r.to_value == (hi if math.isfinite(hi) else 2**63 - 1), name
            if d.type == ParameterType.PARAMETER_NOT_SET:
                assert node.params[name] is None
    finally:
        node.destroy_node()


def test_rclpy_refuses_an_out_of_range_value_and_a_read_only_change(params_context, tmp_path):
    from rclpy.exceptions import InvalidParameterValueException
    from rclpy.parameter import Parameter

    from fblin_ros.ros.computed_torque_node import ComputedTorqueNode

    bad = tmp_path / "bad.yaml"
    bad.write_text((CONFIG / "two_link_computed_torque.yaml").read_text().replace(
        "state_timeout: 0.5", "state_timeout: 0.0001"))  # below its minimum, 1e-3 s
    assert "state_timeout: 0.0001" in bad.read_text()
    with pytest.raises(InvalidParameterValueException, match="state_timeout"):
        ComputedTorqueNode(context=params_context(bad))
    node = ComputedTorqueNode(context=params_context(CONFIG / "two_link_computed_torque.yaml"))
    try:
        (ro,) = node.set_parameters([Parameter("urdf", value="robots/panda_arm.urdf")])
        assert not ro.successful and "read-only" in ro.reason
        (ok,) = node.set_parameters([Parameter("natural_frequency", value=[6.0])])
        assert ok.successful, ok.reason
    finally:
        node.destroy_node()
