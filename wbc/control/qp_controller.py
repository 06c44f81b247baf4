"""The one QP controller's class: :class:`QPController`, contacts an optional argument.

``QPController(robot, task, torque_limits, solver, contacts=None, ...)`` builds the controller of
the problem asked for — the free-floating problem of :mod:`wbc.control.qp` or, with contacts, the
contact QP of :mod:`wbc.control.contact_qp` — from a registry of the subclasses (each declares its
``kind`` when it is defined, qpsolvers' solver-registry pattern): one class to build, check with
``isinstance`` and document, and no forwarding layer on the per-step path. Both problems' modules
are imported by ``wbc`` itself, so both kinds are registered before any controller is built.
"""

from __future__ import annotations

from typing import ClassVar

from wbc.control.qp_common import QPControllerBase
from wbc.exceptions import InvalidInputError

__all__ = ["QPController"]


class QPController(QPControllerBase):
    """The torque-limited QP controller: actuated torques that best produce an end-effector force,
    on a free-floating (or fixed-base) robot or, with ``contacts``, a robot in contact.

    Build it once per robot, task (and contact set), then call ``solve(q, v, force_desired,
    tau0=None, *, terms=None)`` at every control step; it returns a
    :class:`~wbc.control.solution.Solution`. The backend's problem (for the default ProxSuite
    backend, one persistent dense QP) is kept between steps.

    ``QPController(...)`` returns the controller of its problem, a subclass registered here:
    :class:`~wbc.control.qp.FreeQP` (no contacts: the problem of :mod:`wbc.control.qp`) or, when
    ``contacts`` is given, :class:`~wbc.control.contact_qp.ContactQP` (the contact QP (Q1) of
    :mod:`wbc.control.contact_qp_problem`). Both have ``solve``, ``reset()``,
    ``set_torque_limits()``, ``matrices()``, ``torque_lower`` / ``torque_upper`` and the settings
    as attributes.

    Args:
        robot: the robot (any set of passive joints).
        task: end-effector frame and axes.
        torque_limits: a k-vector of symmetric limits (N or N·m, ≥ 0), or a ``(lower, upper)``
            pair with ``lower ≤ 0 ≤ upper``; ``inf`` means unlimited. Default (None): the robot's
            limits, read at each step (``robot.set_torque_limits`` takes effect at once).
        solver: ``"proxsuite"`` (default: native, persistent, warm-started ProxSuite dense QP),
            or any ``qpsolvers`` backend name (``"osqp"``, ``"daqp"``, ``"quadprog"``,
            ``"clarabel"``, ``"proxqp"``, …).
        contacts: the contacts held (a :class:`~wbc.model.contacts.Contact` or a sequence of
            them; an empty sequence states the contact problem with no contact), or None
            (default): no contact.
        hold: with contacts: add the holding torques Γ_h (default True); the force asked for is
            then the force beyond holding.
        motion_weight: with contacts: w, the weight of the null-space acceleration energy relative
            to the task-force error (> 0; default 0.1; :mod:`wbc.control.contact_qp_problem`).
        exact_force: without contacts: make the force a hard equality X Γ_a = F_d instead of a
            least-squares cost; unreachable forces are then reported ``"infeasible"``.
        secondary_weight: ε of the secondary term (the null-space term; with contacts the
            internal-force term) relative to the primary's scale (> 0, dimensionless; default 1e-8).
        warm_start: ProxSuite only: keep one QP alive and warm-start it with the ideal torques
            clipped into the limits (default). ``False`` builds a fresh QP at every step with
            ProxSuite's default initial guess (a cold solve, for comparison). For ``qpsolvers``
            backends the warm start is passed as ``initvals`` (solvers that support it use it).
        polish: return the exact optimum, found by an active-set method and verified by the KKT
            conditions (default True). ``False``: the backend's answer as it is.
        shortcut: call the backend only when no verified optimum is found without it (default
            True): the ideal torques when they satisfy every constraint (they are the optimum;
            ``solver_status="skipped"``), else (with ``polish``) the exact optimum of the
            active-set method warm-started with the previous step's active set
            (``solver_status="active_set"``). ``False`` calls the backend every step.
        damping: damping of the ideal torques used as warm start and fallback when the task map
            (X, X_c) is rank deficient (> 0; as ``ideal_torques(..., damping=...)``).
        rcond: relative singular-value threshold of the rank test of the task map.
        **solver_settings: backend settings, e.g. ``eps_abs=1e-9, max_iter=100`` (ProxSuite's
            ``QP.settings`` attributes, or keyword arguments of the ``qpsolvers`` backend). They
            act on the scaled problem (unit-diagonal Hessian, O(1) variables).

    Raises:
        SolverError: the backend is not installed (the message gives the ``pip install``).
        InvalidInputError: bad limits, weights, contacts, an unknown backend or setting, or an
            option that does not apply (``hold`` without contacts, ``exact_force`` with them).
    """

    _KINDS: ClassVar[dict[str, type]] = {}

    def __init_subclass__(cls, kind: str | None = None, **kwargs):
        super().__init_subclass__(**kwargs)
        if kind is not None:
            prev = QPController._KINDS.get(kind)
            if prev is not None and (prev.__module__, prev.__qualname__) != (
                cls.__module__,
                cls.__qualname__,
            ):
                # (the same class defined again, a module reload as IPython's autoreload does, replaces it)
                raise InvalidInputError(
                    f"a QP controller of kind {kind!r} is already registered "
                    f"({QPController._KINDS[kind].__qualname__}); subclass it instead"
                )
            QPController._KINDS[kind] = cls

    def __new__(cls, *args, **kwargs):
        if len(args) > 4:
            raise InvalidInputError(
                f"QPController takes at most 4 positional arguments (robot, task, torque_limits, "
                f"solver), got {len(args)}; contacts and the options are keywords"
            )
        if cls is QPController:
            kind = "free" if kwargs.get("contacts") is None else "contacts"
            impl = QPController._KINDS.get(kind)
            if impl is None:  # pragma: no cover - wbc imports both problems' modules
                raise InvalidInputError(f"no QP controller of kind {kind!r} is registered (import wbc first)")
            cls = impl
        elif not any(issubclass(cls, impl) for impl in QPController._KINDS.values()):
            raise InvalidInputError(
                f"{cls.__qualname__} subclasses QPController, which only chooses a problem: subclass "
                "wbc.control.qp.FreeQP (no contacts) or wbc.control.contact_qp.ContactQP (contacts)"
            )
        return super().__new__(cls)

    def __repr__(self) -> str:
        contacts = getattr(self, "contacts", None)
        extra = f", contacts={[c.frame for c in contacts]}" if contacts is not None else ""
        task, solver = getattr(self, "task", None), getattr(self, "solver", None)
        return f"{type(self).__name__}(task={task!r}, solver={solver!r}{extra})"
