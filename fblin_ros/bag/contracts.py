"""Which bag topic plays which role, and how its messages map to arrays.

A loop's contract (docs/architecture.md "Topic contracts") is built from
:data:`fblin_ros.topics.LOOPS`:
the state topic and the command topic with their types. The controller's telemetry lives in the
node's namespace (``/<controller>/error``, ``/reference``, ``/xi``; names from
:mod:`fblin_ros.topics`). :func:`find_loop` matches a bag's topics to these roles.

The error telemetry maps to the error state ``z`` of the designed dynamics ``ż = A z``
(:class:`ErrorLayout`); a command message maps to the input vector ``u``
(:func:`command_decoder`). Importing this module needs no ROS.
"""
from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

from fblin_ros.bag import cdr
from fblin_ros import topics


def leaf(name: str) -> str:
    """The name inside the node's namespace: ``error`` for ``~/error``."""
    return name.removeprefix("~/")


def telemetry_topic(controller: str, name: str) -> str:
    """The absolute topic of a controller's telemetry: ``/computed_torque/error`` for
    ``("computed_torque", topics.ERROR)``."""
    return f"/{controller}/{leaf(name)}"


# -- loop contracts -------------------------------------------------------------------------------
@dataclass(frozen=True)
class Contract:
    """The topics of one loop (docs/architecture.md "Topic contracts"), names relative.

    ``state`` and ``command`` are ``(topic, type)``; ``command_types`` lists every command type
    the loop accepts (the unicycle: Twist or TwistStamped), the first being ``command[1]``.
    """

    loop: str
    state: tuple[str, str]
    command: tuple[str, str]
    planar: bool = False  # outputs are a path in the plane (plot y_1 against y_0)
    command_types: tuple[str, ...] = ()


PLANAR_LOOPS = frozenset({"planar_uav", "quadrotor"})  # plotted in a plane (the quadrotor's x–y)
#: the controller node of a loop whose topics another loop shares (the telemetry's namespace
#: picks the contract between them)
LOOP_CONTROLLERS = {"planar_uav": "planar_uav_controller", "quadrotor": "quadrotor_controller"}
CONTRACTS = tuple(
    Contract(loop, state, (command, types[0]), loop in PLANAR_LOOPS, tuple(types))
    for loop, (state, (command, types)) in topics.LOOPS.items())
CONTRACTS_BY_NAME = {c.loop: c for c in CONTRACTS}

#: telemetry role → (name inside the controller's namespace, accepted message types)
TELEMETRY = {
    "error": (leaf(topics.ERROR), (topics.JOINT_STATE_TYPE, topics.FLOAT_ARRAY_TYPE)),
    "reference": (leaf(topics.REFERENCE), (topics.JOINT_TRAJECTORY_TYPE,)),
    "xi": (leaf(topics.XI), (topics.JOINT_STATE_TYPE,)),
}


def _match(names: dict[str, str], name: str) -> str | None:
    """The bag topic ``/name`` or ``/<ns>/name`` (shortest wins)."""
    found = sorted((t for t in names if t == "/" + name or t.endswith("/" + name)), key=len)
    return found[0] if found else None


@dataclass
class LoopTopics:
    """The topics of a bag that play each role (None when absent)."""

    contract: Contract | None
    state: str | None = None
    command: str | None = None
    error: str | None = None
    reference: str | None = None
    xi: str | None = None
    diagnostics: str | None = None
    clock: str | None = None

    ROLES = ("state", "command", "error", "reference", "xi", "diagnostics", "clock")

    @property
    def controller(self) -> str | None:
        """The controller node's name, from its telemetry namespace (``/computed_torque/error``)."""
        if self.error is None:
            return None
        return self.error.rsplit("/", 2)[-2] or None

    def as_dict(self) -> dict[str, str | None]:
        """Role → topic, for every role (``Analysis.roles``)."""
        return {k: getattr(self, k) for k in self.ROLES}


