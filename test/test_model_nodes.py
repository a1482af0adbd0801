"""The generic model nodes over real DDS (own domain id, localhost), lockstep.

* ``fblin run`` with config/model_example3.yaml: model_sim + model_controller + recorder as three
  processes on the lecture's Example 3 tracking a sinusoid; the bag, read back with rosbags, holds
  the loop, which is sim.py's sampled loop step for step (states, inputs, errors), and the error
  decays as designed.
* The controller alone, driven by this test: a NaN or wrong-size state and a singular decoupling
  matrix give the safe command and an ERROR diagnostic; a non-Hurwitz gain change is refused
  with the reason; silence gives a stale diagnostic.
* Bad configurations refuse to start with one sentence: an unsafe model file, non-Hurwitz poles,
  a wrong number of gains, a missing model, a wrong initial state.
"""
from __future__ import annotations

import re
import time

import numpy as np
import pytest
import yaml

pytest.importorskip("rclpy")

from conftest import CONFIG, script  # noqa: E402
import rosutil  # noqa: E402
from rosutil import diagnostics_of, level, read_bag  # noqa: E402

pytestmark = pytest.mark.ros

MODELS = CONFIG / "models"


# ------------------------------------------------------------------------------------------
# the whole loop
# ------------------------------------------------------------------------------------------
def test_example3_tracks_a_sinusoid_over_dds_and_the_bag_is_the_sampled_loop(procs, ros_env,
                                                                             tmp_path):
    from fblin_ros.params.model import (model_controller_from_params, model_initial_state,
                                        model_plant_from_params)
    from fblin_ros.sim import simulate

    # 100 Hz: fewer messages than the publishers' history depth (1000), so a recorder that lags
    # on a loaded CI machine still receives every one (the config's subscribe_last makes the sim
    # wait until the recorder has matched every topic; the nodes wait for acks before exiting)
    duration, period = 3.0, 0.01
    cfg = yaml.safe_load((CONFIG / "model_example3.yaml").read_text())
    cfg["model_sim"]["ros__parameters"].update(duration=duration, publish_period=period)
    params = tmp_path / "model_example3.yaml"
    params.write_text(yaml.safe_dump(cfg))
    bag = tmp_path / "bag"
    run_all = procs([script("fblin"), "run", params, "--bag", bag, "--timeout", "60"], ros_env,
                    "fblin-run")
    assert run_all.wait(70) == 0, run_all.output()

    msgs, counts, meta_counts = read_bag(bag)
    topics = {"/state", "/input", "/model_controller/reference", "/model_controller/error",
              "/clock", "/diagnostics"}
    assert topics <= set(msgs), sorted(msgs)
    assert counts == meta_counts and {t: len(v) for t, v in msgs.items()} == meta_counts
    n_steps = int(round(duration / period)) + 1
    for topic in ("/state", "/model_controller/error", "/model_controller/reference"):
        assert len(msgs[topic]) == n_steps, (topic, len(msgs[topic]))
    assert len(msgs["/input"]) >= n_steps

    # the same loop in-process: sim.py's sampled mode at the sim's publish period, with the
    # controller, plant and x0 the nodes build from the same sections
    ctl_cfg = cfg["model_controller"]["ros__parameters"]
    sim_cfg = cfg["model_sim"]["ros__parameters"]
    ctl = model_controller_from_params(ctl_cfg)
    ref = ctl.reference
    plant = model_plant_from_params(sim_cfg)
    run = simulate(plant=plant, controller=ctl, x0=model_initial_state(sim_cfg, plant.model),
                   t_final=duration, dt=sim_cfg["dt"], mode="sampled", control_period=period,
                   record_every=int(round(period / sim_cfg["dt"])))
    assert run.ok and len(run.t) == n_steps

    state = np.array([m.data for m in msgs["/state"]])
    assert msgs["/state"][0].layout.dim[0].label == "t,x1,x2"
    np.testing.assert_allclose(state[:, 0], run.t[:len(state)], atol=1e-9)
    np.testing.assert_allclose(state[:, 1:], run.x[:len(state)], atol=1e-9)

    err = np.array([m.data for m in msgs["/model_controller/error"]])
    k = np.round(err[:, 0] / period).astype(int)
    np.testing.assert_allclose(err[:, 1:], run.error[k], atol=1e-9)
    ref_msgs = np.array([m.data for m in msgs["/model_controller/reference"]])
    np.testing.assert_allclose(ref_msgs[:, 1:], [ref.derivatives(t).ravel() for t in
                                                 ref_msgs[:, 0]], atol=1e-12)
    # /input carries no stamp: in lockstep it answers the states in order, so the recorded inputs
    # are a contiguous run of run.u (the first few may precede the recorder's discovery)
    u = np.array([m.data for m in msgs["/input"]])[:, 0]
    j0 = int(np.argmin(np.abs(run.u[:, 0] - u[0])))
    assert j0 <= 5
    n_loop = min(len(u), len(run.u) - j0)
    np.testing.assert_allclose(u[:n_loop], run.u[j0:j0 + n_loop, 0], atol=1e-9)
    # after the sim has finished, the controller's watchdog sends the safe command (zero)
    assert np.all(u[n_loop:] == 0.0) and len(u) - n_loop < 20

    # tracking: e(0) = 0.5 decays with the designed poles (−3, −4) to the sampled loop's O(dt)
    e = err[:, 1]
    assert abs(e[0] - 0.5) < 1e-12
    late = np.abs(e[err[:, 0] > 2.0]).max()
    print(f"model nodes over DDS: |e(0)| = {abs(e[0]):.3f}, max |e(t > 2 s)| = {late:.2e}")
    assert late < 2e-2
    statuses = diagnostics_of_bag(msgs, "model_controller")
    assert statuses and all(level(s) == 0 for s in statuses if s.message == "tracking")


