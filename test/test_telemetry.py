"""The one telemetry writer (``ros/telemetry.py``) against the shared conversions, for every layout
a controller node publishes: its preallocated, refilled messages hold exactly what
``conversions.reference_point`` / ``joint_state`` build from scratch (no DDS needed)."""
from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("rclpy")

from conftest import CONFIG  # noqa: E402
from fblin_ros.laws.controller import Evaluation  # noqa: E402

STAMPS = (0.0, 0.01, 12.345678901)


def _conv():
    from fblin_ros.ros import conversions as conv

    return conv


def test_joint_space_layout_computed_torque_and_pfl():
    """``z = (e, ė)`` per joint; effort ``u`` always (computed torque), or only when ``u`` has one
    value per output (PFL: the non-collocated command is not per output)."""
    from fblin_ros.ros.telemetry import IF_SAME_SIZE, Telemetry

    conv = _conv()
    names = ("shoulder", "elbow")
    rng = np.random.default_rng(3)
    ct = Telemetry.joint_space(names)
    pfl = Telemetry.joint_space(names, effort=IF_SAME_SIZE)
    for t in STAMPS:
        ev = Evaluation(u=rng.normal(size=2), xi_dot=np.zeros(0), error=rng.normal(size=4),
                        reference=rng.normal(size=(3, 2)))
        ref, err, xi = ct.fill(conv.sec_to_stamp(t), ev)
        assert xi is None
        assert ref == conv.reference_point(t, names, ev.reference)
        assert err == conv.joint_state(t, names, ev.error[:2], ev.error[2:], ev.u)
        _, err, _ = pfl.fill(conv.sec_to_stamp(t), ev)
        assert err == conv.joint_state(t, names, ev.error[:2], ev.error[2:], ev.u)
    one = Telemetry.joint_space(("cart",), effort=IF_SAME_SIZE)  # u for 2 joints, 1 output
    ev = Evaluation(u=np.array([1.0, 2.0]), xi_dot=np.zeros(0), error=np.array([0.1, 0.2]),
                    reference=np.zeros((3, 1)))
    _, err, _ = one.fill(conv.sec_to_stamp(1.0), ev)
    assert err == conv.joint_state(1.0, ("cart",), ev.error[:1], ev.error[1:])


def test_unicycle_layout():
    from fblin_ros.laws.unicycle import UnicycleController
    from fblin_ros.params.unicycle import AXES
    from fblin_ros.references.planar import FigureEight
    from fblin_ros.ros.unicycle_node import unicycle_telemetry

    conv = _conv()
    ctl = UnicycleController(FigureEight())
    ctl.reset(0.0, np.array([0.1, 0.4, 0.7]))
    tel = unicycle_telemetry()
    for k, t in enumerate(STAMPS):
        ev = ctl.update(t, np.array([0.1 + 0.01 * k, 0.4, 0.7]))
        ref, err, xi = tel.fill(conv.sec_to_stamp(t), ev, ctl.xi)
        assert ref == conv.reference_point(t, AXES, ev.reference)
        assert err == conv.joint_state(t, AXES, ev.error[:2], ev.error[2:], ev.u)
        assert xi == conv.joint_state(t, ("xi",), ctl.xi, ev.xi_dot)


def test_planar_uav_layout():
    """``~/error`` carries the 8 entries of ``z = (e, ė, ë, e⃛)`` as two chains of two: position
    ``(e, ë)``, velocity ``(ė, e⃛)``, no effort; the reference's first three rows of five."""
    from fblin_ros.params.planar_uav import planar_uav_from_params
    from fblin_ros.ros.planar_uav_node import planar_uav_telemetry

    conv = _conv()
    ctl = planar_uav_from_params()
    x0 = ctl.feedforward(0.0).x + [0.3, -0.2, 0.05, 0.0, 0.1, 0.0]
    ctl.reset(0.0, x0)
    tel = planar_uav_telemetry()
    for t in STAMPS:
        ev = ctl.update(t, x0)
        assert ev.reference.shape == (5, 2)
        ref, err, xi = tel.fill(conv.sec_to_stamp(t), ev, ctl.xi)
        z = ev.error
        assert ref == conv.reference_point(t, ("y", "z"), ev.reference[:3])
        assert err == conv.joint_state(t, ("y", "z", "y_ddot", "z_ddot"), z[[0, 1, 4, 5]],
                                       z[[2, 3, 6, 7]])
        assert xi == conv.joint_state(t, ("thrust", "thrust_rate"), ctl.xi, ev.xi_dot)


@pytest.mark.parametrize("model_file, extended", [("example3.yaml", False),
                                                  ("planar_uav.yaml", True)])
def test_model_layout_is_stamped_arrays(model_file, extended):
    """The general model's Float64MultiArray telemetry: ``[t, …]``, labeled, one writer."""
    from fblin_ros.params.model import model_controller_from_params
    from fblin_ros.ros.model_node import model_telemetry

    ctl = model_controller_from_params({"model": str(CONFIG / "models" / model_file),
                                        "reference": {"amplitude": [0.5], "frequency": [0.2]}})
    d = ctl.derivation
    tel = model_telemetry(d)
    assert (tel.xi is not None) == extended
    x0 = np.asarray(d.original.equilibrium, float) + 0.1
    ctl.reset(0.0, x0)
    for t in STAMPS:
        ev = ctl.update(t, x0)
        ref, err, xi = tel.fill(t + 100.0, ev, ctl.xi)
        rows = max(max(d.gamma), 2) + 1
        assert ev.reference.shape == (rows, len(d.gamma))
        assert list(ref.data) == [t + 100.0, *ev.reference.ravel().tolist()]
        assert ref.layout.dim[0].size == len(ref.data)
        assert ref.layout.dim[0].label.startswith(f"t,y_d^(0..{rows - 1}) x ")
        assert list(err.data) == [t + 100.0, *ev.error.tolist()]
        labels = err.layout.dim[0].label.split(",")
        assert labels[0] == "t" and len(labels) == len(err.data) == 1 + d.rho
        if extended:
            assert list(xi.data) == [t + 100.0, *ctl.xi.tolist()]
            assert xi.layout.dim[0].label == "t," + ",".join(d.model.state_names[d.original.n:])
        else:
            assert xi is None


def test_bad_effort_mode_is_refused():
    from fblin_ros.ros.telemetry import Telemetry

    with pytest.raises(ValueError, match="effort"):
        Telemetry(("a",), ("a",), [0], [1], effort="sometimes")
