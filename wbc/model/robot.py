"""The robot: a Pinocchio model plus which of its joints are passive and the actuators' limits.

An underactuated robot has ``nv`` velocity coordinates of which ``k`` are driven by actuators.
The selection matrix S (k × nv, Eq. 21 of the paper) picks the actuated coordinates out of the
velocity vector; torques on the passive coordinates are zero (τ = Sᵀ Γ_a, Eq. 22).

The passive joints are any set the user names: a free-flyer root (a space robot's satellite), a
prismatic root (the paper's two-mass example) or a passive joint in the middle of a chain.
"""

from __future__ import annotations

import contextlib
import os
import warnings
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pinocchio as pin

from wbc._native import _fused
from wbc.exceptions import (
    InvalidInputError,
    ModelError,
    ModelWarning,
    UnknownJointError,
)
from wbc.model.frames import frame_choices, resolve_frame
from wbc.model.model_checks import build_model, check_model
from wbc.model.state_cache import StateCache
from wbc.model.urdf_checks import check_urdf_file, check_urdf_text
from wbc.util.validation import as_vector, short_repr

FREE_FLYER_JOINT = "root_joint"
"""Name Pinocchio gives the free-flyer root joint added by :meth:`Robot.from_urdf`."""


@dataclass(eq=False)
class Robot:
    """A Pinocchio model with passive joints and actuator torque limits.

    Build it with :meth:`from_urdf` or :meth:`from_model`; do not call the constructor directly.

    Attributes:
        model: the Pinocchio model (SI units: m, kg, rad, s).
        passive_joints: names of the passive joints (free flyer included), in model order.
        actuated_joints: names of the actuated joints, in model order.
        actuated_dofs: indices into the velocity vector of the k actuated coordinates.
        passive_dofs: indices into the velocity vector of the nv − k passive coordinates.
        selection: S, the k × nv selection matrix (Eq. 21): Γ_a = S Γ.
        torque_lower, torque_upper: actuator limits, N or N·m (k,), ``lower ≤ 0 ≤ upper``.
        urdf_text: the URDF the model was built from, if any (kept for recordings).
    """

    model: pin.Model
    passive_joints: tuple[str, ...]
    actuated_joints: tuple[str, ...]
    actuated_dofs: np.ndarray
    passive_dofs: np.ndarray
    selection: np.ndarray
    _torque_lower: np.ndarray
    _torque_upper: np.ndarray
    urdf_text: str | None = None
    urdf_path: Path | None = None
    name: str = ""
    data: pin.Data = field(init=False, repr=False)
    _limit_warning: str | None = field(default=None, init=False, repr=False)
    """A ModelWarning to issue when the limits are first read (URDF joints without effort)."""

    def __post_init__(self) -> None:
        self.data = self.model.createData()
        model = self.model
        # cached index sets for the per-step hot path
        self._quaternions = [
            (model.idx_qs[j] + (3 if model.nqs[j] == 7 else 0), model.names[j])
            for j in range(1, model.njoints)
            if model.joints[j].shortname() in ("JointModelFreeFlyer", "JointModelSpherical")
        ]
        self._tril = np.tril_indices(model.nv, -1)
        a, b = self.actuated_dofs, self.passive_dofs
        self._ix_aa, self._ix_ba, self._ix_bb = np.ix_(a, a), np.ix_(b, a), np.ix_(b, b)
        # passive coordinates first and contiguous (a floating base): blocks are slices, not copies
        self._contiguous = bool(
            b.size and np.array_equal(b, np.arange(b.size)) and np.array_equal(a, np.arange(b.size, model.nv))
        )
        self._index_a = slice(b.size, model.nv) if self._contiguous else a
        self._index_b = slice(0, b.size) if self._contiguous else b
        self._nb = int(b.size)
        self._q_shape, self._v_shape = (model.nq,), (model.nv,)
        self._quaternion_starts = [iq for iq, _ in self._quaternions]
        # the terms are read off one Cholesky factor of A (passive coordinates first, or none)
        self._fast_terms = bool(self._contiguous or b.size == 0)
        #: the per-state caches of the dynamics terms (:class:`~wbc.model.state_cache.StateCache`)
        self.state_cache = StateCache()
        # the tree sparsity of A (the parent coordinate of each coordinate, -1 at a root) for the
        # compiled core, built once
        self._dof_tree = None if _fused is None else _fused.Tree(self.data.parents_fromRow)

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_urdf(
        cls,
        path: str | os.PathLike,
        *,
        free_flyer: bool = False,
        unactuated: Sequence[str] = (),
        gravity: bool = True,
        torque_limits: np.ndarray | Sequence[float] | None = None,
        allow_invalid_inertia: bool = False,
    ) -> Robot:
        """Load a robot from a URDF file.

        Args:
            path: URDF file.
            free_flyer: add a 6-DoF free-flyer root joint (named ``root_joint``), passive.
            unactuated: names of other passive joints (a prismatic root, a passive mid-chain joint).
            gravity: keep Pinocchio's default gravity (−9.81 m/s² along z); ``False`` sets it to 0.
            torque_limits: override the URDF ``effort`` limits of the actuated joints
                (N or N·m, k values, symmetric). Joints without an effort limit in the URDF (a
                continuous joint without ``<limit>``) are unlimited; a :class:`ModelWarning`
                naming them is issued when the limits are first used (by a controller or the
                QP), unless limits were set first. The mappings need no limits.
            allow_invalid_inertia: load the model even when a body's rotational inertia is not a
                rigid body's (a negative principal moment, or one larger than the sum of the other
                two, beyond rounding: :func:`wbc.model.model_checks.inertia_problem`); a
                :class:`ModelWarning` names each such body. By default that is a
                :class:`ModelError`.

        Raises:
            ModelError: missing or malformed file, non-positive masses, invalid inertias (unless
                ``allow_invalid_inertia``).
            UnknownJointError: a name in ``unactuated`` is not a moving joint of the model.
        """
        if not isinstance(path, (str, os.PathLike)):
            raise InvalidInputError(
                f"path must be a URDF file path, got {type(path).__name__} {short_repr(path)}"
            )
        path = Path(path)
        if not path.is_file():
            raise ModelError(f"URDF file {str(path)!r} does not exist or is not a file")
        check_urdf_file(path)  # size, before reading
        try:
            text = path.read_text()
        except (OSError, UnicodeDecodeError) as exc:
            raise ModelError(f"cannot read URDF file {str(path)!r}: {exc}") from exc
        check_urdf_text(text, str(path))  # what would crash or mislead Pinocchio's parser
        unactuated = _joint_names(unactuated)
        model = build_model(text, str(path), free_flyer)
        if not gravity:
            model.gravity.linear[:] = 0.0
        if free_flyer:
            if FREE_FLYER_JOINT in unactuated:
                raise InvalidInputError(
                    f"joint {FREE_FLYER_JOINT!r} is the free flyer added by free_flyer=True and "
                    "is already passive; do not name it in unactuated"
                )
            unactuated = (FREE_FLYER_JOINT, *unactuated)
        robot = cls.from_model(
            model,
            unactuated=unactuated,
            torque_limits=torque_limits,
            allow_invalid_inertia=allow_invalid_inertia,
        )
        robot.urdf_text = text
        robot.urdf_path = path
        robot.name = path.stem
        if torque_limits is None:
            # the indices are of actuated coordinates (a planar or spherical joint has several)
            owner = robot._actuated_dof_joints()
            unlimited = [owner[i] for i in robot._unlimited_actuators()]
            if unlimited:
                # issued where the limits are first used (a controller, the QP), unless limits
                # are set first: the mappings need none
                robot._limit_warning = (
                    f"{str(path)!r}: actuated joint(s) {list(dict.fromkeys(unlimited))} have no "
                    "effort limit in the URDF; their torques are taken as unlimited. Add "
                    '<limit effort="..."/> to those joints, or pass torque_limits (a scenario\'s '
                    "[limits] torque)"
                )
        return robot

    @classmethod
    def from_model(
        cls,
        model: pin.Model,
        *,
        unactuated: Sequence[str] = (),
        torque_limits: np.ndarray | Sequence[float] | None = None,
        allow_invalid_inertia: bool = False,
    ) -> Robot:
        """Wrap a Pinocchio model; ``unactuated`` names its passive joints (free flyer included).

        Torque limits default to the model's effort limits (``model.effortLimit``).
        ``allow_invalid_inertia`` as in :meth:`from_urdf`.

        Raises:
            ModelError: the model fails ``model.check``, has non-positive masses, invalid inertias
                (unless ``allow_invalid_inertia``), or every joint is passive.
            UnknownJointError: a name in ``unactuated`` is not a moving joint of the model.
            InvalidInputError: a joint named passive twice, bad torque limits.
        """
        if not isinstance(model, pin.Model):
            raise InvalidInputError(f"model must be a pinocchio.Model, got {type(model).__name__}")
        unactuated = _joint_names(unactuated)
        check_model(model, bool(allow_invalid_inertia))
        moving = [model.names[j] for j in range(1, model.njoints) if model.nvs[j] > 0]
        seen: set[str] = set()
        for name in unactuated:
            if name in seen:
                raise InvalidInputError(f"joint {name!r} is named passive twice in unactuated")
            seen.add(name)
            if name not in moving:
                if model.existJointName(name) or model.existFrame(name):
                    raise UnknownJointError(
                        name,
                        moving,
                        "a fixed joint or a frame, not a moving joint; only moving joints can be passive",
                    )
                raise UnknownJointError(name, moving)
        passive_ids = sorted(model.getJointId(n) for n in seen)
        actuated_ids = [j for j in range(1, model.njoints) if model.nvs[j] > 0 and j not in passive_ids]
        if not actuated_ids:
            bodies = [f.name for f in model.frames if f.type == pin.FrameType.BODY][:6]
            raise ModelError(
                f"every joint is passive ({', '.join(repr(model.names[j]) for j in passive_ids) or 'none'}; "
                f"no other joint moves): the robot has no actuator to move its links {bodies}"
            )
        passive_dofs = np.array(
            [i for j in passive_ids for i in range(model.idx_vs[j], model.idx_vs[j] + model.nvs[j])],
            dtype=int,
        )
        actuated_dofs = np.array(
            [i for j in actuated_ids for i in range(model.idx_vs[j], model.idx_vs[j] + model.nvs[j])],
            dtype=int,
        )
        k = actuated_dofs.size
        selection = np.zeros((k, model.nv))
        selection[np.arange(k), actuated_dofs] = 1.0
        lower = -np.asarray(model.effortLimit, dtype=float)[actuated_dofs].copy()
        upper = np.asarray(model.effortLimit, dtype=float)[actuated_dofs].copy()
        if hasattr(model, "lowerEffortLimit"):
            lower = np.asarray(model.lowerEffortLimit, dtype=float)[actuated_dofs].copy()
            upper = np.asarray(model.upperEffortLimit, dtype=float)[actuated_dofs].copy()
        robot = cls(
            model=model,
            passive_joints=tuple(model.names[j] for j in passive_ids),
            actuated_joints=tuple(model.names[j] for j in actuated_ids),
            actuated_dofs=actuated_dofs,
            passive_dofs=passive_dofs,
            selection=selection,
            _torque_lower=lower,
            _torque_upper=upper,
            name=model.name,
        )
        if torque_limits is not None:
            robot.set_torque_limits(torque_limits)
        else:
            robot._check_limits(robot._torque_lower, robot._torque_upper)
        return robot

    # ------------------------------------------------------------------ sizes and names
    @property
    def nq(self) -> int:
        """Size of the configuration vector."""
        return self.model.nq

    @property
    def nv(self) -> int:
        """Size of the velocity vector (the paper's n)."""
        return self.model.nv

    @property
    def num_actuated(self) -> int:
        """Number of actuated velocity coordinates (the paper's k)."""
        return int(self.actuated_dofs.size)

    @property
    def has_free_flyer(self) -> bool:
        """True if the robot has a free-flyer root joint."""
        return self.model.njoints > 1 and self.model.joints[1].shortname() == "JointModelFreeFlyer"

    @property
    def mass(self) -> float:
        """Total mass, kg."""
        return float(sum(self.model.inertias[j].mass for j in range(self.model.njoints)))

    @property
    def frame_names(self) -> list[str]:
        """Names of all frames of the model."""
        return [f.name for f in self.model.frames]

    @property
    def passive_is_root(self) -> bool:
        """True if the passive joints form the root of the kinematic tree.

        That is, every passive joint's parent is the universe or another passive joint. The
        generalized Jacobian (zero momentum of the passive coordinates, Eq. A.3–A.8) is defined
        only then: their generalized momentum is conserved when no external force acts.
        """
        cached = self.__dict__.get("_passive_is_root")
        if cached is None:
            passive = {self.model.getJointId(n) for n in self.passive_joints}
            cached = bool(passive) and all(self.model.parents[j] in passive | {0} for j in passive)
            self.__dict__["_passive_is_root"] = cached
        return cached

    # ------------------------------------------------------------------ the compiled core
    @property
    def uses_compiled_core(self) -> bool:
        """True when the compiled per-step core (``wbc._fused``) computes this robot's dynamics
        terms; False without it (``WBC_PURE_PYTHON=1``, no C compiler at install) and inside
        :meth:`pure_python`."""
        return self._dof_tree is not None

    @contextlib.contextmanager
    def pure_python(self, enabled: bool = True) -> Iterator[None]:
        """Compute this robot's dynamics terms on the pure-Python path inside the ``with`` block.

        The compiled core is switched off for this robot only (other robots keep it) and the
        state caches (:attr:`state_cache`) are cleared on entry and on exit, so that no terms from
        the other path are served from them. The compiled core is restored on exit, also when the
        block raises; nested blocks restore what the enclosing one set. With ``enabled=False``
        nothing changes (for code that runs both paths). For comparing or timing the two paths:
        both give the same terms (to rounding, about 1e-12 relative).
        """
        if not enabled:
            yield
            return
        tree = self._dof_tree
        self._dof_tree = None
        self.state_cache.clear()
        try:
            yield
        finally:
            self._dof_tree = tree
            self.state_cache.clear()

    @property
    def torque_lower(self) -> np.ndarray:
        """Lower actuator torque limits, N or N·m (k,), ≤ 0 (``-inf``: unlimited)."""
        self._warn_unlimited()
        return self._torque_lower

    @torque_lower.setter
    def torque_lower(self, value: np.ndarray) -> None:
        self._limit_warning = None
        self._torque_lower = value

    @property
    def torque_upper(self) -> np.ndarray:
        """Upper actuator torque limits, N or N·m (k,), ≥ 0 (``inf``: unlimited)."""
        self._warn_unlimited()
        return self._torque_upper

    @torque_upper.setter
    def torque_upper(self, value: np.ndarray) -> None:
        self._limit_warning = None
        self._torque_upper = value

    def _warn_unlimited(self) -> None:
        if self._limit_warning is not None:
            message, self._limit_warning = self._limit_warning, None
            warnings.warn(ModelWarning(message), stacklevel=3)

    @property
    def torque_limits(self) -> np.ndarray:
        """Symmetric-view torque limits, N or N·m (k,): max(|lower|, upper)."""
        return np.maximum(-self.torque_lower, self.torque_upper)

    def set_torque_limits(self, limits: np.ndarray | Sequence[float] | tuple) -> None:
        """Override the actuator torque limits.

        Args:
            limits: a k-vector of symmetric limits (N or N·m, ≥ 0), or a ``(lower, upper)`` pair of
                k-vectors with ``lower ≤ 0 ≤ upper``; ``inf`` means unlimited.
        """
        lower, upper = parse_torque_limits(limits, self.num_actuated)
        self._limit_warning = None  # limits chosen explicitly
        self._torque_lower, self._torque_upper = lower, upper

    def _check_limits(self, lower: np.ndarray, upper: np.ndarray) -> None:
        parse_torque_limits((lower, upper), self.num_actuated)

    def _actuated_dof_joints(self) -> list[str]:
        """Name of the joint of each actuated coordinate (k entries; a joint with several degrees
        of freedom, planar or spherical, is named once per coordinate)."""
        model = self.model
        return [name for name in self.actuated_joints for _ in range(model.nvs[model.getJointId(name)])]

    def _unlimited_actuators(self) -> list[int]:
        """Indices of the actuated coordinates whose lower or upper torque limit is infinite."""
        lower, upper = self._torque_lower, self._torque_upper
        return np.flatnonzero(~np.isfinite(lower) | ~np.isfinite(upper)).tolist()

    # ------------------------------------------------------------------ lookups and states
    def frame_id(self, name: str) -> int:
        """Index of the frame ``name`` (see :func:`wbc.model.frames.resolve_frame` for shared names).

        A name shared by a link and a joint (ANYmal C's ``LF_HAA``) is the link's ``BODY``
        frame; ``"joint:LF_HAA"`` (or ``body:``, ``fixed_joint:``, ``op_frame:``, ``sensor:``)
        asks for the frame of that type.

        Raises:
            UnknownFrameError: no such frame (the message lists the valid frame names).
        """
        cache = self.__dict__.get("_frame_ids")
        if cache is None:
            cache = self.__dict__["_frame_ids"] = {}
        hit = cache.get(name) if isinstance(name, str) else None
        if hit is None:
            hit = cache[name] = resolve_frame(self.model, name)
        return hit

    @property
    def frame_choices(self) -> list[str]:
        """The frame names :meth:`frame_id` accepts: each name once, and for a name shared by
        frames of several types, also its typed spellings (``"joint:LF_HAA"``)."""
        return frame_choices(self.model)

    def neutral(self) -> np.ndarray:
        """The neutral configuration (identity quaternion for a free flyer)."""
        return pin.neutral(self.model)

    def random_configuration(self, rng: np.random.Generator, position_range: float = 1.0) -> np.ndarray:
        """A random configuration; unbounded coordinates drawn in ±``position_range`` (m or rad).

        Bounded joints are drawn uniformly within their limits, a free flyer gets a uniformly
        random orientation.
        """
        lo = np.array(self.model.lowerPositionLimit, dtype=float)
        hi = np.array(self.model.upperPositionLimit, dtype=float)
        q = np.empty(self.nq)
        for j in range(1, self.model.njoints):
            iq, nq = self.model.idx_qs[j], self.model.nqs[j]
            kind = self.model.joints[j].shortname()
            if kind == "JointModelFreeFlyer":
                q[iq : iq + 3] = rng.uniform(-position_range, position_range, 3)
                quat = rng.normal(size=4)
                q[iq + 3 : iq + 7] = quat / np.linalg.norm(quat)
            elif nq == self.model.nvs[j]:
                a, b = lo[iq : iq + nq], hi[iq : iq + nq]
                with np.errstate(over="ignore", invalid="ignore"):
                    finite = np.isfinite(a) & np.isfinite(b) & (b - a < 1e6)
                a = np.where(finite, a, -position_range)
                b = np.where(finite, b, position_range)
                q[iq : iq + nq] = rng.uniform(a, b)
            else:  # continuous (cos, sin) or spherical joints: use Pinocchio's sampler
                q[iq : iq + nq] = pin.randomConfiguration(self.model)[iq : iq + nq]
        return q

    def check_configuration(self, q: np.ndarray | Sequence[float]) -> np.ndarray:
        """Validate a configuration vector (nq, finite, unit quaternions) and return it as floats."""
        q = as_vector(q, self.nq, "q (configuration)")
        for iq, name in self._quaternions:
            quat = q[iq : iq + 4]
            norm2 = float(quat @ quat)
            if abs(norm2 - 1.0) > 2e-6:
                raise InvalidInputError(
                    f"q[{iq}:{iq + 4}] is the quaternion (x, y, z, w) of joint {name!r} and must "
                    f"have unit norm (|norm² - 1| <= 2e-6), got norm {norm2**0.5:.9g}; normalise it"
                )
        return q

    def check_velocity(self, v: np.ndarray | Sequence[float]) -> np.ndarray:
        """Validate a velocity vector (nv, finite) and return it as floats."""
        return as_vector(v, self.nv, "v (velocity)")

    def full_torque(self, tau_actuated: np.ndarray) -> np.ndarray:
        """τ = Sᵀ Γ_a (Eq. 22): the nv-vector of joint torques, zero on passive coordinates."""
        tau = np.zeros(self.nv)
        tau[self.actuated_dofs] = tau_actuated
        return tau