def diagnostics_of_bag(msgs, node_name):
    return [s for arr in msgs["/diagnostics"] for s in arr.status if s.name.startswith(node_name)]


# ------------------------------------------------------------------------------------------
# the controller alone
# ------------------------------------------------------------------------------------------
def _state(t, x):
    from std_msgs.msg import Float64MultiArray

    m = Float64MultiArray()
    m.data = [float(t), *map(float, x)]
    return m


def test_controller_bad_states_singular_G_gain_changes_and_silence(procs, ros_env, peer):
    from diagnostic_msgs.msg import DiagnosticArray
    from std_msgs.msg import Float64MultiArray

    # the unicycle through the automatic dynamic extension; ξ0 = 0 is exactly singular
    ctl = procs([script("model_controller"), "--ros-args",
                 "-p", f"model:={MODELS / 'unicycle_singular.yaml'}",
                 "-p", "xi0:=[0.5]", "-p", "state_timeout:=0.4",
                 "-p", "diagnostics_period:=0.0", "-p", "poles:=[-1.0, -2.0]",
                 "-p", "reference.amplitude:=[1.0]", "-p", "reference.frequency:=[0.05]",
                 "-p", "reference.phase:=[1.5707963267948966, 0.0]"], ros_env, "controller")
    peer.subscribe(Float64MultiArray, "input")
    peer.subscribe(Float64MultiArray, "/model_controller/compensator", qos=100)
    peer.subscribe(DiagnosticArray, "/diagnostics", qos=100)
    state = peer.publisher(Float64MultiArray, "state")
    peer.wait_matched(state)
    cmds = peer.received["input"]

    def send(msg, what):
        n = len(cmds)
        if n == 0:  # the controller's reader may match us late: resend the first until heard
            rosutil.publish_until(peer, state, msg, lambda: len(cmds) > n, what)
        else:
            state.publish(msg)
            peer.spin_until(lambda: len(cmds) > n, 5.0, what)
        return list(cmds[-1].data)

    u = send(_state(10.0, [1.0, 0.0, 1.5707963267948966]), "a command for a valid state")
    assert u[0] == pytest.approx(0.5)                       # u1 = ξ
    assert np.all(np.isfinite(u))
    xi = peer.received["/model_controller/compensator"]
    peer.spin_until(lambda: len(xi) >= 1, 5.0, "the compensator telemetry")
    assert list(xi[-1].data) == [10.0, 0.5]

    # a gain change: refused with the reason, then accepted
    set_array = rosutil.parameter_setter(peer, "model_controller")

    bad = set_array("poles", [-1.0, 0.5])
    assert not bad.successful and "negative real part" in bad.reason, bad.reason
    bad = set_array("k", [1.0, 2.0, 3.0])
    assert not bad.successful and "need 4 values" in bad.reason, bad.reason
    good = set_array("poles", [-2.0, -3.0])
    assert good.successful, good.reason
    peer.spin_until(lambda: "new gains" in ctl.output(), 5.0, "the new gains to be logged")

    for msg, why in ((_state(10.1, [float("nan"), 0.0, 0.0]), "NaN"),
                     (_state(10.2, [0.0, 0.0]), "expected 4")):
        assert send(msg, f"the safe command ({why})") == [0.0, 0.0]
        peer.spin_until(lambda: any(level(s) == 2 and why in s.message
                                    for s in diagnostics_of(peer, "model_controller")),
                        5.0, f"an ERROR diagnostic naming {why}")
    assert ctl.p.poll() is None, ctl.output()

    # silence: the watchdog sends the safe command and a stale ERROR
    n = len(cmds)
    peer.spin_until(lambda: any(level(s) == 2 and "stale" in s.message
                                for s in diagnostics_of(peer, "model_controller")),
                    5.0, "a stale-state diagnostic")
    assert len(cmds) > n and all(list(m.data) == [0.0, 0.0] for m in cmds[n:])


