"""The PFL controller node over real DDS: lockstep bringup with the manipulator sim (passive joints
unactuated) and the recorder, the bag read back by rosbags and equal to sim.py's sampled loop;
in process: joints mapped by name, the near-singular M12 on /diagnostics, bad input."""
from __future__ import annotations

import json
import math
import subprocess
import sys

import numpy as np
import pytest
import yaml

from conftest import CONFIG
from rosutil import commands, joint_loop, joint_state, overrides, read_bag, stamps

pytestmark = pytest.mark.ros

CART_POLE = str(CONFIG / "robots/cart_pole.urdf")
TWO_LINK = str(CONFIG / "robots/two_link.urdf")


@pytest.mark.slow
@pytest.mark.parametrize("config, duration", [("cart_pole_noncollocated", 1.5),
                                              ("acrobot_collocated", 1.0)])
def test_lockstep_bag_matches_the_sampled_sim(tmp_path, ros_env, config, duration):
    from fblin_ros.reports.zero_dynamics import load_demo
    from fblin_ros.sim import simulate

    doc = yaml.safe_load((CONFIG / f"{config}.yaml").read_text())
    doc["manipulator_sim"]["ros__parameters"]["duration"] = duration
    params = tmp_path / "params.yaml"
    params.write_text(yaml.safe_dump(doc))
    bag = tmp_path / "bag"
    proc = subprocess.run([sys.executable, "-m", "fblin_ros.cli", "run", str(params), "--bag",
                           str(bag), "--timeout", "120", "-q"], env=ros_env,
                          capture_output=True, text=True, timeout=180)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    msgs, counts, _ = read_bag(bag)
    recorded = set(doc["recorder"]["ros__parameters"]["topics"]) | {"/clock", "/diagnostics"}
    assert recorded <= set(msgs), f"missing topics: {recorded - set(msgs)}"
    for topic, n in counts.items():
        assert len(msgs[topic]) == n, topic
    steps = int(round(duration / 0.001)) + 1
    # the last state may go unanswered when the sim exits; every other one has its command
    assert len(msgs["/joint_states"]) == steps
    assert len(msgs["/pfl_controller/error"]) >= steps - 1
    cmds = [m.data.tolist() for m in msgs["/effort_controller/commands"]]
    assert all(len(c) == 1 for c in cmds)  # the actuated joint only
    # the sim applies zero torque to the passive joint, the command to the actuated one
    demo = load_demo(config)
    passive = demo.controller.split.passive_names[0]
    js = msgs["/joint_states"]
    i_passive = list(js[0].name).index(passive)
    assert all(m.effort[i_passive] == 0.0 for m in js)

    err_msgs = msgs["/pfl_controller/error"]
    out_names = list(demo.controller.output_names)
    assert list(err_msgs[0].name) == out_names
    err = np.array([list(m.position) + list(m.velocity) for m in err_msgs])
    # lockstep is deterministic: the bag's errors are those of sim.py's sampled loop
    run = simulate(plant=demo.plant, controller=demo.controller, x0=demo.x0, t_final=duration,
                   dt=0.001, mode="sampled")
    k = len(err)
    np.testing.assert_allclose(stamps(err_msgs), run.t[:k], atol=1e-9)
    np.testing.assert_allclose(err, run.error[:k], atol=1e-9)
    np.testing.assert_allclose(np.array(cmds[:k])[:, 0], run.u[:k, 0], atol=1e-9)
    # the reference topic carries y_d, ẏ_d, ÿ_d of the output joints
    ref = msgs["/pfl_controller/reference"][0]
    assert list(ref.joint_names) == out_names and len(ref.points[0].accelerations) == 1
    # the diagnostics carry the mode and (non-collocated) the M12 coupling
    keys = {kv.key: kv.value for m in msgs["/diagnostics"] for s in m.status
            if s.name.startswith("pfl_controller") for kv in s.values}
    assert keys.get("mode") == demo.controller.mode and "coupling" in keys
    if demo.controller.mode == "noncollocated":
        assert float(keys["coupling"]) > float(keys["coupling_threshold"])
    # the bag alone answers how well it tracked: fblin analyze against expm(A t) z0
    report = tmp_path / "analysis.json"
    proc = subprocess.run([sys.executable, "-m", "fblin_ros.cli", "analyze", str(bag), "--params",
                           str(params), "--json", str(report), "--no-progress"], env=ros_env,
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    analysis = json.loads(report.read_text())
    eig = np.linalg.eigvals(demo.controller.closed_loop_matrix)
    assert sorted(e[0] for e in analysis["designed_eigenvalues"]) == pytest.approx(
        sorted(eig.real))
    (out,) = analysis["outputs"]
    assert out["name"] == out_names[0] and out["prediction_fit"] > 0.98


# -- in process ---------------------------------------------------------------------------------
def setup_loop(h, **params):
    from fblin_ros.ros.pfl_node import PFLNode

    base = dict(urdf=CART_POLE, mode="noncollocated", passive=["pole"], kp=[25.0], kd=[10.0],
                reference__type="setpoint", reference__offset=[0.0], state_timeout=0.3,
                diagnostics_period=0.0)
    base.update(params)
    node = PFLNode(context=h.context, parameter_overrides=overrides(**base))
    return node, joint_loop(h, node)


def statuses(h):
    return [s for m in h.received["/diagnostics"] for s in m.status
            if s.name.startswith("pfl_controller")]


def test_joints_mapped_by_name_give_the_law_of_the_library(harness):
    from fblin_ros.laws.partial import JointSplit, noncollocated_pfl
    from fblin_ros.plants.cart_pole import CartPoleModel

    node, pub = setup_loop(harness)
    q, v = np.array([0.3, 0.2]), np.array([0.1, -0.4])  # (x, θ)
    pub.publish(joint_state(["wheel", "pole", "cart"], [7.0, q[1], q[0]], [7.0, v[1], v[0]]))
    assert harness.spin_until(lambda: commands(harness))
    model = CartPoleModel()
    split = JointSplit.from_names(model.joint_names, passive=["pole"])
    vv = np.array([-25.0 * q[1] - 10.0 * v[1]])
    expected, _ = noncollocated_pfl(model.mass_matrix(q), model.coriolis(q, v),
                                    model.gravity(q), vv, split)
    assert commands(harness)[0].shape == (1,)
    np.testing.assert_allclose(commands(harness)[0], expected, atol=1e-9)


def test_near_singular_coupling_is_reported_and_the_command_is_finite(harness):
    node, pub = setup_loop(harness)
    pub.publish(joint_state(["cart", "pole"], [0.0, math.pi / 2], [0.0, 1.0], 0.0))
    assert harness.spin_until(lambda: commands(harness) and any(
        "singular" in s.message for s in statuses(harness)))
    assert np.all(np.isfinite(commands(harness)[0]))
    s = next(s for s in statuses(harness) if "singular" in s.message)
    assert s.level == b"\x01"  # WARN
    values = {kv.key: kv.value for kv in s.values}
    assert float(values["coupling"]) < float(values["coupling_threshold"])
    # back to a coupled configuration: tracking again
    pub.publish(joint_state(["cart", "pole"], [0.0, 0.1], [0.0, 0.0], 0.001))
    assert harness.spin_until(lambda: any(s.message == "tracking" for s in statuses(harness)))


def test_a_bad_state_gives_zero_effort_and_an_error(harness):
    node, pub = setup_loop(harness, mode="collocated")
    pub.publish(joint_state(["cart", "pole"], [0.1, 3.0], [0.0, 0.0], 0.0))
    assert harness.spin_until(lambda: len(commands(harness)) == 1)
    pub.publish(joint_state(["cart", "pole"], [math.nan, 3.0], [0.0, 0.0], 0.001))
    assert harness.spin_until(lambda: len(commands(harness)) == 2)
    assert commands(harness)[1].tolist() == [0.0]
    assert harness.spin_until(lambda: any(s.level == b"\x02" and "NaN" in s.message
                                          for s in statuses(harness)))
    assert node.n_rejected == 1


def test_gain_changes_are_validated(harness):
    from rclpy.parameter import Parameter

    node, _ = setup_loop(harness)
    res = node.set_parameters([Parameter("kd", value=[-1.0])])[0]
    assert not res.successful and "not Hurwitz" in res.reason
    assert node.set_parameters([Parameter("kp", value=[36])])[0].successful
    assert node.controller.gains.k[0, 0] == 36.0


@pytest.mark.parametrize("edit, message", [
    ({"passive": ["elbow"]}, "unknown passive joint(s) ['elbow']"),
    ({"mode": "sideways"}, "must be one of"),
    ({"kp": [-5.0]}, "not Hurwitz"),
    ({"passive": ["joint1", "joint2"]}, "no actuated joint"),
    ({"coupling_threshold": 2.0}, "coupling_threshold"),
    ({"passive": None}, "give 'passive' or 'actuated'"),
])
def test_a_bad_params_file_stops_the_node_with_the_reason(tmp_path, ros_env, edit, message):
    doc = yaml.safe_load((CONFIG / "acrobot_collocated.yaml").read_text())
    body = doc["pfl_controller"]["ros__parameters"]
    body.update(edit)
    if "passive" in edit:
        body.pop("actuated")
    if body.get("passive", 0) is None:
        body.pop("passive")
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(doc))
    proc = subprocess.run([sys.executable, "-m", "fblin_ros.ros.pfl_node", "--ros-args",
                           "--params-file", str(path)], env=ros_env, capture_output=True,
                          text=True, timeout=60)
    assert proc.returncode == 2, proc.stdout + proc.stderr
    assert message in proc.stderr
    assert "Traceback" not in proc.stderr
