"""Adaptive computed torque over real DDS: `fblin run config/two_link_adaptive.yaml` and
`config/panda_adaptive.yaml` (the computed_torque node with ``adaptive.enabled``; the sim's
links 30 % heavier and a 1 kg payload the controller does not know; lockstep, so
deterministic), the bag read back with rosbags — the error, and the estimate on
``/computed_torque/xi`` — and bad update gains refused at start-up."""
from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
import yaml

from conftest import CONFIG
from fblin_ros.params.manipulator import (computed_torque_from_params,
                                          manipulator_initial_state,
                                          manipulator_plant_from_params)
from fblin_ros.plants.inertial import consistency_margin, pseudo_inertia
from fblin_ros.sim import simulate
from rosutil import stamps

pytestmark = pytest.mark.ros

DURATION = 12.0
PERIOD = 1e-3


def sampled(doc, adaptive: bool = True, t_final: float = DURATION):
    """sim.py's sampled loop of the file's sections (what a lockstep run reproduces)."""
    ct = dict(doc["computed_torque"]["ros__parameters"])
    if not adaptive:
        ct["adaptive"] = dict(ct["adaptive"], enabled=False)
    sp = doc["manipulator_sim"]["ros__parameters"]
    ctl = computed_torque_from_params(ct)
    plant = manipulator_plant_from_params(sp)
    run = simulate(plant=plant, controller=ctl, x0=manipulator_initial_state(sp, plant),
                   t_final=t_final, dt=PERIOD, mode="sampled", control_period=PERIOD)
    assert run.ok, run.message
    return ctl, run


def windows(t, e, width=0.5):
    """max |e| over consecutive windows of ``width`` [s]."""
    edges = np.arange(0.0, DURATION - 1e-9, width)
    return np.array([e[(t >= a - 1e-9) & (t < a + width - 1e-9)].max() for a in edges])


def read_topics(bag, topics):
    """The messages of ``topics`` only, deserialized by rosbags (every topic costs seconds)."""
    from rosbags.rosbag2 import Reader
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_JAZZY)
    out = {t: [] for t in topics}
    with Reader(bag) as reader:
        conns = [c for c in reader.connections if c.topic in out]
        for conn, _t, raw in reader.messages(connections=conns):
            out[conn.topic].append(store.deserialize_cdr(raw, conn.msgtype))
    return out


def lockstep_run(tmp_path, ros_env, duration, name="two_link_adaptive"):
    """``fblin run`` of config/<name>.yaml for ``duration`` [s] of sim time over DDS;
    ``(doc, t, error z (k, 2n), estimate names, π̂ (k, n_params))`` from the bag."""
    doc = yaml.safe_load((CONFIG / f"{name}.yaml").read_text())
    doc["manipulator_sim"]["ros__parameters"]["duration"] = duration
    params = tmp_path / "params.yaml"
    params.write_text(yaml.safe_dump(doc))
    bag = tmp_path / "bag"
    proc = subprocess.run([sys.executable, "-m", "fblin_ros.cli", "run", str(params), "--bag",
                           str(bag), "--timeout", "150", "-q"], env=ros_env,
                          capture_output=True, text=True, timeout=200)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    msgs = read_topics(bag, ["/computed_torque/error", "/computed_torque/xi"])
    err_msgs, xi_msgs = msgs["/computed_torque/error"], msgs["/computed_torque/xi"]
    assert len(err_msgs) == len(xi_msgs) == int(round(duration / PERIOD)) + 1
    t = stamps(err_msgs)
    np.testing.assert_allclose(stamps(xi_msgs), t, atol=1e-12)
    z = np.array([np.concatenate([m.position, m.velocity]) for m in err_msgs])
    return doc, t, z, list(xi_msgs[0].name), np.array([m.position for m in xi_msgs])


def check_estimate(ctl, names, pi):
    """Every recorded estimate finite, physically consistent (each body's pseudo-inertia
    positive definite) and within the projection's bound; the first the nominal model's."""
    assert names == list(ctl.regressor.names)
    assert np.all(np.isfinite(pi))
    np.testing.assert_allclose(pi[0], ctl.nominal, rtol=1e-12, atol=1e-12)
    nb = ctl.regressor.n_bodies
    margins = np.array([consistency_margin(p, nb).min() for p in pi])
    assert np.all(margins > 0), int(np.argmin(margins))
    top = np.array([[np.linalg.eigvalsh(pseudo_inertia(p[10 * b:10 * b + 10]))[-1]
                     for b in range(nb)] for p in pi])
    assert np.all(top <= ctl._ceiling * (1 + 1e-9))
    friction = pi[:, 10 * nb:]
    assert np.all(friction >= 0) and np.all(friction <= ctl._friction_ceiling * (1 + 1e-9))