def test_controller_at_a_singular_decoupling_matrix_sends_the_safe_command(procs, ros_env,
                                                                           peer):
    from diagnostic_msgs.msg import DiagnosticArray
    from std_msgs.msg import Float64MultiArray

    procs([script("model_controller"), "--ros-args",
           "-p", "model:=models/unicycle_singular.yaml", "-p", "xi0:=[0.0]",
           "-p", "diagnostics_period:=0.0", "-p", "state_timeout:=5.0"], ros_env, "controller")
    peer.subscribe(Float64MultiArray, "input")
    peer.subscribe(DiagnosticArray, "/diagnostics", qos=100)
    state = peer.publisher(Float64MultiArray, "state")
    peer.wait_matched(state)
    cmds = peer.received["input"]
    state.publish(_state(1.0, [0.0, 0.0, 0.0]))
    peer.spin_until(lambda: len(cmds) >= 1, 5.0, "a command")
    assert list(cmds[-1].data) == [0.0, 0.0]
    peer.spin_until(lambda: any(level(s) == 2 and "non-finite command" in s.message
                                for s in diagnostics_of(peer, "model_controller")),
                    5.0, "an ERROR diagnostic for the singular law")


def test_dynamic_extension_over_dds_is_the_sampled_loop_of_sim_py(procs, ros_env, peer):
    """The planar UAV model (G singular: two integrators on u1, ξ = (u1, u̇1)) through the generic
    nodes: the compensator is integrated by the controller node, and the loop it closes over DDS
    is sim.py's sampled loop with the same controller, state for state."""
    from std_msgs.msg import Float64MultiArray

    from fblin_ros.params.model import model_controller_from_params, model_plant_from_params
    from fblin_ros.sim import simulate

    period, duration, x0 = 0.01, 2.0, [0.3, 1.0, 0.0, 0.0, 0.0, 0.0]
    ref = dict(offset=[0.0, 1.0], amplitude=[0.5, 0.3], frequency=[0.1, 0.2])
    poles = [-2.0, -2.5, -3.0, -3.5]
    args = ["-p", "model:=models/planar_uav.yaml"]
    procs([script("model_controller"), "--ros-args", *args, "-p", f"poles:={poles}",
           *[a for k, v in ref.items() for a in ("-p", f"reference.{k}:={v}")]], ros_env,
          "controller")
    subs = [peer.subscribe(Float64MultiArray, topic) for topic in
            ("state", "/model_controller/error", "/model_controller/compensator")]
    # the telemetry subscriptions matched before the run starts (the sim waits for /state)
    peer.spin_until(lambda: all(s.get_publisher_count() >= 1 for s in subs[1:]), 30.0,
                    "the controller's telemetry publishers")
    sim = procs([script("model_sim"), "--ros-args", *args, "-p", f"initial_state:={x0}",
                 "-p", f"publish_period:={period}", "-p", f"duration:={duration}",
                 "-p", "wait_for_subscribers:=2", "-p", "start_delay:=1.0"], ros_env, "sim")
    n_steps = int(round(duration / period)) + 1
    err = peer.received["/model_controller/error"]
    peer.spin_until(lambda: sim.p.poll() is not None and len(err) >= n_steps - 1, 30.0,
                    "the run and its error telemetry")
    assert sim.wait(5) == 0, sim.output()

    # the controller and plant the nodes build from the same parameters
    values = {"model": "models/planar_uav.yaml", "poles": poles, "reference": ref}
    ctl = model_controller_from_params(values)
    assert ctl.reference.order == 4 and ctl.gamma == (4, 4)
    run = simulate(plant=model_plant_from_params(values), controller=ctl, x0=np.array(x0),
                   t_final=duration, dt=0.001, mode="sampled", control_period=period,
                   record_every=int(round(period / 0.001)))
    assert run.ok and len(run.t) == n_steps
    e = np.array([m.data for m in err])
    k = np.round(e[:, 0] / period).astype(int)
    np.testing.assert_allclose(e[:, 1:], run.error[k], atol=1e-9)
    xi = np.array([m.data for m in peer.received["/model_controller/compensator"]])
    k = np.round(xi[:, 0] / period).astype(int)
    np.testing.assert_allclose(xi[:, 1:], run.xi[k], atol=1e-9)
    # ξ(0) from the reference: hover thrust m (g + z̈_d) = m g, and u̇1 = m z⃛_d(0) (m = 1 kg)
    assert xi[0, 1:] == pytest.approx([9.81, -0.3 * (2 * np.pi * 0.2) ** 3], rel=1e-6)
    states = np.array([m.data for m in peer.received["state"]])
    k = np.round(states[:, 0] / period).astype(int)
    np.testing.assert_allclose(states[:, 1:], run.x[k], atol=1e-9)
    assert np.abs(run.error[-1, [0, 4]]).max() < 0.5 * np.abs(run.error[0, [0, 4]]).max()


