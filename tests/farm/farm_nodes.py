"""Node types for the farm tests and benchmark (loaded in workers with KAGURA_PLUGINS=tests.farm.farm_nodes).

Every run of `farmtest.train` and `farmtest.predict` leaves marker files in
``$KAGURA_FARMTEST_MARKERS`` (when set): ``<cache key>.<pid>.start`` when it begins and
``.end`` when it returns, so a test can see which process ran what, that a shared node ran
once, and which task a killed worker was in the middle of.
"""
from __future__ import annotations

import json
import os
import time
from pathlib import Path
from typing import Annotated

import numpy as np

from kagura.runner.errors import InputError
from kagura.runner import InputFile, OutputFile, Param, atomic_path, node, provenance
from kagura.runner.types import File
from kagura.nodes.core.types import Model


def _mark(what: str):
    folder = os.environ.get("KAGURA_FARMTEST_MARKERS")
    if folder:
        Path(folder, f"{provenance()['cache_key']}.{os.getpid()}.{what}").write_text(provenance()["node"])


@node("farmtest.train", version=1)
def train(*, seed: Annotated[int, Param("random seed")] = 0,
          work_s: Annotated[float, Param("seconds to spend", ge=0)] = 0.0) -> Model:
    """A stand-in for an expensive shared node (a model every instance uses)."""
    _mark("start")
    time.sleep(work_s)
    w = np.random.default_rng(seed).normal(size=16)
    _mark("end")
    return Model(kind="farmtest", config={"seed": seed}, arrays={"w": w})


@node("farmtest.read_value", version=1, output="value")
def read_value(*, path: Annotated[str, InputFile("text file holding one number")]) -> float:
    """Read one number from a text file (the per-instance input of the farm tests)."""
    text = Path(path).read_text().strip()
    try:
        return float(text)
    except ValueError:
        raise InputError(f"{path}:1: expected one number, got {text[:40]!r}") from None


@node("farmtest.predict", version=1, output="value")
def predict(model: Model, x: float, *, sleep_s: Annotated[float, Param("seconds to spend", ge=0)] = 0.0) -> float:
    """A per-instance node: a number from the shared model and the instance's input."""
    _mark("start")
    time.sleep(sleep_s)
    value = float(np.tanh(model.arrays["w"] * x).sum())
    _mark("end")
    return value


@node("farmtest.write", version=1, output="file")
def write(value: float, *, path: Annotated[str, OutputFile("JSON file to write")]) -> File:
    """Write the instance's result as JSON."""
    with atomic_path(path) as tmp:
        tmp.write_text(json.dumps({"value": value}))
    return File(path)


@node("farmtest.burn", version=1, output="value")
def burn(*, seed: Annotated[int, Param("varies the work so every instance is its own task")] = 0,
         n: Annotated[int, Param("loop iterations", ge=1)] = 2_000_000) -> float:
    """CPU-bound pure Python (holds the GIL): what one worker process per core is for."""
    acc = float(seed)
    for i in range(n):
        acc = (acc * 1.0000001 + i) % 1000.0
    return acc


@node("farmtest.volatile", version=1, output="value", cache=False)
def volatile(x: float, *, offset: Annotated[float, Param("added to x")] = 1.0) -> float:
    """An uncached node: its value travels through dask, not the cache."""
    return x + offset


@node("farmtest.crash_if", version=1, output="value")
def crash_if(x: float, *, crash: Annotated[bool, Param("SIGKILL the process running this node")] = False,
             sleep_s: Annotated[float, Param("seconds to spend first", ge=0)] = 0.0) -> float:
    """Kill its own worker process when `crash` is set (a stand-in for the OOM killer)."""
    _mark("start")
    time.sleep(sleep_s)
    if crash:
        os.kill(os.getpid(), 9)
    _mark("end")
    return 2 * x
