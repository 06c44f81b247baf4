"""Whole-body control: several tasks in priority levels, constraints as objects, contacts optional.

* :mod:`~wbc.control.wholebody.tasks` — one class per task (force, frame motion, CoM, posture,
  base orientation);
* :mod:`~wbc.control.wholebody.constraints` — one class per constraint (torque box, joint limits as
  acceleration bounds, friction cone, centre of pressure, torque rate);
* :mod:`~wbc.control.wholebody.problem` — the dynamics at one state in the torques alone (contact
  forces eliminated) and each task's least-squares rows;
* :mod:`~wbc.control.wholebody.solver` — :class:`WholeBodyController`, the lexicographic solve.

Formulation and checks: ``docs/wholebody.md``.
"""

from wbc.control.wholebody.constraints import (
    CenterOfPressure,
    Constraint,
    FrictionCone,
    JointLimits,
    TorqueLimits,
    TorqueRateLimit,
    default_constraints,
)
from wbc.control.wholebody.problem import WholeBodyState
from wbc.control.wholebody.solver import TaskResult, WholeBodyController, WholeBodyProblem, WholeBodySolution
from wbc.control.wholebody.tasks import (
    BaseOrientationTask,
    ComTask,
    ForceTask,
    FrameTask,
    PostureTask,
    WholeBodyTask,
)

__all__ = [
    "BaseOrientationTask",
    "CenterOfPressure",
    "ComTask",
    "Constraint",
    "ForceTask",
    "FrameTask",
    "FrictionCone",
    "JointLimits",
    "PostureTask",
    "TaskResult",
    "TorqueLimits",
    "TorqueRateLimit",
    "WholeBodyController",
    "WholeBodyProblem",
    "WholeBodySolution",
    "WholeBodyState",
    "WholeBodyTask",
    "default_constraints",
]
