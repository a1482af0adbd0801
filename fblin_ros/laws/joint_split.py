"""The passive/actuated split of an underactuated manipulator, form (11), and the blocks (12)–(13).

``M(q) q̈ + h(q, q̇) + φ(q) = (0, u)`` (11): the joints are split by name into ``ℓ`` passive joints
``q1`` and ``m`` actuated joints ``q2`` (docs/theory.md errata 8: the acrobot has its passive joint
first, the pendubot second, the cart-pole's passive pole is the URDF's second joint), and ``M``,
``h + φ`` are permuted into the blocks ``M11, M12, M21, M22``, ``b1, b2`` of (12)–(13) that the
partial feedback linearization laws (:mod:`fblin_ros.laws.partial`) and the zero dynamics
(:mod:`fblin_ros.laws.zero_dynamics`) work on. The output is ``y = q2`` (collocated) or ``y = q1``
(non-collocated).
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from functools import cached_property

import numpy as np

COLLOCATED = "collocated"
NONCOLLOCATED = "noncollocated"
MODES = (COLLOCATED, NONCOLLOCATED)


class PartialLinearizationError(ValueError):
    """A joint split or output choice for which the PFL law does not exist, with the reason."""


@dataclass(frozen=True)
class JointSplit:
    """The passive/actuated partition of a model's joints, form (11).

    Attributes
    ----------
    joint_names : tuple of str
        All joints in the model's order (the order of ``q`` and ``q̇`` in the state).
    passive : ndarray of int, shape (ℓ,)
        Indices of ``q1`` in ``q``.
    actuated : ndarray of int, shape (m,)
        Indices of ``q2`` in ``q``, in the order of ``u``.
    """

    joint_names: tuple[str, ...]
    passive: np.ndarray
    actuated: np.ndarray

    @classmethod
    def from_names(cls, joint_names: Sequence[str], *, passive: Sequence[str] | None = None,
                   actuated: Sequence[str] | None = None) -> JointSplit:
        """Split ``joint_names`` given the passive joints, the actuated joints, or both.

        A side not given is "every other joint, in model order". Unknown, repeated or overlapping
        names, or a split with no passive or no actuated joint, raise PartialLinearizationError.
        """
        names = tuple(joint_names)
        index = {n: i for i, n in enumerate(names)}
        if passive is None and actuated is None:
            raise PartialLinearizationError("give the passive joints, the actuated joints or both")
        for label, group in (("passive", passive), ("actuated", actuated)):
            if group is None:
                continue
            if isinstance(group, str):
                raise PartialLinearizationError(f"{label} must be a list of joint names, got the "
                                                f"string {group!r}")
            unknown = [n for n in group if n not in index]
            if unknown:
                raise PartialLinearizationError(
                    f"unknown {label} joint(s) {unknown}; the model has {list(names)}")
            if len(set(group)) != len(group):
                raise PartialLinearizationError(f"{label} joints repeat: {list(group)}")
        if passive is None:
            passive = [n for n in names if n not in set(actuated)]
        if actuated is None:
            actuated = [n for n in names if n not in set(passive)]
        both = set(passive) & set(actuated)
        if both:
            raise PartialLinearizationError(
                f"joint(s) {sorted(both)} are both passive and actuated")
        if set(passive) | set(actuated) != set(names):
            missing = [n for n in names if n not in set(passive) | set(actuated)]
            raise PartialLinearizationError(f"joint(s) {missing} are neither passive nor actuated")
        if not passive:
            raise PartialLinearizationError("no passive joint: the robot is fully actuated, use "
                                            "computed torque")
        if not actuated:
            raise PartialLinearizationError("no actuated joint: nothing to linearize with")
        p = np.array([index[n] for n in passive], dtype=int)
        a = np.array([index[n] for n in actuated], dtype=int)
        p.setflags(write=False)
        a.setflags(write=False)
        return cls(names, p, a)

    @property
    def ell(self) -> int:
        """``ℓ``, the number of passive joints."""
        return int(self.passive.size)

    @property
    def m(self) -> int:
        """``m``, the number of actuated joints (inputs)."""
        return int(self.actuated.size)

    @property
    def passive_names(self) -> tuple[str, ...]:
        return tuple(self.joint_names[i] for i in self.passive)

    @property
    def actuated_names(self) -> tuple[str, ...]:
        return tuple(self.joint_names[i] for i in self.actuated)

    @cached_property
    def blocks_index(self) -> tuple:
        """``np.ix_`` meshes of the blocks 11, 12, 21, 22 (computed once)."""
        p, a = self.passive, self.actuated
        return np.ix_(p, p), np.ix_(p, a), np.ix_(a, p), np.ix_(a, a)

    def output(self, mode: str) -> np.ndarray:
        """Indices of the linearized output ``y``: ``q2`` (collocated), ``q1`` (non-collocated)."""
        return self.actuated if check_mode(mode) == COLLOCATED else self.passive

    def internal(self, mode: str) -> np.ndarray:
        """Indices of the internal coordinates ``η1``: ``q1`` (collocated, (20)), ``q2`` ((31))."""
        return self.passive if check_mode(mode) == COLLOCATED else self.actuated


def check_mode(mode: str) -> str:
    """``mode`` if it is one of :data:`MODES`, else PartialLinearizationError."""
    if mode not in MODES:
        raise PartialLinearizationError(f"mode must be one of {MODES}, got {mode!r}")
    return mode


@dataclass(frozen=True)
class Blocks:
    """``M``, ``h + φ`` in the blocks of (12)–(13): index 1 passive, index 2 actuated."""

    M11: np.ndarray
    M12: np.ndarray
    M21: np.ndarray
    M22: np.ndarray
    b1: np.ndarray
    b2: np.ndarray


def partition(M: np.ndarray, h: np.ndarray, phi: np.ndarray | float, split: JointSplit) -> Blocks:
    """Permute ``M`` (n, n), ``h`` and ``φ`` (n,) into the blocks of (12)–(13); ``b = h + φ``."""
    i11, i12, i21, i22 = split.blocks_index
    b = h + phi
    return Blocks(M[i11], M[i12], M[i21], M[i22], b[split.passive], b[split.actuated])
