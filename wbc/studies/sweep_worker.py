"""One sweep run, on a Dask worker: simulate the run's resolved scenario with its driver (and record
it) and return its results row, whatever happens.

A row is a dictionary (:mod:`wbc.sim.sweep_results` for its columns): the run's bookkeeping, the
scalar metrics of :class:`wbc.sim.metrics.RunMetrics` and the varied values. A run that fails
(a value out of range, a diverging simulation) is a row with ``status = "error"`` and the error's
class and message, never an exception out of :func:`run_one`: one bad point does not end a sweep.
"""

from __future__ import annotations

import datetime as _dt
import json
import os
import socket
from pathlib import Path
from typing import Any

from wbc.sim.scenario import parse_scenario
from wbc.sim.sweep_results import METRIC_COLUMNS
from wbc.studies.sweep_file import RUN_SEED, RunSpec


def run_one(spec: RunSpec, record_dir: str | None = None) -> dict[str, Any]:
    """Run one sweep run and return its results row. Never raises for a failing run: the row has
    ``status = "error"`` and the error's class and message. Executed on the Dask workers."""
    from threadpoolctl import threadpool_limits

    row = _row_head(spec)
    try:
        with threadpool_limits(1):  # one run per core: BLAS threads would only compete
            row.update(_simulate(spec, record_dir))
        row["status"] = "ok"
    except KeyboardInterrupt:
        raise
    except Exception as exc:  # a failing run is a row, whatever failed
        row["status"] = "error"
        row["error"] = f"{type(exc).__name__}: {exc}"
    row["finished_utc"] = _dt.datetime.now(_dt.UTC).isoformat()
    return row


def warm_up() -> None:
    """Import what a run needs (on every worker, before the first task)."""
    import threadpoolctl  # noqa: F401

    import wbc.control.qp  # noqa: F401
    import wbc.control.wholebody  # noqa: F401
    import wbc.sim.run  # noqa: F401


def failed_row(spec: RunSpec, error: BaseException) -> dict[str, Any]:
    """The row of a run whose task failed outside :func:`run_one` (a lost worker, a pickling
    error)."""
    row = _row_head(spec)
    row["error"] = f"{type(error).__name__}: {error}"
    row["finished_utc"] = _dt.datetime.now(_dt.UTC).isoformat()
    return row


def _row_head(spec: RunSpec) -> dict[str, Any]:
    return {
        "run": spec.hash,
        "point": spec.point,
        "draw": spec.draw,
        "controller": spec.controller,
        RUN_SEED: spec.seed,
        "status": "error",
        "error": "",
        "worker": f"{socket.gethostname()}:{os.getpid()}",
        "recording": "",
        "params": dict(spec.params),
    }


def _simulate(spec: RunSpec, record_dir: str | None) -> dict[str, Any]:
    from wbc.sim.run import prepare, run_metadata, simulate

    scenario = parse_scenario(spec.toml, spec.source)
    setup = prepare(scenario, seed=spec.seed)
    out: dict[str, Any] = {}
    if record_dir is None:
        metrics = simulate(setup, spec.controller)
    else:
        from wbc.logs.recorder import Recorder

        path = Path(record_dir) / f"{spec.hash}.mcap"
        meta = run_metadata(scenario, spec.seed, [spec.controller])
        meta["sweep"] = {"run": spec.hash, "point": str(spec.point), "params": json.dumps(spec.params)}
        # the Recorder writes <hash>.mcap.partial and names it <hash>.mcap when final; a run
        # retried after an error replaces its earlier recording
        rec = Recorder(path, urdf_text=setup.robot.urdf_text or "", metadata=meta, overwrite=True)
        try:
            with rec:
                metrics = simulate(setup, spec.controller, recorder=rec, run_name=spec.controller)
        except BaseException:
            path.unlink(missing_ok=True)  # a failed run leaves no half recording
            rec.partial_path.unlink(missing_ok=True)
            raise
        out["recording"] = str(path)
    for name, _ in METRIC_COLUMNS:
        out[name] = getattr(metrics, name)
    return out
