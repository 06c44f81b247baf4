"""What the two problems of the QP controller share (:class:`~wbc.control.qp.FreeQP` and
:class:`~wbc.control.contact_qp.ContactQP`, the two kinds of
:class:`~wbc.control.qp_controller.QPController`): their base class (torque limits in use,
pickling without the live backend problem), the checks of their constructors' arguments (robot
and task, positive weights, ProxSuite settings), input vectors checked with the project's errors,
the tolerance at which a torque counts as at its limit, the uniform scaling of a fallback into
the limits, and the lazily evaluated force and accelerations of a :class:`~wbc.control.solution.Solution`.
"""

from __future__ import annotations

from math import isfinite

import numpy as np
import pinocchio as pin
from scipy.linalg import LinAlgError
from scipy.linalg.lapack import dpotrs

from wbc.control.qp_backends import import_proxsuite, import_qpsolvers
from wbc.dynamics.terms import TaskTerms
from wbc.exceptions import InvalidInputError
from wbc.model.robot import Robot
from wbc.model.task import Task
from wbc.util.validation import refuse_complex

__all__ = [
    "ABSURD_RATIO",
    "check_positive",
    "check_robot_task",
    "limit_thresholds",
    "non_finite_message",
    "checked_proxsuite_settings",
]

NO_LIMITS = np.zeros(0, dtype=np.intp)  # no active limit


ABSURD_RATIO = 1e12
"""A secondary torque Γ₀ beyond this multiple of the torque limits is treated as invalid input (an
immediate, flagged fallback) rather than sent to a solver that would only hit its iteration cap."""
BACKEND_RATIO = 1e6
"""Ideal torques beyond this multiple of the largest torque limit, where the active-set method
did not settle, get the flagged fallback instead of a ProxSuite run: its iterations on such
problems (1e9 x the limits and more) ran into the caps for 0.1–0.3 s (``tools/fuzz_qp.py``)."""


class QPControllerBase:
    """What the QP controllers (``wbc.control.qp.FreeQP``, ``wbc.control.contact_qp.ContactQP``)
    share: the torque limits in use (``_limits``: None follows the robot) and their copies.

    Copies and pickles (``copy.deepcopy``, multiprocessing) leave out the persistent ProxSuite
    problem and the ProxSuite module, which do not pickle: the copy rebuilds its problem at its
    first backend call (a cold start there); the rest of its state (the previous step's active
    set included) is copied."""

    @property
    def torque_lower(self) -> np.ndarray:
        """Lower torque limits in use (k; N or N·m)."""
        return self._limits[0] if self._limits is not None else self.robot.torque_lower

    @property
    def torque_upper(self) -> np.ndarray:
        """Upper torque limits in use (k; N or N·m)."""
        return self._limits[1] if self._limits is not None else self.robot.torque_upper

    def __getstate__(self) -> dict:
        state = self.__dict__.copy()
        state["_reimport_proxsuite"] = state.pop("_proxqp", None) is not None
        state["_reimport_qpsolvers"] = state.get("_qpsolvers") is not None
        state["_qpsolvers"] = None
        state["_qp"] = None
        if "_qp_dims" in state:
            state["_qp_dims"] = None
        return state

    def __setstate__(self, state: dict) -> None:
        reimport = state.pop("_reimport_proxsuite", False)
        reimport_qpsolvers = state.pop("_reimport_qpsolvers", False)
        self.__dict__.update(state)
        if reimport:
            self._proxqp = import_proxsuite()
        if reimport_qpsolvers:
            self._qpsolvers = import_qpsolvers(self.solver)


# ---------------------------------------------------------------------- constructor checks
def check_robot_task(robot, task) -> None:
    """A :class:`~wbc.model.robot.Robot` and a :class:`~wbc.model.task.Task` whose frame the robot has.

    Raises:
        InvalidInputError: not a Robot or not a Task.
        UnknownFrameError: the task's frame is not in the robot (now rather than at the first step).
    """
    if not isinstance(robot, Robot):
        raise InvalidInputError(f"robot must be a wbc.Robot, got {type(robot).__name__}")
    if not isinstance(task, Task):
        raise InvalidInputError(f"task must be a wbc.Task, got {type(task).__name__}")
    robot.frame_id(task.frame)


def check_positive(**values) -> None:
    """Every value a finite real number > 0 (a bool is not a number here).

    Raises:
        InvalidInputError: naming the first bad argument.
    """
    for name, value in values.items():
        if (
            isinstance(value, bool)
            or not isinstance(value, (int, float, np.floating, np.integer))
            or not np.isfinite(value)
            or value <= 0
        ):
            raise InvalidInputError(f"{name} must be a finite number > 0, got {value!r}")


