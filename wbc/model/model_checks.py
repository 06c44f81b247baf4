"""Parsing a URDF into a Pinocchio model, and the physical checks of the model it gives.

Pinocchio (urdfdom) reports some URDF errors only on the process's stderr and may still return a
model: :func:`build_model` captures those messages and makes them errors. :func:`check_model`
refuses what no rigid body has, with a tolerance relative to each body's own inertia scale, so that
rounding in a valid file (iCub's −5e-20 kg·m² moments) is not taken for impossible physics.
"""

from __future__ import annotations

import contextlib
import os
import sys
import tempfile
import warnings

import numpy as np
import pinocchio as pin

from wbc.exceptions import ModelError, ModelWarning


def build_model(text: str, source: str, free_flyer: bool) -> pin.Model:
    """The Pinocchio model of the URDF ``text`` (with a free-flyer root if asked); every error
    urdfdom reports becomes a :class:`~wbc.exceptions.ModelError` naming ``source``."""
    if "<robot" not in text:
        raise ModelError(f"{source!r} is not a URDF file (no <robot> element)")
    # urdfdom reports what is wrong on the process's stderr (file descriptor 2), and on some
    # errors (an unparsable <inertial>) still returns a model without that element: capture its
    # messages, put them in the error, and treat any reported error as fatal.
    with _native_stderr() as captured:
        try:
            if free_flyer:
                model = pin.buildModelFromXML(text, pin.JointModelFreeFlyer())
            else:
                model = pin.buildModelFromXML(text)
            exc: Exception | None = None
        except (ValueError, RuntimeError) as e:
            model, exc = None, e
    errors = [
        line.split(":", 1)[1].strip()
        for line in captured.lines()
        if line.startswith("Error:") and ":" in line
    ]
    if exc is not None or errors:
        detail = " ".join(("; ".join(dict.fromkeys(errors)) or str(exc)).split())
        raise ModelError(f"cannot parse URDF {source!r}: {detail}") from exc
    return model


class _Captured:
    def __init__(self) -> None:
        self.text = ""

    def lines(self) -> list[str]:
        return [line.strip() for line in self.text.splitlines() if line.strip()]


@contextlib.contextmanager
def _native_stderr():
    """Capture what native code writes to file descriptor 2 (restored afterwards)."""
    captured = _Captured()
    try:
        sys.stderr.flush()
        saved = os.dup(2)
    except (OSError, ValueError, AttributeError):  # no usable fd 2: nothing to capture
        yield captured
        return
    try:
        with tempfile.TemporaryFile(mode="w+b") as tmp:
            os.dup2(tmp.fileno(), 2)
            try:
                yield captured
            finally:
                os.dup2(saved, 2)
                tmp.seek(0)
                captured.text = tmp.read().decode("utf-8", "replace")
    finally:
        os.close(saved)
    # pass through anything that is not a parser error (warnings, debug output)
    rest = [
        line
        for line in captured.text.splitlines(keepends=True)
        if line.strip() and not line.startswith("Error:") and not line.lstrip().startswith("at line")
    ]
    if rest:
        sys.stderr.write("".join(rest))


INERTIA_RTOL = 1e-9
"""Relative tolerance of the inertia checks, on the scale of the body's own inertia (see
:func:`inertia_problem`)."""


def inertia_problem(rotational: np.ndarray, mass: float, lever: np.ndarray) -> str:
    """Why a body's rotational inertia (kg·m², about its centre of mass) is not a rigid body's, or "".

    A rigid body's principal moments are >= 0 and each at most the sum of the other two (the
    triangle inequality of the second moments of a mass distribution). The checks tolerate rounding
    relative to the body's own inertia scale, max(|principal moment|) + m |c|² with c its centre
    of mass in the joint frame: Pinocchio merges the links of a joint by the parallel-axis theorem,
    so a body that is a point mass at distance |c| comes out with moments of order
    eps · m |c|² of either sign (iCub: −5.4e-20 kg·m² at m |c|² = 4.9e-4 kg·m²).
    """
    rot = np.asarray(rotational, dtype=float)
    eig = np.linalg.eigvalsh(0.5 * (rot + rot.T))
    scale = float(np.abs(eig).max()) + abs(mass) * float(np.dot(lever, lever))
    tol = INERTIA_RTOL * scale
    if eig[0] < -tol:
        return (
            f"principal moments {_fmt_moments(eig)} kg·m² include a negative one (must be >= 0, "
            f"tolerance {tol:.2g})"
        )
    if eig[0] + eig[1] < eig[2] * (1 - 1e-6) - tol:
        return (
            f"principal moments {_fmt_moments(eig)} kg·m²: the largest exceeds the sum of the other two "
            f"(no mass distribution has that; tolerance {tol:.2g})"
        )
    return ""


