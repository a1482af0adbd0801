"""Every node's parameters, and the ROS-free builders of what the nodes run.

A module per loop holds the parameter specs of its nodes (:class:`~fblin_ros.params.spec.Param`:
name, default, unit, range, check — the only place a default is written) and the builders that
turn a params-file section into the controller, the plant or the initial state
(``*_from_params(values)``: validation and defaults included). The ROS nodes declare these specs
and call these builders; ``sim.py`` users, the reports, ``fblin analyze``/``replay`` and the tests
call the same builders, so a node and its offline twin cannot disagree.
"""
from __future__ import annotations

import importlib
from collections.abc import Mapping
from typing import Any

import numpy as np

#: controller node (its executable, node and params-file section name) → its builder
CONTROLLERS = {
    "computed_torque": "fblin_ros.params.manipulator:computed_torque_from_params",
    "pfl_controller": "fblin_ros.params.manipulator:pfl_from_params",
    "swingup_controller": "fblin_ros.params.swingup:swingup_from_params",
    "unicycle_controller": "fblin_ros.params.unicycle:unicycle_from_params",
    "planar_uav_controller": "fblin_ros.params.planar_uav:planar_uav_from_params",
    "quadrotor_controller": "fblin_ros.params.quadrotor:quadrotor_from_params",
    "model_controller": "fblin_ros.params.model:model_controller_from_params",
}
#: controllers whose closed loop is ``z = (e, ė)`` per output joint, ``A`` from the gains alone
JOINT_SPACE = ("computed_torque", "pfl_controller")


def _builder(node: str):
    if node not in CONTROLLERS:
        raise ValueError(f"{node!r} is not a controller node; one of {sorted(CONTROLLERS)}")
    module, name = CONTROLLERS[node].split(":")
    return getattr(importlib.import_module(module), name)


def controller_from_params(node: str, values: Mapping[str, Any] | None = None):
    """The controller the ``node`` section of a params file configures (ROS-free)."""
    return _builder(node)(values)


def closed_loop_from_params(node: str, values: Mapping[str, Any] | None,
                            outputs: int | None = None) -> np.ndarray:
    """The designed closed-loop matrix ``A`` (``ż = A z``) of a controller section.

    Built from the controller itself; when that cannot be done here (the section names no URDF,
    or its URDF is not on this machine) and the law is a joint-space one whose ``A`` depends on
    the gains alone, from the gains for ``outputs`` output joints — so a bag can be analysed away
    from the robot's files.
    """
    return _designed(node, values, outputs)[0]


def _designed(node: str, values: Mapping[str, Any] | None, outputs: int | None
              ) -> tuple[np.ndarray, int]:
    """``(A, n_ξ)`` of a controller section (:func:`closed_loop_from_params`)."""
    from fblin_ros.params.spec import flatten, resolve

    gains_only = node in JOINT_SPACE and outputs is not None
    if not (gains_only and not flatten(values or {}).get("urdf")):
        try:
            ctl = controller_from_params(node, values)
            return np.asarray(ctl.closed_loop_matrix, float), ctl.n_xi
        except FileNotFoundError:
            if not gains_only:
                raise
    from fblin_ros.params.manipulator import JOINT_GAIN_PARAMS, joint_gains_from

    names = [f"y{i}" for i in range(outputs)]
    return joint_gains_from(resolve(JOINT_GAIN_PARAMS, values), names).closed_loop_matrix(), 0


def hold_from_params(node: str, values: Mapping[str, Any] | None):
    """The :class:`~fblin_ros.laws.hold.HoldConfig` a controller section sets (``hold``,
    ``max_gap``, ``hold_stages``, ``hold_correction``, ``hold_refine``; defaults for the rest)."""
    from fblin_ros.params.common import HOLD_PARAMS, hold_from
    from fblin_ros.params.spec import resolve

    _builder(node)  # an unknown node raises here
    return hold_from(resolve(HOLD_PARAMS, values))


def sampled_loop_from_params(node: str, values: Mapping[str, Any] | None,
                             outputs: int | None = None):
    """The sampled loop a controller section runs: its designed ``A``
    (:func:`closed_loop_from_params`) with the hold that samples it and the section's
    ``telemetry_every`` (:class:`~fblin_ros.laws.hold.SampledLoop`) — what a bag of a ROS loop is
    predicted against (``z_{k+1} = Φ_hold(Δt) z_k`` at the bag's own period)."""
    from fblin_ros.laws.sampled_loop import SampledLoop
    from fblin_ros.params.common import CONTROLLER_NODE_PARAMS
    from fblin_ros.params.spec import resolve

    A, n_xi = _designed(node, values, outputs)
    every = resolve(CONTROLLER_NODE_PARAMS, values)["telemetry_every"]
    # computed torque predicts its closed loop in closed form (ComputedTorqueController.
    # closed_loop_flow); its baseline pd_gravity does not
    exact = False
    if node == "computed_torque":
        from fblin_ros.params.manipulator import COMPUTED_TORQUE_PARAMS

        exact = resolve(COMPUTED_TORQUE_PARAMS, values)["law"] == "computed_torque"
    return SampledLoop(A, hold_from_params(node, values), max(1, every), static=n_xi == 0,
                       exact_flow=exact)
