"""The wheel: built without a warning, with every data file kagura reads at run time.

Built from a copy of the sources (a build writes build/ and *.egg-info beside setup.py, and
the working tree is shared) with the environment's setuptools (no build isolation: nothing is
downloaded). About 5 s.
"""
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
SOURCES = ["kagura", "runner", "nodes", "usd_schemas", "graphs", "setup.py", "pyproject.toml", "README.md", "LICENSE"]

# what kagura opens by path at run time, relative to the installed package
DATA = ["kagura/graphs/performer.yaml", "kagura/graphs/hello.yaml", "kagura/graphs/dance_tempi.csv",
        "kagura/graphs/controllers/ddj.yaml", "kagura/nodes/view/static/index.html",
        "kagura/nodes/view/static/view.js", "kagura/nodes/view/static/view.css",
        "kagura/usd_schemas/plugInfo.json", "kagura/usd_schemas/generatedSchema.usda",
        "kagura/nodes/shot/kagura_shot/__init__.py", "kagura/nodes/shot/kagura_shot/shotinfo.py",
        "kagura/nodes/shot/kagura_shot/blender_manifest.toml"]


def test_the_wheel_builds_without_warnings_and_holds_the_data(tmp_path):
    src = tmp_path / "src"
    skip = shutil.ignore_patterns("__pycache__", "*.pyc", "*.egg-info", "build")
    for name in SOURCES:
        p = REPO / name
        if p.is_dir():
            shutil.copytree(p, src / name, ignore=skip)
        else:
            shutil.copy2(p, src / name)
    proc = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-w",
                           str(tmp_path / "whl"), str(src)], capture_output=True, text=True, timeout=120)
    out = proc.stdout + proc.stderr
    assert proc.returncode == 0, out
    assert "warn" not in out.lower(), out
    wheel, = (tmp_path / "whl").glob("kagura-*.whl")
    names = set(zipfile.ZipFile(wheel).namelist())
    assert not [d for d in DATA if d not in names], sorted(n for n in names if not n.endswith(".py"))
    # every graph and every view file of the sources, not only the ones named above
    # (vendor/build.sh rebuilds the vendored three.js from npm: a tool of the source tree only)
    for folder, pattern in (("graphs", "**/*.yaml"), ("nodes/view/static", "**/*")):
        for f in (REPO / folder).glob(pattern):
            rel = f.relative_to(REPO)
            if f.is_file() and f.suffix != ".sh":
                assert f"kagura/{rel}" in names, rel
    assert any(n.endswith(".dist-info/licenses/LICENSE") for n in names)
