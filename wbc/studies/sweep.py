"""Sweeps: many closed-loop runs of one scenario with varied parameters, run on Dask, collected in
one Parquet table.

The sweep file and its runs are :mod:`wbc.studies.sweep_file` (format, validation, run identity),
one run on a worker is :mod:`wbc.studies.sweep_worker`, the table on disk is
:mod:`wbc.sim.sweep_results`; this module runs a sweep, and every public name of the four is
importable from here.

A sweep writes one small Parquet part file per finished run (atomically: temporary file, fsync,
rename), so that the same sweep on the same folder skips what is done, whatever stopped the
previous attempt (Ctrl-C, SIGKILL, a lost machine); ``results.parquet`` is rebuilt from the parts
at the end, and on every resume. A run that fails (a parameter out of range, a diverging
simulation) is a row with its error, never the end of the sweep.

The runs are Dask tasks (one per run, results gathered as they finish) on a ``LocalCluster`` with
one single-threaded worker process per core, or on an existing cluster given its scheduler's
address. Layout and usage: ``docs/sweeps.md``.
"""

from __future__ import annotations

import contextlib
import json
import os
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from wbc.exceptions import WbcError
from wbc.sim.sweep_results import (
    MANIFEST,
    METRIC_COLUMNS,
    PARTS,
    RESULTS,
    RUN_COLUMNS,
    read_manifest,
    read_parts,
    read_results,
    rows_to_table,
    write_durably,
    write_part,
)
from wbc.studies.sweep_file import (
    DISTRIBUTIONS,
    MAX_RUNS,
    RUN_SEED,
    SWEEPS_DIR,
    RandomDraw,
    RunSpec,
    Sweep,
    list_sweeps,
    load_sweep,
    parse_sweep,
    robot_digest,
    run_hash,
)
from wbc.studies.sweep_worker import failed_row, run_one, warm_up

RUNS = "runs"
SCENARIOS = "scenarios"

__all__ = [
    "DISTRIBUTIONS",
    "MANIFEST",
    "MAX_RUNS",
    "METRIC_COLUMNS",
    "PARTS",
    "RESULTS",
    "RUNS",
    "RUN_COLUMNS",
    "RUN_SEED",
    "SCENARIOS",
    "SWEEPS_DIR",
    "RandomDraw",
    "RunSpec",
    "Sweep",
    "SweepResult",
    "combine",
    "dask_client",
    "default_workers",
    "list_sweeps",
    "load_sweep",
    "parse_sweep",
    "read_manifest",
    "read_parts",
    "read_results",
    "robot_digest",
    "rows_to_table",
    "run_hash",
    "run_one",
    "run_sweep",
    "write_manifest",
    "write_part",
]

# ---------------------------------------------------------------- results on disk


def combine(out_dir: Path, runs: Sequence[RunSpec], parameters: Sequence[str]) -> tuple[Path, list[dict]]:
    """Rebuild ``results.parquet`` from the part files of ``runs`` (in run order); returns its path
    and the rows."""
    done = read_parts(out_dir)
    # the point, draw and values of the current sweep: a part written by an earlier, smaller grid
    # is the same run, at another index
    specs = {r.hash: r for r in reversed(runs)}
    rows = [
        {**done[h], "point": r.point, "draw": r.draw, "params": dict(r.params)}
        for h, r in ((h, specs[h]) for h in dict.fromkeys(r.hash for r in runs))
        if h in done
    ]
    path = Path(out_dir) / RESULTS
    write_durably(rows_to_table(rows, parameters), path)
    return path, rows


# ---------------------------------------------------------------- running on Dask


@dataclass
class SweepResult:
    """What a sweep did.

    Attributes:
        results: the combined table's path.
        runs: runs in the sweep; skipped: already finished (resume); ran: run now;
            failed: rows with ``status = "error"`` in the table; rows: rows in the table.
        seconds: wall time of the runs (cluster start excluded), s; startup: cluster start, s.
        workers: Dask workers used.
        interrupted: stopped by Ctrl-C (the table holds what finished).
    """

    results: Path
    runs: int
    skipped: int
    ran: int
    failed: int
    rows: int
    seconds: float
    startup: float
    workers: int
    interrupted: bool = False

    @property
    def runs_per_second(self) -> float:
        """Runs finished per second of wall time (cluster start excluded)."""
        return self.ran / self.seconds if self.seconds > 0 else float("nan")


