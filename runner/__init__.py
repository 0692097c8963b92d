"""kagura's graph engine: node declaration, port types, YAML graphs, cache and executors.

This package knows nothing of any domain. Node packages import only what is exported here,
`kagura.runner.types` and `kagura.runner.yamlines` (the YAML-with-lines reader; imported by
that full name, so a node's cache key covers it).
"""
from .errors import Diagnostic, GraphError, InputError, KaguraError
from .io import atomic_path
from .live import LiveEvent, StopLive, loop_time
from .nodes import InputDir, InputFile, OutputFile, Param, node
from .progress import note, progress, provenance
from .types import port_type

__all__ = ["node", "Param", "InputFile", "InputDir", "OutputFile", "port_type", "progress", "note", "provenance", "atomic_path",
           "KaguraError", "GraphError", "InputError", "Diagnostic",
           "LiveEvent", "StopLive", "loop_time"]
