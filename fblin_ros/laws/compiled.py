"""The laws' compiled kernels: the computed-torque cycle in one C call per state for (7), (10)
and its reference, the unicycle's DFL law (45)–(47) and its predictive hold, and the predictive
hold's per-state arithmetic.

On a 7-DOF arm the arithmetic of a control cycle is ~1 µs; from Python, numpy's and pinocchio's
per-call costs made it 6.4 µs (``make bench``'s cycle breakdown: reference 1.9 µs, law with its
RNEA 3.4 µs, saturation check and Evaluation 1.2 µs). The extension ``_kernels`` (C, built with
the package; no dependency beyond Python's headers) does the whole cycle in one call
(:func:`kernel_for`): the :class:`~fblin_ros.references.joint.JointSinusoid` reference, the
error (wrapped on continuous joints), (10), the recursive Newton–Euler pass of (7) with the
model's joint damping and Coulomb friction, and the saturation check.

Its readable twin is the numpy law of :mod:`fblin_ros.laws.computed_torque` and pinocchio's RNEA:
``test_compiled_law.py`` holds them equal to round-off on every supported URDF (our arms and the
real robots of example-robot-data), and the controller falls back to the twin where the kernel
does not apply — a law other than computed torque, a reference being clipped to the position
limits, a model that is not a URDF's (the closed-form two-link) — or when the extension is not
built (:func:`kernel_for` says why; ``ComputedTorqueController(compiled=False)`` asks for the
twin). ``hold_residual`` and ``hold_blend`` are the twins, bit for bit, of
:func:`fblin_ros.laws.hold.residual_numpy` and :func:`~fblin_ros.laws.hold.blend_numpy`.

The unicycle's kernel (:func:`unicycle_kernel`) is the twin, bit for bit, of
:class:`~fblin_ros.laws.unicycle.UnicycleController`'s float code: the law with its rules at
the singularity and its limits, the planar reference (:class:`~fblin_ros.references.planar.
Circle`, ``FigureEight``, ``StraightLine``; any other is evaluated by the Python twin), and
the predictive hold's Runge–Kutta prediction through the law (``rk_floats``) and the law at
the predicted state, in one call. The planar UAV's (:func:`planar_uav_kernel`) is the same for
:class:`~fblin_ros.laws.planar_uav.PlanarUAVController`: the snap law (56)–(57) with its thrust
guard, the reference's derivatives up to its order, the status, and the prediction through
(48)–(49) under the model's actuator limits.
"""
from __future__ import annotations

import numpy as np

try:
    from fblin_ros.laws import _kernels as _kernel
    #: why the extension cannot be used here (``""``: it can)
    UNAVAILABLE = ""
    #: the predictive hold's model correction and blend (:mod:`fblin_ros.laws.hold`), bit for bit
    #: its numpy lines; None without the extension
    hold_residual, hold_blend = _kernel.hold_residual, _kernel.hold_blend
except ImportError as exc:  # pragma: no cover - a build without a C compiler
    _kernel = hold_residual = hold_blend = None
    UNAVAILABLE = (f"the C extension fblin_ros.laws._kernels is not built ({exc}); reinstall the "
                   "package with a C compiler present")


class RebuildsKernel:
    """A controller holding a compiled kernel in ``_kernel``: its constructor's ``compiled``
    option (:meth:`_start_kernel`), and pickling and deep copies (a C object neither pickles nor
    copies: the copy builds its own from the controller's facts with ``_rebuild_kernel()``,
    ``_build_kernel()`` unless overridden; the twin runs where the extension is not built)."""

    def _start_kernel(self, compiled: bool | None, twin: str) -> None:
        """``compiled`` False: the ``twin`` runs (``compiled_reason`` says so); otherwise
        ``_build_kernel()``, and ``True`` without a kernel is a ``ValueError`` saying why."""
        if compiled is False:
            self.compiled_reason = f"{twin}: compiled=False"
            return
        self._build_kernel()
        if compiled and self._kernel is None:
            raise ValueError(f"compiled=True, but {self.compiled_reason}")

    def _build_kernel(self) -> None:
        raise NotImplementedError

    def __getstate__(self) -> dict:
        state = dict(self.__dict__)
        if state.get("_kernel") is not None:
            state["_kernel"] = True
        return state

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        if state.get("_kernel") is True:
            self._kernel = None
            self._rebuild_kernel()

    def _rebuild_kernel(self) -> None:
        self._build_kernel()