def parse_torque_limits(limits, k: int) -> tuple[np.ndarray, np.ndarray]:
    """Turn a symmetric k-vector or a ``(lower, upper)`` pair into checked (lower, upper) arrays."""
    if isinstance(limits, (str, bytes)) or limits is None:
        raise InvalidInputError(f"torque limits must be numbers (N or N·m), got {short_repr(limits)}")
    try:
        if isinstance(limits, tuple) and len(limits) == 2 and np.ndim(limits[0]) == 1:
            lower = np.asarray(limits[0], dtype=float)
            upper = np.asarray(limits[1], dtype=float)
        else:
            arr = np.asarray(limits, dtype=float)
            if arr.ndim == 0:
                arr = np.full(k, float(arr))
            lower, upper = -arr, arr.copy()
    except (TypeError, ValueError, OverflowError) as exc:
        raise InvalidInputError(
            f"torque limits must be a number, a k-vector or a (lower, upper) pair of k-vectors "
            f"(N or N·m, k = {k}), got {short_repr(limits)}: {exc}"
        ) from exc
    for name, arr in (("lower", lower), ("upper", upper)):
        if arr.shape != (k,):
            raise InvalidInputError(
                f"torque limits ({name}) must have one value per actuated coordinate, shape ({k},), "
                f"got shape {arr.shape}"
            )
        if np.isnan(arr).any():
            bad = np.flatnonzero(np.isnan(arr)).tolist()
            raise InvalidInputError(f"torque limits ({name}) contain NaN at actuated indices {bad}")
    if (lower > 0).any() or (upper < 0).any():
        bad = np.flatnonzero((lower > 0) | (upper < 0)).tolist()
        raise InvalidInputError(
            f"torque limits must satisfy lower <= 0 <= upper (a symmetric limit must be >= 0); "
            f"violated at actuated indices {bad}"
        )
    return lower, upper


def _joint_names(unactuated) -> tuple[str, ...]:
    """``unactuated`` as a tuple of joint names, with a clear error for anything else."""
    if isinstance(unactuated, str):
        raise InvalidInputError(
            f"unactuated must be a sequence of joint names, got the string {unactuated!r}; "
            f"write unactuated=({unactuated!r},)"
        )
    try:
        names = tuple(unactuated)
    except TypeError:
        raise InvalidInputError(
            f"unactuated must be a sequence of joint names, got {type(unactuated).__name__} "
            f"{short_repr(unactuated)}"
        ) from None
    bad = [n for n in names if not isinstance(n, str)]
    if bad:
        raise InvalidInputError(f"unactuated must hold joint names (strings), got {short_repr(bad)}")
    return names
