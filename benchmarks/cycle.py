"""What one state costs: the control cycle against Drake's InverseDynamicsController, and the
computed-torque node's callback stage by stage.

* **The control cycle** is ``controller.evaluate`` at a new time each call (reference + law +
  saturation + error: what one state costs the law), on the 7-DOF Panda arm and the 2-link arm.
  Its baseline is Drake's ``InverseDynamicsController`` on the same URDF (the same gains, the
  estimated state set through its fixed input port, the control output evaluated: the fastest
  correct way to run it from Python), measured in the same interleaved rounds when ``pydrake`` is
  installed; else the 11.5 µs measured on the reference machine, marked as such. The
  absolute targets (7-DOF ≤ 6 µs = 0.5× Drake's 11–12 µs, 2-link ≤ 4 µs) are scaled to this
  machine by Drake's time here over 11.5 µs, so a slow or busy machine moves target and figure
  together.
* **The breakdown** splits the cycle into the reference, the law (7), (10) with its RNEA (and
  the RNEA alone: pinocchio's compiled part), and the rest (saturation check, the Evaluation);
  and the node's
  state callback into deserialization (what the executor's take costs beyond the middleware),
  message → arrays, the controller's update with the node's default hold, arrays → message +
  publish of the command, telemetry, and the diagnostics/bookkeeping left — each timed alone on
  real messages and a real publisher.
  What the round trip costs beyond the callback and the bare echo is the executor's and the
  middleware's (:mod:`benchmarks.manipulator` ``dds_rows``).
"""
from __future__ import annotations

import numpy as np

from benchmarks import Row, interleaved
from benchmarks.manipulator import ARMS, _controller

#: Drake's InverseDynamicsController on the 7-DOF Panda arm on the reference machine [µs]
DRAKE_REFERENCE_US = 11.5
#: the issue's targets [µs] on that machine: the 7-DOF and the 2-link control cycle
TARGET_US = {"7-DOF": 6.0, "2-link": 4.0}


def drake_step(urdf, kp: float = 100.0, kd: float = 20.0):
    """``x ↦ τ`` of Drake's InverseDynamicsController on ``urdf`` (its first link welded to the
    world, an actuator on every 1-DOF joint), or None without ``pydrake``."""
    try:
        from pydrake.multibody.parsing import Parser
        from pydrake.multibody.plant import MultibodyPlant
        from pydrake.multibody.tree import JointIndex
        from pydrake.systems.controllers import InverseDynamicsController
    except ImportError:
        return None
    plant = MultibodyPlant(0.0)
    (instance,) = Parser(plant).AddModels(str(urdf))
    root = plant.GetBodyIndices(instance)[0]
    plant.WeldFrames(plant.world_frame(), plant.get_body(root).body_frame())
    for i in range(plant.num_joints()):
        joint = plant.get_joint(JointIndex(i))
        if joint.num_velocities() == 1:
            plant.AddJointActuator(joint.name(), joint)
    plant.Finalize()
    n = plant.num_positions()
    idc = InverseDynamicsController(plant, kp=[kp] * n, ki=[0.0] * n, kd=[kd] * n,
                                    has_reference_acceleration=True)
    ctx = idc.CreateDefaultContext()
    estimated = idc.get_input_port_estimated_state().FixValue(ctx, np.zeros(2 * n))
    idc.get_input_port_desired_state().FixValue(ctx, np.zeros(2 * n))
    idc.get_input_port_desired_acceleration().FixValue(ctx, np.zeros(n))
    out = idc.get_output_port_control()

    def step(x):
        # GetMutableData notifies the context: the output is recomputed, not read from its cache
        estimated.GetMutableData().get_mutable_value().SetFromVector(x)
        return out.Eval(ctx)
    return step


