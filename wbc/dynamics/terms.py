"""The per-state dynamics terms, with or without contacts: :func:`compute_terms`.

``compute_terms(robot, q, task, v)`` gives the terms of the paper's mappings
(:class:`~wbc.dynamics.task_terms.TaskTerms`: A, its factors, J, Λ, J̄, Φ, X, J*; the table of
notation is in :mod:`wbc.dynamics.task_terms`); with ``contacts=`` it gives the contact-consistent
terms with those contacts held rigidly (:class:`~wbc.dynamics.contact_terms.ContactTerms`,
C1–C13 of :mod:`wbc.dynamics.contact_terms`). One entry point for both, as the mappings and the
QP controller take ``contacts=`` as an optional argument.
"""

from __future__ import annotations

from numpy.typing import ArrayLike

from wbc.dynamics.contact_terms import ContactTerms, build_contact_terms
from wbc.dynamics.task_terms import (  # noqa: F401  (re-exported: the terms' public names)
    COMPILED,
    DEFAULT_RCOND,
    TaskTerms,
    _fused,
    cached_property,
    compute_task_terms,
)
from wbc.exceptions import InvalidInputError
from wbc.model.robot import Robot
from wbc.model.task import Task
from wbc.model.task_stack import TaskStack

__all__ = ["COMPILED", "DEFAULT_RCOND", "ContactTerms", "TaskTerms", "compute_terms"]


def compute_terms(
    robot: Robot,
    q: ArrayLike,
    task: Task | TaskStack | list[Task],
    v: ArrayLike | None = None,
    *,
    contacts=None,
    terms: TaskTerms | None = None,
) -> TaskTerms | ContactTerms:
    """The dynamics terms of ``robot`` at ``q`` (and ``v``) for ``task``, validated and cached.

    ``task`` may be a list of tasks: the terms are those of the stacked Jacobian J = [J₁; J₂; …]
    (:class:`~wbc.model.task_stack.TaskStack`; a list of one task is that task).

    With ``contacts`` (a :class:`~wbc.model.contacts.Contact` or a sequence of them; an empty one
    states the contact problem with no contact) the contact-consistent terms with those contacts
    held rigidly: :class:`~wbc.dynamics.contact_terms.ContactTerms` (``terms`` may then pass the
    :class:`TaskTerms` at the same (q, v)).

    The robot keeps the terms of the last state asked for: calling several mappings at the same
    (q, v, task) computes A, its Cholesky factor and J once.

    Returns:
        :class:`TaskTerms`, or with ``contacts`` :class:`~wbc.dynamics.contact_terms.ContactTerms`.

    Raises:
        InvalidInputError: bad q or v (shape, NaN/inf, non-unit quaternion), ``terms`` without
            contacts, or ``terms`` for another robot, task or state.
        UnknownFrameError: the task frame (or a contact frame) is not in the model.
        RedundantContactsError: the contact Jacobian is not of full row rank.
    """
    if contacts is not None:
        return build_contact_terms(robot, q, task, contacts, v, terms=terms)
    if terms is not None:
        raise InvalidInputError(
            "terms= applies with contacts (the TaskTerms under the contact terms); without contacts "
            "compute_terms returns the TaskTerms themselves"
        )
    return compute_task_terms(robot, q, task, v)
