"""Line-numbered checks of a scenario's TOML: every error names the dotted key and its line.

:class:`ScenarioChecker` checks tables against a schema (key → expected type: unknown keys and
wrong types are errors), arrays of numbers, positive numbers in a range, and arrays of tables
(``[[contacts]]``, ``[[tasks]]``: :meth:`ScenarioChecker.entries`, the one parser of their keys and
types). The line of a key is found in the text (``tomllib`` keeps no positions): in a
``[table]``, in an inline ``table = { ... }``, or in the i-th ``[[array]]`` table.
:mod:`wbc.sim.scenario` parses the scenario with it; :mod:`wbc.sim.wholebody_spec` its
``[[tasks]]`` and ``[wholebody]``.
"""

from __future__ import annotations

import re
from collections.abc import Callable, Iterator
from typing import Any

from wbc.exceptions import ScenarioError

EntryError = Callable[[str | None, str], ScenarioError]
"""``error(key, message)`` of one ``[[array]]`` entry: a ScenarioError naming ``array[i].key`` (the
entry itself when key is None) and its line."""

_TABLE_TYPE_NAMES = {list: "array", dict: "table"}
"""Type names in the errors of :meth:`ScenarioChecker.table` (others: the Python name)."""

_ENTRY_TYPE_NAMES = {
    str: "string",
    float: "number",
    int: "integer",
    bool: "boolean",
    list: "array",
    dict: "table",
}
"""Type names in the errors of :meth:`ScenarioChecker.entries`."""


def line_of(text: str, table: str, key: str) -> int | None:
    """1-based line of ``key`` inside ``[table]`` (or top level when table is "")."""
    current = ""
    pattern = re.compile(rf"^\s*{re.escape(key)}\s*=")
    inline = re.compile(rf"^\s*{re.escape(table.split('.')[-1])}\s*=\s*\{{.*\b{re.escape(key)}\s*=")
    for n, line in enumerate(text.splitlines(), start=1):
        header = re.match(r"^\s*\[([^\]]+)\]", line)
        if header:
            current = header.group(1).strip()
            continue
        if current == table and pattern.match(line):
            return n
        if table and inline.match(line):
            return n
    return None


def array_line(text: str, array: str, index: int, key: str | None = None) -> int | None:
    """1-based line of ``key`` in the ``index``-th ``[[array]]`` table (of its header when ``key``
    is None or absent there; of the ``array = [...]`` line for an inline array)."""
    header = re.compile(rf"^\s*\[\[\s*{re.escape(array)}\s*\]\]")
    other = re.compile(r"^\s*\[")
    pattern = re.compile(rf"^\s*{re.escape(key)}\s*=") if key else None
    seen, start = -1, None
    for n, line in enumerate(text.splitlines(), start=1):
        if header.match(line):
            seen += 1
            if seen == index:
                start = n
            elif seen > index:
                break
            continue
        if other.match(line):
            if start is not None:
                break
            continue
        if start is not None and pattern is not None and pattern.match(line):
            return n
    if start is not None:
        return start
    return line_of(text, "", array)


def contact_line(text: str, index: int, key: str | None = None) -> int | None:
    """1-based line of ``key`` in the ``index``-th ``[[contacts]]`` table (:func:`array_line`)."""
    return array_line(text, "contacts", index, key)


def _type_ok(value: Any, types: tuple[type, ...]) -> bool:
    """``value`` is of one of ``types``: a bool is not a number, an integer is a float."""
    return any(
        (isinstance(value, t) and not (t in (int, float) and isinstance(value, bool)))
        or (t is float and isinstance(value, int) and not isinstance(value, bool))
        for t in types
    )


def _types(expected: type | tuple[type, ...]) -> tuple[type, ...]:
    return expected if isinstance(expected, tuple) else (expected,)


