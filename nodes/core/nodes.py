"""General-purpose nodes."""
from __future__ import annotations

import json
from typing import Annotated

from kagura.runner import OutputFile, Param, atomic_path, node
from kagura.runner.types import File, Table


@node("core.number", version=1, output="value")
def number(*, value: Annotated[float, Param("the number to emit")] = 0.0) -> float:
    """Emit a number (a graph parameter made into a port)."""
    return float(value)


@node("core.sum", version=1, output="value")
def total(values: list[float], *, scale: Annotated[float, Param("factor applied to the sum")] = 1.0) -> float:
    """Sum a list of numbers, times `scale`."""
    return float(sum(values)) * scale


@node("core.write_table", version=1, output="file")
def write_table(table: Table, *, path: Annotated[str, OutputFile("JSON file to write")]) -> File:
    """Print a table and write it as JSON (columns, rows and one record per row)."""
    print(table.to_text())
    with atomic_path(path) as tmp:
        tmp.write_text(json.dumps({"title": table.title, "columns": table.columns, "rows": table.rows,
                                   "records": table.to_records(), "notes": table.notes}, indent=1))
    return File(path)
