"""Package list for setuptools: the top-level folders of the design card map into `kagura.*`.

pyproject.toml holds everything else; this file only walks the folders so that a new domain
subpackage (nodes/<domain>/) is packaged without anyone editing a list. Data folders without
an ``__init__.py`` (graphs/controllers, nodes/view/static) are packages too, namespace ones:
setuptools imports them as such and warns when a folder it would install is not listed, so
every folder is, and pyproject's package-data names each one's files.
"""
from setuptools import find_namespace_packages, setup

ROOTS = {"kagura": "kagura", "kagura.runner": "runner", "kagura.nodes": "nodes",
         "kagura.usd_schemas": "usd_schemas", "kagura.graphs": "graphs"}


def _package_dirs() -> dict[str, str]:
    found = {}
    for name, folder in ROOTS.items():
        found[name] = folder
        for sub in find_namespace_packages(where=folder, exclude=["__pycache__", "*.__pycache__"]):
            found[f"{name}.{sub}"] = f"{folder}/{sub.replace('.', '/')}"
    return found


setup(packages=sorted(_package_dirs()), package_dir=_package_dirs())