#: pinocchio joint types the kernel runs: (prismatic, fixed axis or None for the joint's own)
_JOINTS = {
    "JointModelRX": (False, (1.0, 0.0, 0.0)), "JointModelRY": (False, (0.0, 1.0, 0.0)),
    "JointModelRZ": (False, (0.0, 0.0, 1.0)), "JointModelRevoluteUnaligned": (False, None),
    "JointModelRUBX": (False, (1.0, 0.0, 0.0)), "JointModelRUBY": (False, (0.0, 1.0, 0.0)),
    "JointModelRUBZ": (False, (0.0, 0.0, 1.0)),
    "JointModelRevoluteUnboundedUnaligned": (False, None),
    "JointModelPX": (True, (1.0, 0.0, 0.0)), "JointModelPY": (True, (0.0, 1.0, 0.0)),
    "JointModelPZ": (True, (0.0, 0.0, 1.0)), "JointModelPrismaticUnaligned": (True, None),
}


def kernel_for(model) -> tuple[object | None, str]:
    """``(kernel, "")`` — the compiled cycle of ``model``'s chain — or ``(None, why not)``.

    ``model`` is a :class:`~fblin_ros.plants.manipulator.ManipulatorModel`; the kernel copies its
    chain (placements, inertias, axes, mimic joints, damping, Coulomb friction, gravity) as it is
    now.
    """
    if _kernel is None:
        return None, UNAVAILABLE
    pm = getattr(model, "model", None)
    if pm is None or not hasattr(pm, "jointPlacements"):
        return None, f"{type(model).__name__} is not a pinocchio (URDF) model"
    chain = {k: [] for k in ("parent", "prismatic", "coordinate", "scaling", "offset", "axis",
                             "rotation", "translation", "mass", "com", "inertia")}
    for j in range(1, pm.njoints):
        joint = pm.joints[j]
        if joint.shortname() == "JointModelMimic":
            prismatic, axis, scaling, offset = _mimic_motion(model, j)
        else:
            kind = _JOINTS.get(joint.shortname())
            if kind is None or joint.nv != 1:
                return None, f"joint '{pm.names[j]}' ({joint.shortname()}) is not in the kernel"
            prismatic, axis = kind
            if axis is None:
                axis = np.asarray(joint.extract().axis, dtype=float)
                axis = axis / np.linalg.norm(axis)
            scaling, offset = 1.0, 0.0
        placement, body = pm.jointPlacements[j], pm.inertias[j]
        for key, value in (("parent", int(pm.parents[j]) - 1), ("prismatic", prismatic),
                           ("coordinate", int(joint.idx_v)), ("scaling", scaling),
                           ("offset", offset), ("axis", axis),
                           ("rotation", np.asarray(placement.rotation).reshape(-1)),
                           ("translation", placement.translation), ("mass", body.mass),
                           ("com", body.lever), ("inertia", np.asarray(body.inertia).reshape(-1))):
            chain[key].append(value)
    flat = {k: np.concatenate([np.atleast_1d(np.asarray(v, dtype=float)) for v in vals])
            for k, vals in chain.items() if k not in ("parent", "prismatic", "coordinate")}
    n = model.n
    kernel = _kernel.ComputedTorqueKernel(
        n=n, parent=chain["parent"], prismatic=chain["prismatic"],
        coordinate=chain["coordinate"], **flat, armature=np.asarray(pm.armature, dtype=float),
        damping=model.damping,
        coulomb=model.coulomb if model.friction == "coulomb" else np.zeros(n),
        friction_width=model.friction_width, gravity=np.asarray(pm.gravity.linear, dtype=float))
    return kernel, ""


def _mimic_motion(model, j: int) -> tuple[bool, np.ndarray, float, float]:
    """``(prismatic, axis, scaling, offset)`` of mimic joint ``j``: its body moves by the joint
    motion about (along) the unit ``axis`` by ``scaling q + offset``, ``q`` the followed joint's
    coordinate — read off pinocchio's own placements of the body at ``q = 0`` and ``q = 1/2``
    (the twist between them is ``scaling · S / 2``), so whatever the mimicked joint's type and
    pinocchio's conventions, the kernel moves the body as pinocchio does."""
    import pinocchio as pin

    pm = model.model
    data = pm.createData()
    coordinate = pm.joints[j].idx_v
    placed = []
    for qc in (0.0, 0.5):
        q = np.zeros(model.n)
        q[coordinate] = qc
        pin.forwardKinematics(pm, data, np.array(model.configuration(q)))
        placed.append(data.liMi[j].copy())
    twist = pin.log6(placed[0].inverse() * placed[1])
    scale = max(1.0, np.linalg.norm(twist.linear))
    prismatic = bool(np.linalg.norm(twist.angular) <= 1e-12 * scale)
    s = np.asarray(twist.linear if prismatic else twist.angular, dtype=float) / 0.5
    scaling = float(np.linalg.norm(s))
    axis = s / scaling
    at_zero = pin.log6(pm.jointPlacements[j].inverse() * placed[0])
    offset = float(np.asarray(at_zero.linear if prismatic else at_zero.angular) @ axis)
    return prismatic, axis, scaling, offset


