"""Joint-limit violations of a simulated state: which 1-DoF joints are outside their URDF position
limits and velocity limits, and by how much.

A plant does not stop a joint at its limit (Pinocchio's dynamics knows no limits); the controller
may keep the joints inside them (the whole-body controller's ``joint_limits = true``). The
:class:`JointLimitMonitor` of every plant counts, at each recorded state (q, v), the joints whose
position is below ``lower − POSITION_TOLERANCE`` or above ``upper + POSITION_TOLERANCE`` (rad for
revolute, m for prismatic joints) and those whose speed |v| exceeds the velocity limit by more
than ``VELOCITY_TOLERANCE`` (rad/s, m/s), and the largest excess of each kind. The checked joints
are those the whole-body :class:`~wbc.control.wholebody.constraints.JointLimits` constrains:
revolute and prismatic joints (one configuration and one velocity coordinate) with finite
position limits spanning less than 1e10 and, for velocities, a finite velocity limit > 0. The
tolerances only absorb rounding (a joint that the controller stops at its limit sits on it or
inside), far below any excess that matters mechanically.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

__all__ = [
    "POSITION_TOLERANCE",
    "VELOCITY_TOLERANCE",
    "JointLimitMonitor",
    "LimitViolations",
]

POSITION_TOLERANCE = 1e-6
"""A position counts as outside its limit beyond this, rad (revolute) or m (prismatic)."""
VELOCITY_TOLERANCE = 1e-6
"""A speed counts as above its limit beyond this, rad/s or m/s."""


class LimitViolations(NamedTuple):
    """The limit violations of one state.

    Attributes:
        position_count: joints outside their position limits (beyond the tolerance).
        position_excess: the largest distance of a joint beyond its position limit, rad or m
            (0 when every joint is inside; the tolerance is not subtracted).
        velocity_count: joints whose speed exceeds their velocity limit (beyond the tolerance).
        velocity_excess: the largest |v| − v_max, rad/s or m/s (0 when every speed is inside).
    """

    position_count: int
    position_excess: float
    velocity_count: int
    velocity_excess: float


class JointLimitMonitor:
    """Counts the joint-limit violations of states of ``model`` (a ``pin.Model``); see the
    module docstring for which joints are checked and the tolerances.

    Attributes:
        position_joints, velocity_joints: names of the joints whose position / velocity is checked.
        lower, upper: their position limits (rad or m); velocity: their velocity limits.
    """

    def __init__(
        self,
        model,
        position_tolerance: float = POSITION_TOLERANCE,
        velocity_tolerance: float = VELOCITY_TOLERANCE,
    ):
        iq, lo, hi, pnames = [], [], [], []
        iv, vmax, vnames = [], [], []
        for jid in range(1, model.njoints):
            if model.nqs[jid] != 1 or model.nvs[jid] != 1:
                continue
            q_i, v_i = model.idx_qs[jid], model.idx_vs[jid]
            qmin, qmax = float(model.lowerPositionLimit[q_i]), float(model.upperPositionLimit[q_i])
            if math.isfinite(qmin) and math.isfinite(qmax) and qmax - qmin < 1e10:
                iq.append(q_i)
                lo.append(qmin)
                hi.append(qmax)
                pnames.append(model.names[jid])
            vm = float(model.velocityLimit[v_i])
            if math.isfinite(vm) and vm > 0:
                iv.append(v_i)
                vmax.append(vm)
                vnames.append(model.names[jid])
        self.position_joints: tuple[str, ...] = tuple(pnames)
        self.velocity_joints: tuple[str, ...] = tuple(vnames)
        self.lower = np.array(lo, dtype=float)
        self.upper = np.array(hi, dtype=float)
        self.velocity = np.array(vmax, dtype=float)
        self.position_tolerance = float(position_tolerance)
        self.velocity_tolerance = float(velocity_tolerance)
        # (index, lower, upper) and (index, limit) as Python numbers: a loop over a few joints in
        # plain floats is several times faster than the numpy expression at every step
        self._pos = list(zip(iq, lo, hi, strict=True))
        self._vel = list(zip(iv, vmax, strict=True))

    def check(self, q: np.ndarray, v: np.ndarray) -> LimitViolations:
        """The violations of the state (q, v) (Pinocchio order)."""
        pc, pe, vc, ve = 0, 0.0, 0, 0.0
        tol = self.position_tolerance
        if self._pos:
            x = q.tolist()
            for i, lo, hi in self._pos:
                e = x[i] - hi if x[i] > hi else lo - x[i]
                if e > pe:
                    pe = e
                if e > tol:
                    pc += 1
        tol = self.velocity_tolerance
        if self._vel:
            y = v.tolist()
            for i, vm in self._vel:
                e = abs(y[i]) - vm
                if e > ve:
                    ve = e
                if e > tol:
                    vc += 1
        return LimitViolations(pc, pe, vc, ve)

    def info(self):
        """What the monitor checks, for the recording (:class:`wbc.logs.samples.JointLimitInfo`)."""
        from wbc.logs.samples import JointLimitInfo

        return JointLimitInfo(
            position_joints=self.position_joints,
            lower=tuple(self.lower.tolist()),
            upper=tuple(self.upper.tolist()),
            velocity_joints=self.velocity_joints,
            velocity=tuple(self.velocity.tolist()),
            position_tolerance=self.position_tolerance,
            velocity_tolerance=self.velocity_tolerance,
        )
