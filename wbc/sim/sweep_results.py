"""The on-disk table of a sweep folder (``wbc sweep --out DIR``): one Parquet part file per
finished run, written durably, and the combined ``results.parquet``; shared by the sweep that
writes it (:mod:`wbc.studies.sweep`) and the report that reads it (:mod:`wbc.viz.sweep_report`).

A row is a dictionary: the bookkeeping of :data:`RUN_COLUMNS`, the scalar fields of
:class:`wbc.sim.metrics.RunMetrics` (:data:`METRIC_COLUMNS`) and ``params`` (the run's varied
keys and values, a column each in the table).
"""

from __future__ import annotations

import contextlib
import json
import os
from collections.abc import Mapping, Sequence
from dataclasses import fields
from pathlib import Path
from typing import Any

from wbc.exceptions import WbcError
from wbc.sim.metrics import RunMetrics

RESULTS = "results.parquet"
PARTS = "parts"
MANIFEST = "sweep.json"

METRIC_COLUMNS: tuple[tuple[str, str], ...] = tuple(
    (f.name, "int64" if f.type in ("int", int) else "bool" if f.type in ("bool", bool) else "float64")
    for f in fields(RunMetrics)
    if f.name != "driver" and f.type in ("int", "float", "bool", int, float, bool)
)
"""The scalar fields of :class:`wbc.sim.metrics.RunMetrics`, as (column, Arrow type)."""

RUN_COLUMNS: tuple[tuple[str, str], ...] = (
    ("run", "string"),
    ("point", "int64"),
    ("draw", "int64"),
    ("controller", "string"),
    ("seed", "int64"),
    ("status", "string"),
    ("error", "string"),
    ("worker", "string"),
    ("recording", "string"),
    ("finished_utc", "string"),
)
"""Bookkeeping columns of a results row (``status`` is ``"ok"`` or ``"error"``)."""


def _arrow_type(name: str):
    import pyarrow as pa

    return {"string": pa.string(), "int64": pa.int64(), "float64": pa.float64(), "bool": pa.bool_()}[name]


def _param_value(value: Any) -> Any:
    """A varied value as a table cell: scalars as they are, arrays and tables as JSON text."""
    return value if isinstance(value, (int, float, str, bool)) else json.dumps(value)


def rows_to_table(rows: Sequence[Mapping[str, Any]], parameters: Sequence[str]):
    """A ``pyarrow.Table``: the varied parameters, the bookkeeping and the metric columns."""
    import pyarrow as pa

    columns: dict[str, Any] = {}
    for key in parameters:
        columns[key] = pa.array([_param_value(r["params"].get(key)) for r in rows])
    for name, kind in (*RUN_COLUMNS, *METRIC_COLUMNS):
        values = [r.get(name) for r in rows]
        if kind == "float64":
            values = [None if v is None else float(v) for v in values]
        columns[name] = pa.array(values, type=_arrow_type(kind))
    return pa.table(columns)


def write_durably(table, path: Path) -> None:
    """Write a Parquet file so that it is either absent or complete: temporary file, fsync,
    rename, fsync of the folder."""
    import pyarrow.parquet as pq

    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    with open(tmp, "wb") as fh:
        pq.write_table(table, fh)
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, path)
    with contextlib.suppress(OSError):  # not every file system can fsync a folder
        fd = os.open(path.parent, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


def write_part(out_dir: Path, row: Mapping[str, Any]) -> Path:
    """Write one finished run's row as ``parts/<hash>.parquet`` (durably)."""
    import pyarrow as pa

    params = dict(row["params"])
    table = rows_to_table([row], list(params))
    # the parameters and their values as JSON too: a part is read back without the sweep file
    table = table.append_column("params_json", pa.array([json.dumps(params)]))
    path = Path(out_dir) / PARTS / f"{row['run']}.parquet"
    path.parent.mkdir(parents=True, exist_ok=True)
    write_durably(table, path)
    return path


def read_parts(out_dir: Path) -> dict[str, dict[str, Any]]:
    """The finished runs of a sweep folder: hash → row. Unreadable parts are removed (they cannot
    be complete files; their runs are run again)."""
    import pyarrow.parquet as pq

    folder = Path(out_dir) / PARTS
    rows: dict[str, dict[str, Any]] = {}
    if not folder.is_dir():
        return rows
    for path in sorted(folder.glob("*.parquet")):
        try:
            row = pq.ParquetFile(path).read().to_pylist()[0]  # lighter than read_table per file
        except Exception:  # noqa: BLE001 - a damaged file of any kind is run again
            path.unlink(missing_ok=True)
            continue
        row["params"] = json.loads(row.pop("params_json", "{}"))
        rows[row["run"]] = row
    for tmp in folder.glob(".*.tmp"):  # left by a process killed while writing
        tmp.unlink(missing_ok=True)
    return rows


def read_results(out_dir: str | os.PathLike):
    """The results of a sweep folder as a ``pyarrow.Table``: rebuilt from the part files when the
    folder has them (so it holds every finished run, even of a sweep that was killed), else
    ``results.parquet``.

    Raises:
        WbcError: not a sweep folder.
    """
    import pyarrow.parquet as pq

    out = Path(out_dir)
    manifest = out / MANIFEST
    if manifest.is_file() and (out / PARTS).is_dir():
        info = json.loads(manifest.read_text())
        done = read_parts(out)
        rows = [
            {**done[r["run"]], "point": r["point"], "draw": r["draw"], "params": r["params"]}
            for r in info["runs"]
            if r["run"] in done
        ]
        return rows_to_table(rows, info["parameters"])
    if (out / RESULTS).is_file():
        return pq.read_table(out / RESULTS)
    raise WbcError(f"{str(out)!r} is not a sweep folder (no {MANIFEST} with {PARTS}/, no {RESULTS})")


def read_manifest(out_dir: str | os.PathLike) -> dict[str, Any]:
    """The ``sweep.json`` of a sweep folder (name, scenario, controllers, grid and random keys,
    runs)."""
    path = Path(out_dir) / MANIFEST
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise WbcError(f"cannot read the sweep manifest {str(path)!r}: {exc}") from None