def cycle_rows(rounds: int = 15, number: int = 2000) -> list[Row]:
    from fblin_ros.laws.computed_torque import computed_torque

    rows: list[Row] = []
    speed = None  # Drake here / Drake on the machine
    for arm in ("7-DOF", "2-link"):
        model, ctl = _controller(arm, "zoh")
        n = model.n
        x = np.concatenate([ARMS[arm][1] + 0.05, np.full(n, 0.1)])
        q, v = x[:n], x[n:]
        clock = [0.0]

        def cycle(ctl=ctl):
            clock[0] += 1e-3
            return ctl.evaluate(clock[0], x, ctl.xi)

        def reference():
            clock[0] += 1e-3
            return ctl.reference.derivatives(clock[0])

        import pinocchio as pin

        ref = ctl.reference.derivatives(0.3)
        qp = model.configuration(q).copy()
        calls = {"cycle": cycle, "reference": reference,
                 "law": lambda: computed_torque(model, q, v, ref, ctl.gains, ctl._wrap),
                 "rnea": lambda: pin.rnea(model.model, model.data, qp, v, v)}
        drake = drake_step(ARMS[arm][0])
        if drake is not None:
            xd = x.copy()
            calls["drake"] = lambda: drake(xd)
        t = interleaved(calls, rounds, number)
        us = {k: s * 1e6 for k, s in t.items()}
        if drake is not None:
            rows.append(Row(f"{arm}: Drake InverseDynamicsController (baseline)", us["drake"],
                            "µs", note="pydrake, same URDF and gains, in the same rounds"))
            if arm == "7-DOF":
                speed = us["drake"] / DRAKE_REFERENCE_US
        elif arm == "7-DOF":
            rows.append(Row(f"{arm}: Drake InverseDynamicsController (baseline)",
                            DRAKE_REFERENCE_US, "µs", note="NOT measured here: pydrake is not "
                            "installed; the reference machine's figure"))
        scale = speed if speed is not None else 1.0
        where = (f"scaled by Drake here / {DRAKE_REFERENCE_US} µs = {scale:.2f}"
                 if speed is not None else "unscaled: no Drake here")
        rows.append(Row(f"{arm}: control cycle (reference + law + saturation + error)",
                        us["cycle"], "µs", target=TARGET_US[arm] * scale,
                        note=f"target {TARGET_US[arm]:g} µs {where}; "
                             f"median of {rounds} interleaved rounds"))
        if arm == "7-DOF":
            base = us.get("drake", DRAKE_REFERENCE_US)
            rows.append(Row(f"{arm}: control cycle / Drake's", us["cycle"] / base, "×",
                            target=0.5, note="measured" if drake is not None else
                            "against the unmeasured figure"))
        rows += [Row(f"{arm}: cycle breakdown: reference (q_d, q̇_d, q̈_d, …)",
                     us["reference"], "µs"),
                 Row(f"{arm}: cycle breakdown: law (7), (10) with its RNEA", us["law"], "µs",
                     note=f"pinocchio's rnea alone {us['rnea']:.2f} µs"),
                 Row(f"{arm}: cycle breakdown: saturation check, Evaluation, calls",
                     us["cycle"] - us["reference"] - us["law"], "µs")]
    return rows