def _fmt_moments(eig: np.ndarray) -> str:
    return "[" + ", ".join(f"{x:.4g}" for x in eig) + "]"


def check_model(model: pin.Model, allow_invalid_inertia: bool = False) -> None:
    """Refuse a model no rigid-body system has: no moving joint, negative or non-finite masses,
    rotational inertias outside the rigid-body cone (or warn, with ``allow_invalid_inertia``), joints
    that move no mass, a singular joint-space inertia at the neutral configuration."""
    if model.nv == 0:
        raise ModelError("the model has no moving joint")
    data = model.createData()
    if not model.check(data):
        raise ModelError(
            "the model fails pinocchio's Model.check (joints must be added in depth-first order)"
        )
    for j in range(1, model.njoints):
        if model.nvs[j] == 0:
            continue
        mass = model.inertias[j].mass
        if not np.isfinite(mass) or mass < 0:
            raise ModelError(
                f"body of joint {model.names[j]!r} has invalid mass {mass} kg; masses must be >= 0"
            )
    bad = []
    for j in range(1, model.njoints):
        inertia = model.inertias[j]
        rot = np.asarray(inertia.inertia, dtype=float)
        lever = np.asarray(inertia.lever, dtype=float)
        if not (np.isfinite(rot).all() and np.isfinite(lever).all()):
            raise ModelError(f"body of joint {model.names[j]!r} has a non-finite inertia or centre of mass")
        problem = inertia_problem(rot, float(inertia.mass), lever)
        if problem:
            bad.append(f"body of joint {model.names[j]!r}: {problem}")
    if bad and not allow_invalid_inertia:
        raise ModelError(
            f"{len(bad)} bod{'y has' if len(bad) == 1 else 'ies have'} a rotational inertia that no "
            f"rigid body has: {'; '.join(bad)}. Fix the <inertia> of those links, or pass "
            "allow_invalid_inertia=True (in a scenario, allow_invalid_inertia = true) to "
            "use the model anyway"
        )
    for message in bad:
        warnings.warn(ModelWarning(f"{message}; used anyway (allow_invalid_inertia=True)"), stacklevel=4)
    for j in range(1, model.njoints):
        # each moving joint must carry mass somewhere in its subtree or the inertia is singular
        sub = model.subtrees[j]
        if model.nvs[j] > 0 and sum(model.inertias[i].mass for i in sub) <= 0:
            raise ModelError(
                f"joint {model.names[j]!r} moves no mass (total mass of its subtree is 0 kg): the "
                "joint-space inertia matrix would be singular; give its links positive masses"
            )
    # a joint may move mass and still no inertia (a revolute joint turning a point mass on its
    # axis): check the joint-space inertia at the neutral configuration
    mass_matrix = pin.crba(model, data, pin.neutral(model))
    mass_matrix = np.triu(mass_matrix) + np.triu(mass_matrix, 1).T
    try:
        np.linalg.cholesky(mass_matrix)
    except np.linalg.LinAlgError:
        w, vecs = np.linalg.eigh(mass_matrix)
        dof = int(np.argmax(np.abs(vecs[:, 0])))
        joint = next(
            model.names[j]
            for j in range(1, model.njoints)
            if model.idx_vs[j] <= dof < model.idx_vs[j] + model.nvs[j]
        )
        raise ModelError(
            f"the joint-space inertia matrix is singular at the neutral configuration (smallest "
            f"eigenvalue {w[0]:.3g}): joint {joint!r} moves no mass or rotational inertia; give the "
            "links it moves a positive mass and rotational inertia"
        ) from None