def find_loop(names: dict[str, str], loop: str | None = None,
              controller: str | None = None) -> LoopTopics:
    """Which bag topic plays which role. ``names``: topic → type.

    ``loop`` forces a contract (``manipulator``, ``unicycle``, ``planar_uav``, ``quadrotor``,
    ``model``); ``controller`` picks the telemetry of one controller node when several are
    recorded. A command topic counts only with one of its contract's types. Between contracts
    that match equally (the planar UAV and the quadrotor share ``odom`` and ``cmd_wrench``) the
    one whose controller (:data:`LOOP_CONTROLLERS`) recorded the error telemetry wins.
    """
    if loop is not None and loop not in CONTRACTS_BY_NAME:
        raise ValueError(f"unknown loop {loop!r}; one of {', '.join(CONTRACTS_BY_NAME)}")
    candidates = [CONTRACTS_BY_NAME[loop]] if loop else list(CONTRACTS)
    suffix, msg_types = TELEMETRY["error"]
    recorders = {t.rsplit("/", 2)[-2] for t, ty in names.items()
                 if t.endswith(f"/{suffix}") and ty in msg_types and t.count("/") >= 2}
    best, best_score = None, -1
    for c in candidates:
        s, cmd = _match(names, c.state[0]), _match(names, c.command[0])
        if cmd is not None and names[cmd] not in c.command_types:
            cmd = None
        score = (s is not None) + (cmd is not None)
        own = LOOP_CONTROLLERS.get(c.loop)
        if score and own is not None and own in recorders | {controller}:
            score += 0.5  # its own controller's telemetry is in the bag
        if score > best_score:
            best, best_score = LoopTopics(c, s, cmd), score
    out = best if best is not None and (best_score > 0 or loop) else LoopTopics(None)

    def telemetry(role: str) -> str | None:
        suffix, msg_types = TELEMETRY[role]
        found = sorted(t for t, ty in names.items() if t.endswith(f"/{suffix}") and
                       ty in msg_types and t.count("/") >= 2)
        if controller is not None:
            found = [t for t in found if t.rsplit("/", 2)[-2] == controller]
        return found[0] if found else None

    out.error = telemetry("error")
    out.reference = telemetry("reference")
    out.xi = telemetry("xi")
    out.diagnostics = topics.DIAGNOSTICS if topics.DIAGNOSTICS in names else None
    out.clock = topics.CLOCK if topics.CLOCK in names else None
    return out


# -- error telemetry layouts ----------------------------------------------------------------------
@dataclass
class ErrorLayout:
    """How one error message maps to the error state ``z`` (in the order ``A`` uses).

    ``JointState`` telemetry (computed torque, PFL, unicycle): ``z = (e, ė)`` = (position,
    velocity); the planar UAV's names ``(y, z, y_ddot, z_ddot)`` carry ``(e, ë)`` in position and
    ``(ė, e⃛)`` in velocity, reordered to the lecture's ``z = (e, ė, ë, e⃛)``; the quadrotor's
    ``(x, y, z, yaw, x_ddot, y_ddot, z_ddot)`` likewise, with ``ë`` and ``e⃛`` of the first three
    outputs only (the heading's chain has order 2): ``z = (e, ė, ë_xyz, e⃛_xyz)``. The model
    controller's ``Float64MultiArray`` is ``[t, z…]`` with ``z`` output-major as labelled.
    """

    names: list[str]
    n_z: int
    out_cols: list[int]
    rate_cols: list[int | None]
    n_u: int = 0
    perm: tuple[int, ...] | None = None  # z = (pos + vel)[perm] for JointState telemetry

    @property
    def width(self) -> int:
        return self.n_z + self.n_u

    def row(self, pos: tuple, vel: tuple, eff: tuple) -> tuple:
        """``(z…, u…)`` of one JointState error message."""
        pv = pos + vel
        if self.perm is not None:
            pv = tuple(pv[i] for i in self.perm)
        return pv + eff


def joint_state_layout(names: Sequence[str], n_pos: int, n_vel: int, n_eff: int
                       ) -> ErrorLayout | str:
    """The layout of JointState error telemetry, or the reason it has none."""
    names = list(names)
    if not (len(names) == n_pos == n_vel):
        return (f"{len(names)} names, {n_pos} positions, {n_vel} velocities (error telemetry "
                "needs one position and one velocity per name)")
    base = [n for n in names if not n.endswith("_ddot")]
    p = len(base)
    q = len(names) - p  # outputs (the first q) whose chains have order 4
    if p == len(names):
        return ErrorLayout(names, 2 * p, list(range(p)), list(range(p, 2 * p)), n_eff)
    if 0 < q <= p and names[p:] == [f"{b}_ddot" for b in base[:q]]:
        # position = (e, ë), velocity = (ė, e⃛) → z = (e, ė, ë, e⃛), stacked by derivative
        n = p + q
        perm = (*range(p), *range(n, n + p), *range(p, n), *range(n + p, 2 * n))
        return ErrorLayout(base, 2 * n, list(range(p)), list(range(p, 2 * p)), n_eff, perm)
    return f"cannot tell the outputs from the names {names}"


