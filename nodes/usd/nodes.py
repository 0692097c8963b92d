"""USD node declarations.

The rig/mesh readers and the rig writer live in `rig.py` (Character Transfer's I/O); they are
registered here so the registry's one import per domain finds them.
"""
from __future__ import annotations

import importlib.util
from typing import Annotated

from kagura.nodes.errors import InputError
from kagura.runner import Param, node
from kagura.runner.types import Stage, Table

if importlib.util.find_spec(f"{__package__}.rig") is not None:
    importlib.import_module(f"{__package__}.rig")   # registers usd.read_* / usd.write_rig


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