def node_rows(rounds: int = 9, number: int = 1000) -> list[Row]:
    """The computed-torque node's state callback stage by stage, on the 7-DOF arm, in-process
    (a real node, real messages and publishers; no executor)."""
    import os

    import rclpy
    from rclpy.context import Context
    from rclpy.serialization import deserialize_message
    from sensor_msgs.msg import JointState

    from fblin_ros.bag.encoders import joint_state_template
    from fblin_ros.ros.computed_torque_node import ComputedTorqueNode
    from fblin_ros.ros.conversions import sec_to_stamp

    names = [f"panda_joint{i}" for i in range(1, 8)]
    ctx = Context()
    dom = 150 + (os.getpid() % 50)
    rclpy.init(context=ctx, domain_id=dom, args=[
        "bench", "--ros-args", "-p", f"urdf:={ARMS['7-DOF'][0]}", "-p", "kp:=[100.0]", "-p",
        "kd:=[20.0]", "-p", "state_timeout:=1000.0", "-p", "reference.type:=sinusoid",
        "-p", "reference.offset:=[0.0, 0.2, 0.0, -1.5, 0.0, 1.8, 0.7]", "-p",
        "reference.amplitude:=[0.3]", "-p", "reference.frequency:=[0.4]"])
    node = ComputedTorqueNode(context=ctx)
    try:
        msg = JointState(name=names, position=(ARMS["7-DOF"][1] + 0.05).tolist(),
                         velocity=[0.1] * 7)
        wire = joint_state_template(names, 7, 7, 0)  # the CDR a raw subscription hands over
        raw = wire.fill((0, 0), msg.position, msg.velocity)
        clock = {"k": 0}
        # the states of an arm tracking its reference 1 mrad and 1 mrad/s off, one per ms: the
        # loop the node runs (a fixed state under a moving reference saturates the law)
        ref = node.controller.reference
        track = [(ref.derivatives(k * 1e-3)[:2] + 1e-3).tolist() for k in range(60_000)]

        def next_msg():
            clock["k"] += 1
            k = clock["k"]
            msg.header.stamp = sec_to_stamp(k * 1e-3)
            msg.position, msg.velocity = track[k]
            return msg

        def next_raw():
            clock["k"] += 1
            k = clock["k"]
            return wire.fill(divmod(k * 1_000_000, 1_000_000_000), *track[k])

        ctl = node.controller
        t_abs, x = node.parse_state(next_msg())
        ctl.reset(0.0, x)
        node._on_state(next_raw() if node.raw_state else next_msg())
        ev = ctl.last

        def update():  # on the callback's clock: the stamps and the controller's time advance
            clock["k"] += 1
            k = clock["k"]
            return ctl.update(k * 1e-3 - node.t0, np.array(track[k][0] + track[k][1]))

        def callback():  # the state's work and what it defers (run by the executor after it)
            node._on_state(next_raw() if node.raw_state else next_msg())
            node.run_after_command()

        calls = {
            "deserialize": lambda: deserialize_message(raw, JointState),
            "parse": lambda: node.parse_state(msg),
            "parse_cdr": lambda: node.parse_state_cdr(raw),
            "wire": next_raw,
            "update": update,
            "command": lambda: node.publish_command(ev.u),
            "telemetry": lambda: node.publish_telemetry(raw if node.raw_state else msg, 0.3,
                                                        ev),
            "callback": callback,
        }
        t = interleaved(calls, rounds, number)
    finally:
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)
    us = {k: s * 1e6 for k, s in t.items()}
    every = node.params["telemetry_every"]
    tele = us["telemetry"] / every if every else 0.0
    cdr = node.raw_state
    parse = us["parse_cdr"] if cdr else us["parse"]
    callback = us["callback"] - (us["wire"] if cdr else 0.0)  # less making the bytes
    rest = callback - parse - us["update"] - us["command"] - tele
    hold = ctl.hold
    io = node.params["message_io"]
    return [
        Row("node: deserialize a JointState (rclpy: the take's Python part)", us["deserialize"],
            "µs", note="message_io rclpy" + ("" if cdr else " (this run)")),
        Row("node: message → arrays (parse_state)", us["parse"], "µs", note="message_io rclpy"),
        Row("node: CDR bytes → arrays (parse_state_cdr: all a raw take adds)", us["parse_cdr"],
            "µs", note="message_io cdr" + (" (this run)" if cdr else "")),
        Row(f"node: controller.update ({hold} hold: reference + law + hold)", us["update"],
            "µs"),
        Row("node: arrays → message + publish the command", us["command"], "µs",
            note=f"message_io {io}"),
        Row("node: telemetry (~/reference, ~/error) per published set",
            us["telemetry"], "µs", note=f"every {every} state(s) by default: {tele:.1f} µs a "
            f"state; message_io {io}"),
        Row("node: checks, stamps, clock, state age, diagnostics (the callback's rest)", rest,
            "µs"),
        Row("node: the whole state callback (_on_state)", callback, "µs",
            note=f"message_io {io}; without rclpy's take and the executor; with its deferred "
                 "work"),
    ]


def run() -> list[Row]:
    return cycle_rows() + node_rows()