def array_layout(label: str, size: int) -> ErrorLayout | str:
    """The layout of ``[t, y1^(0), y1^(1), …]`` arrays labelled ``t,y1^(0),…``."""
    parts = [x.strip() for x in label.split(",")]
    if len(parts) != size or parts[0] != "t":
        return f"array label {label!r} does not describe its {size} values as 't,name^(k),...'"
    names, out_cols, rate_cols = [], [], []
    for j, part in enumerate(parts[1:]):
        name, _, k = part.partition("^(")
        if k == "0)":
            names.append(name)
            out_cols.append(j)
            rate_cols.append(None)
        elif k == "1)" and names and names[-1] == name:
            rate_cols[-1] = j
    if not names:
        return f"array label {label!r} names no output error ^(0)"
    return ErrorLayout(names, size - 1, out_cols, rate_cols)


# -- command messages → u -------------------------------------------------------------------------
COMMAND_NAMES = {
    ("quadrotor", topics.WRENCH_STAMPED_TYPE): ["force.z (u1)", "torque.x", "torque.y",
                                                "torque.z"],
    topics.WRENCH_STAMPED_TYPE: ["force.z (u1)", "torque.x (u2)"],
    topics.TWIST_TYPE: ["linear.x", "angular.z"],
    topics.TWIST_STAMPED_TYPE: ["linear.x", "angular.z"],
}


def _wrench(d) -> tuple[int, tuple[float, float]]:
    stamp, v = cdr.stamped_six(d)
    return stamp, (v[2], v[3])  # force.z = u1 [N], torque.x = u2 [N·m]


def _wrench3d(d) -> tuple[int, tuple[float, float, float, float]]:
    stamp, v = cdr.stamped_six(d)
    return stamp, (v[2], v[3], v[4], v[5])  # force.z = u1 [N], torque = body moments [N·m]


def _twist(d) -> tuple[None, tuple[float, float]]:
    v = cdr.twist(d)
    return None, (v[0], v[5])  # linear.x [m/s], angular.z [rad/s]


def _twist_stamped(d) -> tuple[int, tuple[float, float]]:
    stamp, v = cdr.stamped_six(d)
    return stamp, (v[0], v[5])


def _array(d) -> tuple[None, tuple[float, ...]]:
    return None, cdr.float64_multi_array(d)


_COMMAND_DECODERS = {topics.FLOAT_ARRAY_TYPE: _array, topics.WRENCH_STAMPED_TYPE: _wrench,
                     topics.TWIST_TYPE: _twist, topics.TWIST_STAMPED_TYPE: _twist_stamped}


_COMMAND_DECODERS[("quadrotor", topics.WRENCH_STAMPED_TYPE)] = _wrench3d


def command_decoder(msg_type: str | None, loop: str | None = None
                    ) -> Callable[[bytes], tuple[int | None, tuple]] | None:
    """``data -> (stamp_ns or None, u)`` for the contract command types
    (docs/architecture.md) — of
    ``loop`` where it reads a type its own way (the quadrotor's full wrench) — None for any other
    type."""
    return _COMMAND_DECODERS.get((loop, msg_type)) or _COMMAND_DECODERS.get(msg_type)


def input_names(roles: LoopTopics, m: int, outputs: list[str]) -> list[str]:
    """Names of the ``m`` command inputs: the contract's fields, the joints of an arm (one input
    per output), else ``u0 … u{m-1}``."""
    ctype = None
    if roles.contract is not None and roles.command is not None:
        ctype = roles.contract.command[1]
    loop = roles.contract.loop if roles.contract is not None else None
    names = COMMAND_NAMES.get((loop, ctype)) or COMMAND_NAMES.get(ctype)
    if roles.contract is not None and roles.contract.loop == "manipulator" and m == len(outputs):
        names = outputs
    if names is None or len(names) != m:
        names = [f"u{j}" for j in range(m)]
    return list(names)