def checked_proxsuite_settings(
    proxqp, given: dict, defaults: dict, *, managed_hint: str | None = None
) -> dict:
    """``defaults`` updated with the ProxSuite ``QP.settings`` attributes in ``given``, each checked.

    ``initial_guess`` is managed by the controllers (the warm start): with ``managed_hint`` it is
    refused with its own message (the hint says what to pass instead), else it is refused with the
    unknown names ("unknown or managed").

    Raises:
        InvalidInputError: an unknown or managed setting; the message lists the valid ones.
    """
    probe = proxqp.dense.QP(1, 0, 0, True).settings
    for key in given:
        if key == "initial_guess" and managed_hint is not None:
            raise InvalidInputError(f"initial_guess is managed by the controller; {managed_hint}")
        if key == "initial_guess" or key.startswith("_") or not hasattr(probe, key):
            valid = sorted(a for a in dir(probe) if not a.startswith("_") and a != "initial_guess")
            what = "unknown" if managed_hint is not None else "unknown or managed"
            raise InvalidInputError(f"{what} ProxSuite setting {key!r}; valid settings: {', '.join(valid)}")
    return {**defaults, **given}


# ---------------------------------------------------------------------- helpers
def as_vector(value, size: int, what: str) -> tuple[np.ndarray, list[int]]:
    """``value`` as a float vector of length ``size`` and the indices of its non-finite entries.

    Raises:
        InvalidInputError: not numeric or the wrong shape (a programming error).
    """
    if type(value) is np.ndarray and value.dtype == np.float64 and value.shape == (size,):
        arr = value  # the common case: no conversion
    else:
        refuse_complex(value, what)
        try:
            arr = np.asarray(value, dtype=float)
        except (TypeError, ValueError, OverflowError) as exc:
            raise InvalidInputError(f"{what} must be a numeric vector of length {size}: {exc}") from exc
        if arr.ndim == 0 and size == 1:
            arr = arr.reshape(1)
        if arr.shape != (size,):
            raise InvalidInputError(f"{what} must have shape ({size},), got shape {arr.shape}")
    if isfinite(arr.dot(arr)):  # finite only when every entry is
        return arr, []
    finite = np.isfinite(arr)
    if finite.all():
        return arr, []
    return arr, np.flatnonzero(~finite).tolist()


def non_finite_message(bad) -> str:
    """``"invalid input: q is not finite at indices [...]; ..."`` for the (name, indices) pairs of
    ``bad`` that have indices."""
    what = "; ".join(f"{name} is not finite at indices {idx}" for name, idx in bad if idx)
    return f"invalid input: {what}"


def limit_thresholds(lower: np.ndarray, upper: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(lo, hi): a torque at or beyond them counts as at its limit (1e-9 relative; ±inf for an
    infinite limit, which is never hit)."""
    fin_l, fin_u = np.isfinite(lower), np.isfinite(upper)
    lo = np.where(fin_l, lower + 1e-9 * np.maximum(1.0, np.where(fin_l, -lower, 0.0)), -np.inf)
    hi = np.where(fin_u, upper - 1e-9 * np.maximum(1.0, np.where(fin_u, upper, 0.0)), np.inf)
    return lo, hi


def scale_into(tau: np.ndarray, lower: np.ndarray, upper: np.ndarray, origin=None) -> np.ndarray:
    """α τ with the largest α ∈ [0, 1] that puts it within [lower, upper] (lower ≤ 0 ≤ upper).

    With ``origin`` (a point within the limits, e.g. the holding torques Γ_h): origin + α (τ − origin)
    instead; an origin outside the limits is ignored (τ itself is scaled). Non-finite entries of
    the result count as 0; the result is clipped into the limits (rounding).
    """
    if origin is not None and np.all(origin >= lower) and np.all(origin <= upper):
        step = tau - origin
        with np.errstate(divide="ignore", invalid="ignore"):
            ratio = np.where(
                step > 0, (upper - origin) / step, np.where(step < 0, (lower - origin) / step, np.inf)
            )
        alpha = min(1.0, float(np.min(ratio, initial=np.inf)))
        out = origin + max(alpha, 0.0) * step
        out = np.where(np.isfinite(out), out, 0.0)
        return np.minimum(np.maximum(out, lower), upper)
    tau = np.where(np.isfinite(tau), tau, 0.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.where(tau > 0, upper / tau, np.where(tau < 0, lower / tau, np.inf))
    alpha = min(1.0, float(np.min(ratio, initial=np.inf)))
    out = alpha * tau
    return np.minimum(np.maximum(out, lower), upper)  # rounding


class LazyForce:
    """F = X Γ (Eq. 23) of the torques, evaluated lazily (``Solution.force``)."""

    __slots__ = ("pb", "tau")

    def __init__(self, pb, tau):
        self.pb, self.tau = pb, tau

    def __call__(self) -> np.ndarray:
        return self.pb.force(self.tau)


class LazyAcceleration:
    """q̈ = A⁻¹ (Sᵀ Γ_a − h(q, v)): the dynamics equality solved for the accelerations (lazily)."""

    __slots__ = ("terms", "q", "v", "tau")

    def __init__(self, terms: TaskTerms, q, v, tau):
        self.terms, self.q, self.v, self.tau = terms, q, v, tau

    def __call__(self) -> np.ndarray:
        robot = self.terms.robot
        rhs = -pin.nonLinearEffects(robot.model, robot.data, self.q, self.v)
        rhs[robot.actuated_dofs] += self.tau
        qdd, info = dpotrs(self.terms.cholesky, rhs, lower=1)
        if info != 0:
            raise LinAlgError(f"LAPACK dpotrs failed (info={info})")
        return qdd
