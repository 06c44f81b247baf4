"""wbc: actuated-joint torques for a desired end-effector force on underactuated robots.

The public API:

* :class:`Robot`, :class:`Task` — the model with its passive joints, and the force task;
  :func:`load_robot` — a robot by name (shipped, or ``"example-robot-data:talos"``);
* :func:`generalized_jacobian`, :func:`generalized_transpose_torques` — the baseline (Eq. 4–8);
* :func:`ideal_torques` — the dynamically consistent mapping (Eq. 24–25);
* :func:`achieved_force` — the force that torques produce (Eq. 23);
* :func:`compute_terms` — the per-state terms (A, L, J, Λ, J̄, Φ, X, J*) shared by the mappings;
* :class:`QPController` — the torque-limited QP, its result :class:`Solution`;
* robots in contact (:mod:`wbc.model.contacts`): :class:`Contact`, passed as ``contacts=`` to
  :func:`compute_terms`, :func:`ideal_torques` (the contact-consistent mapping),
  :func:`achieved_force` and :class:`QPController` (then with friction cones and
  centre-of-pressure limits); :func:`compute_contact_terms`, :func:`contact_ideal_torques`,
  :class:`ContactQPController` and :data:`ContactSolution` are thin aliases of those;
* whole-body control (:mod:`wbc.control.wholebody`): :class:`WholeBodyController` with tasks in
  priority levels (:class:`ForceTask`, :class:`FrameTask`, :class:`ComTask`, :class:`PostureTask`,
  :class:`BaseOrientationTask`) and constraint objects (:class:`TorqueLimits`, :class:`JointLimits`,
  :class:`FrictionCone`, :class:`CenterOfPressure`, :class:`TorqueRateLimit`); several force tasks
  in the mappings as a list (:class:`TaskStack`).
"""

from wbc import _startup  # noqa: F401  (the wbc command's signal handling, first)
from wbc.control.contact_mappings import contact_ideal_torques
from wbc.control.mappings import (
    achieved_force,
    generalized_jacobian,
    generalized_transpose_torques,
    ideal_torques,
)
from wbc.control.qp import ContactQPController, QPController
from wbc.control.solution import ContactSolution, Solution
from wbc.control.wholebody import (
    BaseOrientationTask,
    CenterOfPressure,
    ComTask,
    ForceTask,
    FrameTask,
    FrictionCone,
    JointLimits,
    PostureTask,
    TorqueLimits,
    TorqueRateLimit,
    WholeBodyController,
    WholeBodySolution,
)
from wbc.dynamics.contact_terms import ContactTerms, compute_contact_terms
from wbc.dynamics.terms import TaskTerms, compute_terms
from wbc.exceptions import (
    InvalidInputError,
    ModelError,
    RankDeficientError,
    SolverError,
    UndefinedMappingError,
    UnknownFrameError,
    UnknownJointError,
    WbcError,
)
from wbc.model.catalog import load_robot
from wbc.model.contacts import Contact
from wbc.model.robot import Robot
from wbc.model.task import Task
from wbc.model.task_stack import TaskStack

__version__ = "0.1.0"

__all__ = [
    "BaseOrientationTask",
    "CenterOfPressure",
    "ComTask",
    "Contact",
    "ContactQPController",
    "ContactSolution",
    "ContactTerms",
    "ForceTask",
    "FrameTask",
    "FrictionCone",
    "InvalidInputError",
    "JointLimits",
    "ModelError",
    "PostureTask",
    "QPController",
    "RankDeficientError",
    "Robot",
    "Solution",
    "SolverError",
    "Task",
    "TaskStack",
    "TaskTerms",
    "TorqueLimits",
    "TorqueRateLimit",
    "UndefinedMappingError",
    "UnknownFrameError",
    "UnknownJointError",
    "WbcError",
    "WholeBodyController",
    "WholeBodySolution",
    "achieved_force",
    "compute_contact_terms",
    "compute_terms",
    "contact_ideal_torques",
    "generalized_jacobian",
    "generalized_transpose_torques",
    "ideal_torques",
    "load_robot",
]