def test_controller_with_unstamped_states_uses_its_clock(procs, ros_env, peer):
    from std_msgs.msg import Float64MultiArray

    procs([script("model_controller"), "--ros-args", "-p", "model:=models/example3.yaml",
           "-p", "state_stamped:=false", "-p", "state_timeout:=5.0"], ros_env, "controller")
    peer.subscribe(Float64MultiArray, "input")
    peer.subscribe(Float64MultiArray, "/model_controller/error", qos=100)
    state = peer.publisher(Float64MultiArray, "state")
    peer.wait_matched(state)
    msg = Float64MultiArray()
    msg.data = [0.2, -0.1]                      # x only
    for k in range(3):
        n = len(peer.received["input"])
        state.publish(msg)
        peer.spin_until(lambda: len(peer.received["input"]) > n, 5.0, "a command")
        time.sleep(0.05)
    errors = peer.received["/model_controller/error"]
    peer.spin_until(lambda: len(errors) >= 3, 5.0, "the error telemetry")
    t = np.array([m.data[0] for m in errors])
    assert np.all(np.diff(t) > 0.02)             # wall-clock stamps of the node
    # the default reference is y_d ≡ 0: e = (x1, x2)
    assert list(errors[-1].data[1:]) == [0.2, -0.1]
    assert np.isfinite(peer.received["input"][-1].data[0])


