"""The ``swingup_controller`` parameters and builder: Spong's acrobot swing-up on a URDF.

What the node runs, built from its params-file section without ROS
(:func:`swingup_from_params`): :class:`~fblin_ros.laws.swingup.SwingUpController` on the URDF's
two-joint model (damping included), with the passive joint, the upright and hanging
configurations and the gains of the section. The sim is ``manipulator_sim`` with ``actuated``
naming the driven joint. Defaults are those of :class:`~fblin_ros.laws.swingup.SwingUpParams`
(Drake's AcrobotSpongController gains on Spong's robot).
"""
from __future__ import annotations

from collections.abc import Mapping
from dataclasses import fields
from math import pi
from typing import Any

import numpy as np

from fblin_ros.laws.swingup import SwingUpController, SwingUpParams
from fblin_ros.params.manipulator import GRAVITY, URDF, load_model
from fblin_ros.params.spec import Param, resolve

_D = SwingUpParams()
_UNITS = {"k_e": "energy-pump gain [N·m·s/(J·rad)]", "energy_clip": "|E* − E| used by the pump "
          "is clipped at this [J]", "k_p": "elbow PD of the swing phase, k_p [1/s²]",
          "k_d": "elbow PD of the swing phase, k_d [1/s]",
          "kick": "elbow offset while hanging at rest, so the pump can start [rad]",
          "kick_energy": "the kick is on while E is within this of hanging at rest [J]",
          "torque_limit": "|u| limit at the elbow [N·m] (the URDF's effort limit of the driven "
                          "joint when that is lower)",
          "r_weight": "LQR input weight R",
          "balance_threshold": "switch to the LQR while x̃ᵀ S x̃ is below this"}

SWINGUP_PARAMS = (
    URDF,
    Param("passive", "joint1", "the passive joint (the shoulder); the other one is driven",
          kind="string"),
    Param("upright", [pi / 2, 0.0], "the upright configuration q* [rad], URDF joint order",
          kind="double_array"),
    Param("hanging", [-pi / 2, 0.0], "hanging straight down at rest [rad], URDF joint order",
          kind="double_array"),
    *(Param(f.name, getattr(_D, f.name), _UNITS[f.name], minimum=0.0)
      for f in fields(SwingUpParams) if f.name in _UNITS),
    Param("q_weights", list(_D.q_weights), "LQR state weights on (q1, q2, q̇1, q̇2)",
          kind="double_array", minimum=0.0),
    GRAVITY,
)


def swingup_from_params(values: Mapping[str, Any] | None = None, *, model=None
                        ) -> SwingUpController:
    """The controller of a ``swingup_controller`` section (defaults for what is not given); a bad
    value raises ``ValueError`` with the reason."""
    v = resolve(SWINGUP_PARAMS, values)
    model = model if model is not None else load_model(v)
    gains = {f.name: v[f.name] for f in fields(SwingUpParams) if f.name in _UNITS}
    passive = v["passive"]
    if passive not in model.joint_names:
        raise ValueError(f"parameter 'passive': unknown joint {passive!r}; the model has "
                         f"{list(model.joint_names)}")
    driven = [i for i, n in enumerate(model.joint_names) if n != passive]
    urdf_limit = float(np.asarray(model.limits.effort)[driven[0]]) if driven else np.inf
    gains["torque_limit"] = min(gains["torque_limit"], urdf_limit)
    params = SwingUpParams(**gains, q_weights=tuple(v["q_weights"]))
    return SwingUpController(model, params, passive=passive, upright=v["upright"],
                             hanging=v["hanging"])