def default_workers() -> int:
    """One worker per core available to this process."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not on Linux
        return max(1, os.cpu_count() or 1)


@contextlib.contextmanager
def dask_client(workers: int | None = None, scheduler: str | None = None) -> Iterator[Any]:
    """A ``distributed.Client``: on an existing cluster (``scheduler``, e.g. ``tcp://host:8786``,
    or a scheduler file's path), else on a ``LocalCluster`` of ``workers`` single-threaded
    worker processes (default: one per core).

    Raises:
        WbcError: the scheduler cannot be reached (the message says where it looked).
    """
    import logging

    from distributed import Client, LocalCluster

    if scheduler is not None:
        try:
            if os.path.isfile(scheduler):
                client = Client(scheduler_file=scheduler, timeout="30s")
            else:
                client = Client(scheduler, timeout="30s")
        except (OSError, TimeoutError) as exc:
            raise WbcError(
                f"cannot reach the Dask scheduler at {scheduler!r} ({exc}); start one with "
                "`dask scheduler` and workers with `dask worker ADDRESS` (docs/sweeps.md)"
            ) from None
        try:
            yield client
        finally:
            client.close()
        return
    n = default_workers() if workers is None else int(workers)
    if n < 1:
        raise WbcError(f"workers must be >= 1, got {workers}")
    cluster = LocalCluster(
        n_workers=n,
        threads_per_worker=1,
        processes=True,
        dashboard_address=None,
        # a worker's errors reach the sweep as failed tasks (rows); its log lines would only be
        # noise on the terminal (e.g. a heartbeat cut short while the cluster closes)
        silence_logs=logging.CRITICAL,
        env={"OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"},
    )
    try:
        client = Client(cluster)
        # Ctrl-C in a terminal reaches the whole process group: the sweep process stops the
        # cluster; its workers need not (they would print a traceback each)
        with contextlib.suppress(Exception):
            client.run(_ignore_sigint)
        try:
            yield client
        finally:
            client.close()
    finally:
        cluster.close()


def write_manifest(sweep: Sweep, runs: Sequence[RunSpec], out_dir: Path) -> None:
    """Write ``sweep.json`` (the sweep's keys and every run's hash, point, controller and
    parameters) and a copy of the sweep file into ``out_dir``."""
    manifest = {
        "name": sweep.name,
        "description": sweep.description,
        "scenario": sweep.scenario,
        "controllers": list(sweep.controllers),
        "grid": list(sweep.grid),
        "random": [r.key for r in sweep.random],
        "parameters": sweep.parameters,
        "runs": [
            {"run": r.hash, "point": r.point, "draw": r.draw, "controller": r.controller, "params": r.params}
            for r in runs
        ],
    }
    text = json.dumps(manifest, indent=1, default=str)
    tmp = out_dir / f".{MANIFEST}.tmp"
    tmp.write_text(text)
    os.replace(tmp, out_dir / MANIFEST)
    (out_dir / "sweep.toml").write_text(sweep.text)


def run_sweep(
    sweep: Sweep,
    out_dir: str | os.PathLike,
    *,
    workers: int | None = None,
    scheduler: str | None = None,
    client: Any = None,
    record: bool = False,
    retry_errors: bool = False,
    progress: Callable[[int, int, Mapping[str, Any] | None], None] | None = None,
) -> SweepResult:
    """Run every unfinished run of ``sweep`` on Dask into ``out_dir`` and rebuild the table.

    Args:
        workers: LocalCluster size (default: one per core); ignored with ``scheduler``/``client``.
        scheduler: address (``tcp://HOST:PORT``) or scheduler file of an existing cluster.
        client: an existing ``distributed.Client`` to use (not closed).
        record: write each run's MCAP to ``out_dir/runs/<hash>.mcap`` (the workers write it: on a
            cluster, ``out_dir`` must be on a file system they share).
        retry_errors: run again the runs whose row has ``status = "error"``.
        progress: called with (finished, total, row or None) as runs finish.

    Ctrl-C stops the sweep: pending tasks are cancelled, the table is rebuilt from what finished,
    and the KeyboardInterrupt propagates (``SweepResult`` is then not returned).

    Raises:
        WbcError: the output folder cannot be written, or the scheduler cannot be reached.
    """
    out = Path(out_dir)
    try:
        (out / PARTS).mkdir(parents=True, exist_ok=True)
        if record:
            (out / RUNS).mkdir(exist_ok=True)
    except OSError as exc:
        raise WbcError(f"cannot create the sweep folder {str(out)!r}: {exc}") from None
    runs = list({r.hash: r for r in sweep.runs()}.values())  # a point repeated is one run
    write_manifest(sweep, runs, out)
    # each resolved scenario as a file: the errors' line numbers refer to it
    (out / SCENARIOS).mkdir(exist_ok=True)
    for i, r in enumerate(runs):
        path = out / SCENARIOS / f"{r.hash}.toml"
        if not path.is_file():
            path.write_text(r.toml)
        runs[i] = replace(r, source=str(path.resolve()))
    done = read_parts(out)
    if retry_errors:
        done = {h: r for h, r in done.items() if r.get("status") == "ok"}
    unique = todo = [r for r in runs if r.hash not in done]
    total, finished = len(runs), len(runs) - len(todo)
    if progress is not None:
        progress(finished, total, None)
    record_dir = str((out / RUNS).resolve()) if record else None
    started = time.perf_counter()
    startup = 0.0
    n_workers = 0
    interrupted = False
    ran = 0
    try:
        if unique:
            with contextlib.ExitStack() as stack:
                if client is None:
                    client = stack.enter_context(dask_client(workers, scheduler))
                n_workers = len(client.scheduler_info(n_workers=-1).get("workers", {}))
                with contextlib.suppress(Exception):  # a worker that cannot import fails its runs
                    client.run(warm_up)  # the imports, counted in the start-up and not the runs
                startup = time.perf_counter() - started
                started = time.perf_counter()
                ran = _gather(
                    client,
                    unique,
                    record_dir,
                    out,
                    progress,
                    finished,
                    total,
                    lambda: combine(out, runs, sweep.parameters),
                )
    except KeyboardInterrupt:
        interrupted = True
        raise
    finally:
        seconds = time.perf_counter() - started
        path, rows = combine(out, runs, sweep.parameters)
    failed = sum(1 for r in rows if r.get("status") != "ok")
    return SweepResult(
        results=path,
        runs=total,
        skipped=total - len(todo),
        ran=ran,
        failed=failed,
        rows=len(rows),
        seconds=seconds,
        startup=startup,
        workers=n_workers,
        interrupted=interrupted,
    )


REBUILD_EVERY = 10.0
"""While a sweep runs, ``results.parquet`` is rebuilt from the parts at most this often, s (and
never taking more than a tenth of the time): a killed sweep leaves a recent table as well as the
complete parts."""


def _gather(client, unique, record_dir, out, progress, finished, total, rebuild) -> int:
    from distributed import as_completed

    futures = {
        client.submit(run_one, spec, record_dir, key=f"wbc-run-{spec.hash}", pure=False): spec
        for spec in unique
    }
    ran = 0
    last, cost = time.perf_counter(), 0.0
    try:
        for future in as_completed(futures):
            spec = futures[future]
            try:
                row = future.result()
            except Exception as exc:  # the task itself failed: a lost worker, a pickling error
                row = failed_row(spec, exc)
            write_part(out, row)
            ran += 1
            finished += 1
            if progress is not None:
                progress(finished, total, row)
            future.release()
            now = time.perf_counter()
            if now - last > max(REBUILD_EVERY, 10 * cost):
                rebuild()
                cost, last = time.perf_counter() - now, time.perf_counter()
    except BaseException:
        client.cancel(list(futures))
        raise
    return ran


def _ignore_sigint() -> None:
    """Ignore SIGINT in a local worker process (run there by the client)."""
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)