# ------------------------------------------------------------------------------------------
# the sim alone
# ------------------------------------------------------------------------------------------
def test_sim_integrates_the_model_and_rejects_a_wrong_size_input(procs, ros_env, peer):
    from diagnostic_msgs.msg import DiagnosticArray
    from std_msgs.msg import Float64MultiArray

    sim = procs([script("model_sim"), "--ros-args", "-p", "model:=models/example3.yaml",
                 "-p", "initial_state:=[1.0, 0.0]", "-p", "duration:=0.05",
                 "-p", "publish_period:=0.01", "-p", "u_max:=[0.5]"], ros_env, "sim")
    peer.subscribe(Float64MultiArray, "state")
    peer.subscribe(DiagnosticArray, "/diagnostics", qos=10)
    cmd = peer.publisher(Float64MultiArray, "input")
    states = peer.received["state"]
    answered = 0
    deadline = time.monotonic() + 30.0
    while time.monotonic() < deadline and sim.p.poll() is None:
        peer.executor.spin_once(timeout_sec=0.02)
        if len(states) > answered:
            m = Float64MultiArray()
            m.data = [1.0, 2.0] if answered == 0 else [3.0]     # wrong size first, then u = 3
            cmd.publish(m)
            answered += 1
    peer.spin_until(lambda: len(states) >= 5, 5.0, "five states")
    assert sim.wait(10) == 0, sim.output()
    assert any("command rejected" in s.message and "expected 1" in s.message
               for s in diagnostics_of(peer, "model_sim"))

    from fblin_ros.integrate import rk4_step
    from fblin_ros.symbolic import load_model
    from fblin_ros.symbolic.plant import ModelPlant

    plant = ModelPlant(load_model(MODELS / "example3.yaml"), u_max=[0.5])
    x = np.array([1.0, 0.0])
    expected = [x]
    for k in range(len(states) - 1):
        u = np.zeros(1) if k == 0 else plant.clip_input(np.array([3.0]))   # clipped to 0.5
        for _ in range(10):
            x = rk4_step(lambda t, xx: plant.dynamics(t, xx, u), 0.0, x, 0.001)
        expected.append(x)
    got = np.array([m.data for m in states])
    np.testing.assert_allclose(got[:, 0], 0.01 * np.arange(len(got)), atol=1e-9)
    np.testing.assert_allclose(got[:, 1:], expected, atol=1e-12)


def test_realtime_loop_tracks_and_the_nodes_stop_on_sigterm_and_sigint(procs, ros_env, peer):
    import signal

    from std_msgs.msg import Float64MultiArray

    common = ["-p", "model:=models/example3.yaml"]
    ctl = procs([script("model_controller"), "--ros-args", *common, "-p", "poles:=[-4.0, -5.0]",
                 "-p", "reference.amplitude:=[0.5]", "-p", "reference.frequency:=[0.5]",
                 "-p", "reference_time:=absolute"], ros_env, "controller")
    sim = procs([script("model_sim"), "--ros-args", *common, "-p", "mode:=realtime",
                 "-p", "publish_period:=0.005", "-p", "initial_state:=[0.3, 0.0]"], ros_env,
                "sim")
    peer.subscribe(Float64MultiArray, "/model_controller/error", qos=1000)
    errors = peer.received["/model_controller/error"]
    peer.spin_until(lambda: len(errors) > 0 and errors[-1].data[0] - errors[0].data[0] > 2.0,
                    30.0, "2 s of realtime tracking")
    e = np.array([m.data for m in errors])
    # the sim starts 0.3 off the reference and holds its state until the controller's first
    # command, which may come after its first telemetry (first_command_wait: the controller
    # waits to see the sim's command reader); 1.5 s after the sim's first controlled step the
    # loop has converged, to the zero-order hold's O(dt)
    marks = re.findall(r"first controlled step at sim time ([0-9.]+) s", sim.output())
    t_first = max(float(marks[0]), e[0, 0]) if marks else e[0, 0]
    print(f"first telemetry at t = {e[0, 0]:.3f} s, the sim's first controlled step at "
          f"{marks[0] if marks else '?'} s")
    late = e[e[:, 0] > t_first + 1.5, 1]
    assert late.size and np.abs(late).max() < 0.02, np.abs(late).max()
    sim.signal(signal.SIGTERM)
    ctl.signal(signal.SIGINT)
    assert sim.wait(10) == 0, sim.output()
    assert ctl.wait(10) == 0, ctl.output()
    assert "Traceback" not in sim.output() + ctl.output()