class ScenarioChecker:
    """Checks of one scenario file's values, raising :class:`~wbc.exceptions.ScenarioError` with the
    file (``path``), the dotted key and its line in ``text``."""

    def __init__(self, text: str, path: str):
        self.text = text
        self.path = path

    def error(self, table: str, key: str, message: str) -> ScenarioError:
        """The error of ``key`` in ``[table]`` (top level when table is "")."""
        dotted = f"{table}.{key}" if table else key
        line = line_of(self.text, table, key)
        if line is None and table:
            line = line_of(self.text, table.rsplit(".", 1)[0] if "." in table else "", table)
        return ScenarioError(f"{dotted}: {message}", path=self.path, key=dotted, line=line)

    def table(self, data: dict, schema: dict, table: str) -> dict:
        """``data`` (the table ``[table]``) after checking its keys and their types against
        ``schema`` (key → type or tuple of types)."""
        for key, value in data.items():
            if key not in schema:
                valid = ", ".join(sorted(schema))
                where = f" of [{table}]" if table else ""
                raise self.error(table, key, f"unknown key; valid keys{where}: {valid}")
            types = _types(schema[key])
            if not _type_ok(value, types):
                names = " or ".join(_TABLE_TYPE_NAMES.get(t, t.__name__) for t in types)
                raise self.error(table, key, f"must be a {names}, got {type(value).__name__} {value!r}")
        return data

    def entry_error(self, array: str, index: int, key: str | None, message: str) -> ScenarioError:
        """The error of ``key`` (the entry itself when None) in the ``index``-th ``[[array]]``."""
        table = f"{array}[{index}]"
        dotted = f"{table}.{key}" if key else table
        line = array_line(self.text, array, index, key)
        return ScenarioError(f"{dotted}: {message}", path=self.path, key=dotted, line=line)

    def entries(self, array: str, value: list, schema: dict) -> Iterator[tuple[int, dict, EntryError]]:
        """(index, entry, error) of every table of the array of tables ``[[array]]`` (``value``,
        as parsed), after checking that it is a table and its keys and their types against
        ``schema``; ``error(key, message)`` makes the entry's errors for the caller's own checks."""
        for index, entry in enumerate(value):

            def error(key: str | None, message: str, index: int = index) -> ScenarioError:
                return self.entry_error(array, index, key, message)

            if not isinstance(entry, dict):
                raise error(
                    None,
                    f"must be a table (write [[{array}]] entries), got {type(entry).__name__} {entry!r}",
                )
            for key, item in entry.items():
                if key not in schema:
                    raise error(key, f"unknown key; valid keys of [[{array}]]: {', '.join(sorted(schema))}")
                types = _types(schema[key])
                if not _type_ok(item, types):
                    names = " or ".join(_ENTRY_TYPE_NAMES.get(t, t.__name__) for t in types)
                    raise error(key, f"must be a {names}, got {type(item).__name__} {item!r}")
            yield index, entry, error

    def numbers(self, value: list, table: str, key: str, length: int | None = None) -> tuple[float, ...]:
        """An array of finite numbers (of ``length`` when given), as floats."""
        if not all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in value):
            raise self.error(table, key, f"must be an array of numbers, got {value!r}")
        if length is not None and len(value) != length:
            raise self.error(table, key, f"must have {length} numbers, got {len(value)}")
        out = tuple(float(x) for x in value)
        if not all(abs(x) < float("inf") and x == x for x in out):
            raise self.error(table, key, "must be finite")
        return out

    def positive(self, value: float, table: str, key: str, *, allow_zero=False, upper=None) -> float:
        """A finite number > 0 (>= 0 with ``allow_zero``), at most ``upper`` when given."""
        value = float(value)
        bad = not (value >= 0 if allow_zero else value > 0) or value != value or value == float("inf")
        if upper is not None and value > upper:
            bad = True
        if bad:
            rng = f"{'>= 0' if allow_zero else '> 0'}" + (f" and <= {upper}" if upper is not None else "")
            raise self.error(table, key, f"must be a finite number {rng}, got {value}")
        return value
