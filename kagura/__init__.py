"""kagura: a node-based, USD-centric pipeline for musical character animation.

The Python API mirrors the CLI::

    import kagura
    graph = kagura.load("graphs/character_transfer.yaml", params={"target": "face.usda"})
    result = kagura.run(graph, out="out", jobs=2)
    rig = result["ct.rig"]

"""
__version__ = "0.1.0"

from kagura.runner.api import load, run, validate, Result  # noqa: E402
from kagura.runner.errors import GraphError, KaguraError  # noqa: E402

__all__ = ["load", "run", "validate", "Result", "GraphError", "KaguraError", "__version__"]