# ------------------------------------------------------------------------------------------
# refusing to start
# ------------------------------------------------------------------------------------------
def test_nodes_refuse_bad_configurations_with_one_sentence(procs, ros_env, tmp_path):
    evil = tmp_path / "evil.yaml"
    marker = tmp_path / "pwned"
    evil.write_text(yaml.safe_dump({"states": ["x1"], "inputs": ["u"],
                                    "f": [f"__import__('os').system('touch {marker}')"],
                                    "g": [1], "h": ["x1"]}))
    cases = [
        ("model_controller", [f"model:={evil}"], "'__'"),
        ("model_controller", ["model:=models/example3.yaml", "poles:=[-1.0, 2.0]"],
         "negative real part"),
        ("model_controller", ["model:=models/example3.yaml", "k:=[1.0, 2.0, 3.0]"],
         "need 2 values"),
        ("model_controller", ["model:=models/nope.yaml"], "model file not found"),
        ("model_controller", ["model:=models/example3.yaml", "model_parameters:=['w']"],
         "name=number"),
        ("model_controller", [], "parameter 'model' is required"),
        ("model_controller", ["model:=models/example3.yaml", "extend:=u=two"],
         "a dynamic extension is 'auto'"),
        ("model_controller", ["model:=models/unicycle_singular.yaml", "extend:=u2=1"],
         "singular everywhere"),
        ("model_sim", ["model:=models/example3.yaml", "initial_state:=[1.0]"],
         "needs 2 values"),
        ("model_sim", ["model:=models/example3.yaml", "model_parameters:=['nope=1.0']"],
         "unknown parameter"),
    ]
    started = [(procs([script(exe), "--ros-args", *[a for kv in args for a in ("-p", kv)]],
                      ros_env, exe), reason) for exe, args, reason in cases]
    for p, reason in started:
        assert p.wait(30) == 2, p.output()
        out = p.output()
        assert "[fatal]" in out and reason in out and "Traceback" not in out, out
    assert not marker.exists()


# ------------------------------------------------------------------------------------------
# the node and the offline builder: one controller, and no derivation thread left running
# ------------------------------------------------------------------------------------------
def test_node_and_offline_builder_build_the_same_controller_from_the_params_file():
    """``model_controller`` built from config/model_example3.yaml (as ``ros2 run`` builds it, cut
    off from the graph) and ``model_controller_from_params`` on the file's section: one law."""
    from fblin_ros.ros.replay import offline_node
    from fblin_ros.params.model import model_controller_from_params

    params = CONFIG / "model_example3.yaml"
    offline = model_controller_from_params(
        yaml.safe_load(params.read_text())["model_controller"]["ros__parameters"])
    with offline_node(params) as (section, node):
        assert section == "model_controller"
        online = node.controller
        np.testing.assert_array_equal(online.closed_loop_matrix, offline.closed_loop_matrix)
        np.testing.assert_array_equal(online.safe_command("equilibrium"),
                                      offline.safe_command("equilibrium"))
        rng = np.random.default_rng(7)
        x0 = np.array([0.5, 0.0])
        for ctl in (online, offline):
            ctl.reset(0.0, x0)
        for k in range(1, 6):
            x = x0 + rng.normal(scale=0.3, size=2)
            a, b = online.update(0.002 * k, x), offline.update(0.002 * k, x)
            np.testing.assert_allclose(a.u, b.u, rtol=0, atol=1e-12)
            np.testing.assert_allclose(a.error, b.error, rtol=0, atol=1e-12)