def check_tracking(t, e, t_ct, e_ct, pi):
    """After 10 s max |e| ≤ 1e-3 rad and each 5 s envelope below the one before; in no half
    second worse than plain CT by more than 10 %; the estimate moves off the nominal model and
    settles (its path over the last 2 s a small part of that over the first 2 s)."""
    w_ad, w_ct = windows(t, e), windows(t_ct, e_ct)
    print("\nadaptive max |e| per 0.5 s:", " ".join(f"{v:.2g}" for v in w_ad),
          "\nplain CT:", " ".join(f"{v:.2g}" for v in w_ct))
    late = e[t >= 10.0].max()
    assert late <= 1e-3, late
    assert late < e[(t >= 5.0) & (t < 10.0)].max() < e[t < 5.0].max()
    assert np.all(w_ad <= 1.1 * w_ct), np.flatnonzero(w_ad > 1.1 * w_ct)
    k2 = int(round(2.0 / PERIOD))
    early = np.abs(np.diff(pi[:k2], axis=0)).sum()
    last = np.abs(np.diff(pi[-k2:], axis=0)).sum()
    print(f"estimate path length, first 2 s / last 2 s: {early:.3g} / {last:.3g}")
    assert np.abs(pi[-1] - pi[0]).max() > 0.1
    assert last < 0.2 * early


@pytest.mark.slow
def test_the_adaptive_node_over_dds_is_the_sampled_law(tmp_path, ros_env):
    """3 s lockstep over DDS (about 10 s of wall time): the bag's errors are those of sim.py's
    sampled loop of the same file to 1e-9 (so the 12 s figures below are the node's), and the
    estimate it recorded on /computed_torque/xi is sim.py's, consistent and bounded."""
    doc, t, z, names, pi = lockstep_run(tmp_path, ros_env, 3.0)
    ctl, run = sampled(doc, t_final=3.0)
    np.testing.assert_allclose(t, run.t, atol=1e-9)
    np.testing.assert_allclose(z, run.error, atol=1e-9)
    np.testing.assert_allclose(pi, run.xi, rtol=1e-9, atol=1e-9)
    check_estimate(ctl, names, pi)


@pytest.mark.parametrize("name", ["two_link_adaptive", "panda_adaptive"])
def test_the_sampled_adaptive_loop_of_the_file_tracks_the_wrong_model(name):
    """12 s of sim.py's sampled loop of config/<name>.yaml — the loop the DDS run above
    reproduces exactly (4–6 s each): the tracking figures, against plain CT on the same wrong
    model (the file's gains: ω_n 8, ζ 1 on the two-link; k_p 100, k_d 20 on the Panda)."""
    doc = yaml.safe_load((CONFIG / f"{name}.yaml").read_text())
    ctl, run = sampled(doc)
    _, ct = sampled(doc, adaptive=False)
    n = ctl.n
    check_estimate(ctl, list(ctl.regressor.names), run.xi[::10])
    check_tracking(run.t, np.abs(run.error[:, :n]).max(axis=1), ct.t,
                   np.abs(ct.error[:, :n]).max(axis=1), run.xi)


@pytest.mark.long
@pytest.mark.parametrize("name", ["two_link_adaptive", "panda_adaptive"])
def test_adaptive_ct_over_dds_from_the_wrong_model(tmp_path, ros_env, name):
    """The 12 s run over DDS (25–30 s of wall time), every figure read from its bag."""
    doc, t, z, names, pi = lockstep_run(tmp_path, ros_env, DURATION, name)
    ctl, _ = sampled(doc, t_final=0.01)
    _, ct = sampled(doc, adaptive=False)
    n = ctl.n
    check_estimate(ctl, names, pi)
    check_tracking(t, np.abs(z[:, :n]).max(axis=1), ct.t, np.abs(ct.error[:, :n]).max(axis=1),
                   pi)


def _start(tmp_path, ros_env, **adaptive):
    doc = yaml.safe_load((CONFIG / "two_link_adaptive.yaml").read_text())
    doc["computed_torque"]["ros__parameters"]["adaptive"].update(adaptive)
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(doc))
    return subprocess.run([sys.executable, "-m", "fblin_ros.ros.computed_torque_node",
                           "--ros-args", "--params-file", str(path)], env=ros_env,
                          capture_output=True, text=True, timeout=60)


@pytest.mark.parametrize("gamma, message", [
    ([1.0, 2.0, 3.0], "parameter 'adaptive.gamma' has 3 values; it takes 1 or 2 (per body), 22 "
                      "(Γ's diagonal) or 484 (Γ row-major, 22 parameters)"),
    ([1.0] * 21 + [0.0], "parameter 'adaptive.gamma': Γ must be positive definite: its "
                         "smallest eigenvalue is 0"),
])
def test_a_bad_update_gain_stops_the_node_naming_the_key(tmp_path, ros_env, gamma, message):
    proc = _start(tmp_path, ros_env, gamma=gamma)
    assert proc.returncode == 2, proc.stdout + proc.stderr
    assert message in proc.stderr
    assert "Traceback" not in proc.stderr


