"""Package list for setuptools: the top-level folders of the design card map into `kagura.*`.

pyproject.toml holds everything else; this file only walks the folders so that a new domain
subpackage (nodes/<domain>/) is packaged without anyone editing a list.
"""
from pathlib import Path

from setuptools import setup

ROOTS = {"kagura": "kagura", "kagura.runner": "runner", "kagura.nodes": "nodes",
         "kagura.usd_schemas": "usd_schemas", "kagura.graphs": "graphs"}


def _packages():
    found = []
    for name, folder in ROOTS.items():
        base = Path(folder)
        for init in sorted(base.rglob("__init__.py")):
            rel = init.parent.relative_to(base).parts
            if "__pycache__" not in rel:
                found.append(".".join((name, *rel)))
    return found


setup(packages=_packages(), package_dir={**ROOTS, **{
    ".".join((name, *p.relative_to(folder).parts)): str(p)
    for name, folder in ROOTS.items() for p in Path(folder).rglob("*")
    if p.is_dir() and (p / "__init__.py").exists() and "__pycache__" not in p.parts}})