def test_the_node_starts_no_derivation_thread(tmp_path, monkeypatch):
    """The node derives its law without solving det G = 0: sympy.solve is never called and no
    thread is left behind — even where the solve would outlast its time limit and be abandoned,
    still computing, beside the control loop (the unicycle's extension: det G = ξ)."""
    import importlib
    import threading

    import sympy

    from fblin_ros.ros.replay import offline_node

    derive_mod = importlib.import_module("fblin_ros.symbolic.derive")  # the module, not derive()
    calls = []
    real_solve = sympy.solve

    def slow_solve(*a, **k):      # a det G = 0 that sympy grinds on
        calls.append(a)
        time.sleep(1.0)
        return real_solve(*a, **k)

    monkeypatch.setattr(derive_mod, "SOLVE_TIMEOUT", 0.05)
    monkeypatch.setattr(derive_mod.sympy, "solve", slow_solve)
    params = tmp_path / "model.yaml"
    params.write_text(yaml.safe_dump({"model_controller": {"ros__parameters": {
        "model": str(MODELS / "unicycle_singular.yaml"), "xi0": [0.5]}}}))
    before = set(threading.enumerate())
    with offline_node(params) as (_section, node):
        assert not calls, "the node solved det G = 0"
        assert set(threading.enumerate()) == before
        d = node.derivation
        assert d.extension and d.singular_where == derive_mod.SINGULAR_NOT_SOLVED
        x = np.array([1.0, 0.0, 1.57])
        node.controller.reset(0.0, x)
        assert abs(node.controller.update(0.0, x).status["det_G"]) == pytest.approx(0.5)


# ------------------------------------------------------------------------------------------
# a saved derivation instead of deriving at start-up
# ------------------------------------------------------------------------------------------
def test_controller_from_a_saved_derivation_answers_like_the_derived_one(procs, ros_env, peer,
                                                                         tmp_path):
    """``model_controller`` with ``derivation:=FILE`` (fblin derive --json) answers a state with
    the command of the node that derives the law; the two start-up times (process start to first
    command) are printed, not asserted (a shared machine)."""
    import signal
    import subprocess
    import sys

    from std_msgs.msg import Float64MultiArray

    saved = tmp_path / "planar_uav.json"
    r = subprocess.run([sys.executable, "-m", "fblin_ros.cli", "derive",
                        str(MODELS / "planar_uav.yaml"), "--json", "-o", str(saved)],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    peer.subscribe(Float64MultiArray, "input")
    state = peer.publisher(Float64MultiArray, "state")
    msg = Float64MultiArray()
    msg.data = [0.0, 0.1, -0.1, 0.05, 0.0, 0.1, 0.0]
    answers, times = {}, {}
    for how, extra in (("derive", []), ("load", ["-p", f"derivation:={saved}"])):
        t0 = time.monotonic()
        ctl = procs([script("model_controller"), "--ros-args", "-p",
                     f"model:={MODELS / 'planar_uav.yaml'}", "-p", "xi0:=[9.81, 0.0]",
                     "-p", "state_timeout:=30.0", *extra], ros_env, f"controller-{how}")
        peer.received["input"].clear()
        peer.spin_until(lambda: state.get_subscription_count() > 0, 120.0, "the controller")
        deadline = time.monotonic() + 60.0
        while not peer.received["input"] and time.monotonic() < deadline:
            state.publish(msg)                       # resend until heard (discovery race)
            peer.spin_for(0.2)
        assert peer.received["input"], ctl.output()
        times[how] = time.monotonic() - t0
        answers[how] = list(peer.received["input"][0].data)
        ctl.signal(signal.SIGINT)
        assert ctl.wait(10) == 0, ctl.output()
        peer.spin_until(lambda: state.get_subscription_count() == 0, 10.0, "the controller gone")
    print(f"\nmodel_controller start-up to the first command (planar UAV): derive "
          f"{times['derive']:.2f} s, load a saved derivation {times['load']:.2f} s")
    np.testing.assert_allclose(answers["load"], answers["derive"], rtol=0, atol=1e-12)