def set_reference(kernel, reference) -> bool:
    """Give ``kernel`` ``reference`` to evaluate itself when it is a
    :class:`~fblin_ros.references.joint.JointSinusoid` or a ``Setpoint`` (True: a sinusoid of
    amplitude 0, ``q̈_d`` then reads −0.0, equal to 0); any other reference is evaluated by its
    own ``derivatives`` and handed to the kernel (False)."""
    from fblin_ros.references.joint import JointSinusoid, Setpoint

    if type(reference) is Setpoint:  # a sinusoid of amplitude 0: q_d, then zeros
        n, rows = reference.dim, reference.order + 1
        kernel.set_sinusoid(reference.position, np.zeros((rows, n)), np.zeros(n), np.zeros(n))
        return True
    if type(reference) is not JointSinusoid:
        kernel.set_sinusoid(None)
        return False
    w = 2.0 * np.pi * reference.frequency  # JointSinusoid's own figures: amplitude w^k, row k
    k = np.arange(reference.order + 1)[:, None]
    kernel.set_sinusoid(reference.offset, reference.amplitude * w ** k, w, reference.phase)
    return True


def unicycle_kernel(gains, kd_bar: float, limits) -> tuple[object | None, str]:
    """``(kernel, "")`` — the compiled unicycle law with ``gains``
    (:class:`~fblin_ros.laws.unicycle.UnicycleGains`), the standstill rate ``kd_bar`` and
    ``limits`` (:class:`~fblin_ros.laws.unicycle.UnicycleLimitsConfig`) — or ``(None, why
    not)``; its reference is given by :func:`unicycle_reference`."""
    if _kernel is None:
        return None, UNAVAILABLE
    kernel = _kernel.UnicycleKernel(
        gains.flat, kd_bar, limits.sign, limits.xi_min, limits.max_speed,
        limits.max_turn_rate, limits.stop_radius * limits.stop_radius)
    return kernel, ""


def planar_figures(reference) -> tuple[int, tuple[float, ...]]:
    """``(kind, figures)`` of a planar reference the kernels evaluate — 1 a
    :class:`~fblin_ros.references.planar.Circle` ``(cx, cy, radius, omega, phase)``, 2 a
    ``FigureEight`` ``(cx, cy, a, b, omega, phase)``, 3 a ``StraightLine`` ``(x0, y0, vx, vy)``
    — or ``(0, ())`` for any other (a subclass too: it may evaluate itself differently)."""
    from fblin_ros.references.planar import Circle, FigureEight, StraightLine

    kind, r = type(reference), reference
    if kind is Circle:
        return 1, (*r.center, r.radius, r.omega, r.phase)
    if kind is FigureEight:
        return 2, (*r.center, r.a, r.b, r.omega, r.phase)
    if kind is StraightLine:
        return 3, (*r.start, *r.velocity)
    return 0, ()


def unicycle_reference(kernel, reference, origin: float) -> bool:
    """Give ``kernel`` ``reference`` (its time ``t − origin``) when the kernel evaluates it
    (:func:`planar_figures`; True), else no reference (False: the controller runs its Python
    twin)."""
    kind, figures = planar_figures(reference)
    kernel.set_reference(kind, figures, origin)
    return kind != 0


def planar_uav_kernel(controller) -> tuple[object | None, str]:
    """``(kernel, "")`` — the compiled snap law of a
    :class:`~fblin_ros.laws.planar_uav.PlanarUAVController` with its gains, model, thrust guard
    and limits as they are now — or ``(None, why not)``; its reference is given by
    :func:`planar_uav_reference`, its prediction model by ``set_model``."""
    if _kernel is None:
        return None, UNAVAILABLE
    p = controller.params
    kernel = _kernel.PlanarUAVKernel(controller._k, p.m, p.J, p.g, controller.thrust_min,
                                     p.u1_max, p.u2_max)
    return kernel, ""


def planar_uav_reference(kernel, reference) -> bool:
    """Give ``kernel`` ``reference`` (rows up to its ``order``) when the kernel evaluates it
    (:func:`planar_figures`; True), else no reference (False: the Python twin runs)."""
    kind, figures = planar_figures(reference)
    order = int(reference.order)
    if order > 32:  # the kernel's bound on the rows it returns
        kind, figures = 0, ()
    kernel.set_reference(kind, figures, max(4, min(order, 32)))
    return kind != 0
