"""USD node declarations.

The rig and mesh readers and the rig writer (``usd.read_mesh``, ``usd.read_rig``,
``usd.write_rig``) are declared in the mesh domain, which sits above this one.
"""
from __future__ import annotations

from typing import Annotated

from kagura.runner.errors import InputError
from kagura.runner import Param, node
from kagura.runner.types import Stage, Table

#: imported by the registry on the main thread: pxr's first import deadlocks a concurrent
#: extension import on another executor thread (see kagura.runner.nodes._preload)
PRELOAD = ("pxr.Usd",)


@node("usd.validate", version=1, output="report")
def validate(stage: Stage, *, strict: Annotated[bool, Param("fail the node when UsdValidation finds a problem")] = True) -> Table:
    """Run every UsdValidation validator on a stage; a table of the problems found.

    With `strict` (the default) any problem fails the node, so a graph never hands a farm or
    a DCC a stage that does not validate.
    """
    from .stage import validate_stage

    problems = validate_stage(stage.path)
    if problems and strict:
        raise InputError(f"{stage.path}: UsdValidation found {len(problems)} problem(s):\n  " + "\n  ".join(problems))
    return Table(title=f"UsdValidation of {stage.path}", columns=["problem"], rows=[[p] for p in problems],
                 notes="no problems" if not problems else "")
