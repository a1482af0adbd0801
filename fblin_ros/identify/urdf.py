"""Write identified parameters back into a URDF that ``computed_torque`` and ``manipulator_sim``
load (their ``urdf`` parameter).

Each body of the pinocchio model is one movable joint's child link plus every link fixed to it
(pinocchio merges those). The identified body goes into the child link's ``<inertial>`` (the
link frame is the joint frame: mass, centre of mass, inertia about the centre of mass in the
link's axes); the links fixed to it lose their ``<inertial>`` (their share is in the body now).
Identified friction goes into the joint's ``<dynamics damping=… friction=…>`` (a mimic joint's
reflected share is on the joint it follows, the mimic joint's own set to 0). Everything else in
the file is kept as it was.
"""
from __future__ import annotations

import os
import tempfile
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pinocchio as pin

from fblin_ros.plants.inertial import TorqueRegressor


def _fixed_descendants(root: ET.Element, link: str) -> list[str]:
    """The links reached from ``link`` through fixed joints only."""
    out, stack = [], [link]
    joints = root.findall("joint")
    while stack:
        parent = stack.pop()
        for j in joints:
            if j.get("type") == "fixed" and j.find("parent").get("link") == parent:
                child = j.find("child").get("link")
                out.append(child)
                stack.append(child)
    return out


def _fmt(x: float) -> str:
    return repr(float(x))


def identified_urdf(source: str | Path, regressor: TorqueRegressor, pi: np.ndarray) -> str:
    """The text of ``source`` with the bodies and friction of ``π`` (module docstring)."""
    tree = ET.parse(source)
    root = tree.getroot()
    links = {link.get("name"): link for link in root.findall("link")}
    joints = {j.get("name"): j for j in root.findall("joint")}
    for b, joint_name in enumerate(regressor.body_names):
        joint = joints[joint_name]
        child = joint.find("child").get("link")
        for name in _fixed_descendants(root, child):
            inertial = links[name].find("inertial")
            if inertial is not None:
                links[name].remove(inertial)
        p = np.asarray(pi[10 * b:10 * b + 10], dtype=float)
        link = links[child]
        old = link.find("inertial")
        if old is not None:
            link.remove(old)
        if p[0] <= 0.0:
            continue  # a massless body: no inertial at all
        inertia = pin.Inertia.FromDynamicParameters(p)
        c, Ic = np.array(inertia.lever), np.array(inertia.inertia)
        el = ET.SubElement(link, "inertial")
        ET.SubElement(el, "origin", xyz=" ".join(_fmt(v) for v in c), rpy="0 0 0")
        ET.SubElement(el, "mass", value=_fmt(inertia.mass))
        ET.SubElement(el, "inertia", ixx=_fmt(Ic[0, 0]), ixy=_fmt(Ic[0, 1]), ixz=_fmt(Ic[0, 2]),
                      iyy=_fmt(Ic[1, 1]), iyz=_fmt(Ic[1, 2]), izz=_fmt(Ic[2, 2]))
    model = regressor.model
    nb = 10 * regressor.n_bodies
    if regressor.friction != "none":
        damping = pi[nb:nb + model.n]
        coulomb = (pi[nb + model.n:nb + 2 * model.n] if regressor.friction == "coulomb"
                   else np.asarray(model.coulomb))
        for name in model.mimic_joints:
            _set_dynamics(joints[name], 0.0, 0.0)
        for i, name in enumerate(model.joint_names):
            _set_dynamics(joints[name], damping[i], coulomb[i])
    ET.indent(tree, space="  ")
    return ET.tostring(root, encoding="unicode", xml_declaration=True)


def _set_dynamics(joint: ET.Element, damping: float, friction: float) -> None:
    dyn = joint.find("dynamics")
    if dyn is None:
        dyn = ET.SubElement(joint, "dynamics")
    dyn.set("damping", _fmt(damping))
    dyn.set("friction", _fmt(friction))


def write_text(path: str | Path, text: str) -> None:
    """Write ``text`` to ``path`` atomically (a temporary file renamed): a reader never sees a
    half-written file and a failure leaves what was there."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w") as fh:
            fh.write(text)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
