"""kagura's codeless USD schemas (KaguraProvenanceAPI, KaguraMusicAPI, KaguraRegionsAPI).

plugInfo.json and generatedSchema.usda in this folder register them with USD. kagura registers
them itself whenever it reads or writes a stage; any other USD process (usdview, a DCC's
Python, a plain ``python -c``) sees them when this folder is on ``PXR_PLUGINPATH_NAME``:
``eval "$(kagura env)"`` sets it. Without it, USD silently leaves them out of
``GetAppliedSchemas()`` and their attributes lose their types and defaults.
"""
from pathlib import Path

__all__ = ["plugin_path"]


def plugin_path() -> str:
    """The folder to put on PXR_PLUGINPATH_NAME."""
    return str(Path(__file__).resolve().parent)