def test_a_rate_the_sampled_loop_cannot_hold_stops_the_node_with_the_largest(tmp_path, ros_env):
    """The linear part's fast mode (the largest eigenvalue of ``K = M(q)⁻¹ K_D`` along the
    reference: 8.4 × the rate on the two-link, 3350 1/s at rate 400) cannot be held with zoh at
    1 ms: refused, with the rate that would hold (214 1/s)."""
    proc = _start(tmp_path, ros_env, rate=400.0)
    assert proc.returncode == 2, proc.stdout + proc.stderr
    assert "the gains refused: the sampled loop cannot hold them, spectral radius" in proc.stderr
    assert ("spectral radius 3.0853 ≥ 1 at T = 1 ms with the zoh hold; the largest that would "
            "hold: adaptive.rate 214 1/s") in proc.stderr
    assert "Traceback" not in proc.stderr


# -- the node in process ------------------------------------------------------------------------
TWO_LINK = str(CONFIG / "robots/two_link.urdf")


def adaptive_loop(h, **params):
    from sensor_msgs.msg import JointState

    from fblin_ros.ros.computed_torque_node import ComputedTorqueNode
    from rosutil import joint_loop, overrides

    base = dict(urdf=TWO_LINK, reference__type="setpoint", reference__offset=[0.2, 0.1],
                hold="zoh", adaptive__enabled=True, state_timeout=0.3, diagnostics_period=0.0,
                fill_in=0)  # dead reckoning needs a fixed model: not the adaptive law
    base.update(params)
    node = ComputedTorqueNode(context=h.context, parameter_overrides=overrides(**base))
    h.listen(JointState, "/computed_torque/xi")
    return node, joint_loop(h, node)


def test_a_state_gives_the_slotine_li_torque_and_the_estimate_on_xi(harness):
    """The command is ``M q̈_r + C q̇_r + N + D q̇_r − K_D s`` at the nominal model (pinocchio's
    crba and Christoffel ``C``, not the regressor), and ~/xi carries ``π̂`` (the nominal model's
    parameters, by name) and ``π̂̇ = −Γ Yᵀ s``; a live kp is refused."""
    import pinocchio as pin
    from rclpy.parameter import Parameter

    from rosutil import commands, joint_state

    node, pub = adaptive_loop(harness)
    ctl = node.controller
    q, v = np.array([0.5, -0.3]), np.array([0.2, 0.1])
    pub.publish(joint_state(["joint1", "joint2"], q, v))
    assert harness.spin_until(lambda: commands(harness)
                              and harness.received.get("/computed_torque/xi"))
    e, de = q - np.array([0.2, 0.1]), v
    s = de + ctl.lam * e
    vr, ar = -ctl.lam * e, -ctl.lam * de
    model = ctl.model
    data = model.model.createData()
    M = pin.crba(model.model, data, q)
    M = np.triu(M) + np.triu(M, 1).T
    C = pin.computeCoriolisMatrix(model.model, data, q, v)
    expected = M @ ar + C @ vr + model.gravity(q) + model.damping * vr - ctl.kd * s
    np.testing.assert_allclose(commands(harness)[0], expected, atol=1e-9)
    xi = harness.received["/computed_torque/xi"][0]
    assert list(xi.name) == list(ctl.regressor.names)
    np.testing.assert_allclose(xi.position, ctl.nominal, atol=1e-12)
    Y = ctl.regressor.passivity(q, v, vr, ar)
    np.testing.assert_allclose(xi.velocity, -ctl.gamma @ (Y.T @ s), rtol=1e-9, atol=1e-12)
    res = node.set_parameters([Parameter("kp", value=[49.0])])[0]
    assert not res.successful and "adaptive.enabled: kp, kd" in res.reason


def test_a_bad_state_gives_the_adaptive_safe_command(harness):
    """safe_mode gravity: ``N(q)`` of the estimate at the last valid state (the law's
    safe_command), then the law again on the next good state."""
    from rosutil import commands, joint_state

    node, pub = adaptive_loop(harness, safe_mode="gravity")
    q = [0.4, 0.2]
    pub.publish(joint_state(["joint1", "joint2"], q, [0.0, 0.0], 0.0))
    assert harness.spin_until(lambda: len(commands(harness)) == 1)
    pub.publish(joint_state(["joint1", "joint2"], [float("nan"), 0.2], [0.0, 0.0], 0.001))
    assert harness.spin_until(lambda: len(commands(harness)) == 2)
    np.testing.assert_allclose(commands(harness)[1], node.controller.model.gravity(np.array(q)),
                               atol=1e-9)
    pub.publish(joint_state(["joint1", "joint2"], q, [0.0, 0.0], 0.002))
    assert harness.spin_until(lambda: len(commands(harness)) == 3)
    assert node.n_rejected == 1
