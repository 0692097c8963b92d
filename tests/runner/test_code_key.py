"""A node's code key covers the modules it runs, read as syntax trees (runner/nodes.py).

The unit tests build small packages in tmp_path and digest them without importing them; the end
to end test copies kagura itself into tmp_path, runs a small Character Transfer graph in a
subprocess on that copy, edits the copy and checks what reruns.
"""
import ast
import json
import os
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

import kagura.runner.nodes as N

REPO = Path(__file__).resolve().parents[2]


def write(path: Path, text: str):
    path.parent.mkdir(parents=True, exist_ok=True)
    before = path.stat().st_mtime_ns if path.exists() else 0
    path.write_text(textwrap.dedent(text).lstrip())
    # the per-file memo is keyed on (size, mtime_ns): a rewrite within one clock tick must still
    # be seen, as a real edit seconds later is
    st = path.stat()
    os.utime(path, ns=(st.st_atime_ns, max(st.st_mtime_ns, before + 1_000_000)))


@pytest.fixture
def studio(tmp_path, monkeypatch):
    """A package `keypkg` (never imported): nodes -> algo.top -> algo.helper, two levels down;
    algo.unused imported by nobody; algo/__init__ imported by name only by `side`."""
    pkg = tmp_path / "keypkg"
    write(pkg / "__init__.py", "")
    write(pkg / "nodes.py", '''
        """Node module."""
        from kagura.runner import node
        from kagura.runner.errors import InputError
        from .algo import top

        def run(x):
            from . import side          # a function-level import of a sibling module
            return top.twice(x) + side.VALUE
    ''')
    write(pkg / "side.py", '''
        import keypkg.algo.deep.leaf
        from keypkg.algo import not_a_module_name
        VALUE = 1
    ''')
    write(pkg / "algo" / "__init__.py", "not_a_module_name = 3\n")
    write(pkg / "algo" / "top.py", '''
        from . import helper

        def twice(x):
            return helper.scale(x) * 2
    ''')
    write(pkg / "algo" / "helper.py", '''
        def scale(x):
            """Scale x."""
            return 3 * x
    ''')
    write(pkg / "algo" / "unused.py", "def scale(x):\n    return 5 * x\n")
    write(pkg / "algo" / "deep" / "__init__.py", "")
    write(pkg / "algo" / "deep" / "leaf.py", "import os\nos.environ['KEYPKG_LEAF_IMPORTED'] = '1'\nfrom ... import side\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.delenv("KEYPKG_LEAF_IMPORTED", raising=False)
    monkeypatch.setattr(N, "_CLOSURES", {})
    yield pkg
    for name in [m for m in sys.modules if m.split(".")[0] == "keypkg"]:
        del sys.modules[name]


def digest(module="keypkg.nodes"):
    N._CLOSURES.clear()
    return N._closure_digest(module)


def test_the_closure_follows_modules_not_packages_and_never_imports(studio):
    names = set(N._module_closure("keypkg.nodes"))
    # `from .algo import top` is the module top (not algo/__init__); `from keypkg.algo import
    # not_a_module_name` is the package's __init__; `import keypkg.algo.deep.leaf` is the leaf, whose
    # `from ... import side` leads back (a cycle, followed once); the engine is not followed
    assert names == {"keypkg.nodes", "keypkg.algo.top", "keypkg.algo.helper", "keypkg.side",
                     "keypkg.algo", "keypkg.algo.deep.leaf"}
    assert "KEYPKG_LEAF_IMPORTED" not in os.environ, "reading the closure must not import modules"
    assert not any(m.startswith("keypkg") for m in sys.modules)
    assert {p.name for p in N.source_closure("keypkg.nodes")} == {"nodes.py", "top.py", "helper.py", "side.py",
                                                                  "__init__.py", "leaf.py"}


def test_a_changed_helper_two_imports_down_changes_the_key(studio):
    before = digest()
    write(studio / "algo" / "helper.py", '''
        def scale(x):
            """Scale x."""
            return 4 * x
    ''')
    assert digest() != before


def test_a_module_nobody_imports_is_not_in_the_key(studio):
    before = digest()
    write(studio / "algo" / "unused.py", "def scale(x):\n    return 7 * x + 1\n")
    write(studio / "__init__.py", "import json\n")     # the top package: not imported by name either
    assert digest() == before


def test_comments_docstrings_and_blank_lines_leave_the_key_and_code_changes_it(studio):
    before = digest()
    write(studio / "algo" / "helper.py", '''
        # helpers of the studio


        def scale(x):
            """Scale x by three (the seed's eq. 3.1).

            A longer docstring now."""
            "a bare string statement, as good as a comment"
            return 3 * x    # three, as the paper says
    ''')
    write(studio / "nodes.py", '''
        """Node module, with a new module docstring."""
        from kagura.runner import node
        from kagura.runner.errors import InputError
        from .algo import top


        def run(x):
            # edited comment
            from . import side          # a function-level import of a sibling module
            return top.twice(x) + side.VALUE
    ''')
    assert digest() == before
    write(studio / "algo" / "helper.py", '''
        def scale(x):
            """Scale x."""
            return 3 * x + 0
    ''')
    assert digest() != before


def test_the_engine_is_left_out_but_for_the_modules_named_in_code_key_modules(studio, monkeypatch):
    assert not any(m.startswith("kagura.runner") for m in N._module_closure("keypkg.nodes"))
    monkeypatch.setattr(N, "CODE_KEY_MODULES", ("kagura.runner.errors", "kagura.runner.no_such_module"))
    names = set(N._module_closure("keypkg.nodes"))
    assert "kagura.runner.errors" in names and not any(
        m.startswith("kagura.runner") and m != "kagura.runner.errors" for m in names)


def test_every_builtin_node_has_a_key_and_a_domain_key_leaves_higher_layers_out():
    from kagura.nodes import LAYERS

    for nt in N.all_node_types():
        if not nt.func.__module__.startswith("kagura.nodes."):
            continue
        domain = nt.func.__module__.split(".")[2]
        covered = {m.split(".")[2] for m in N._module_closure(nt.func.__module__) if m.startswith("kagura.nodes.")}
        assert domain in covered and len(nt.code_digest) == 24
        assert all(LAYERS[d] < LAYERS[domain] or d == domain for d in covered), (nt.name, covered)


# --------------------------------------------------------------------------- end to end, on a copy of kagura
GRAPH = """
kagura: 1
name: ct_small
nodes:
  assets: {type: mesh.demo_assets, params: {target_spacing: 0.06}}
  corr:   {type: mesh.correspondence, inputs: {source: assets.source, target: assets.target, markers: assets.markers}}
  ct:     {type: mesh.character_transfer,
           inputs: {rig: assets.source, target: assets.target, examples: assets.artist, correspondence: corr.correspondence},
           params: {training: [jawOpen, mouthSmileLeft], depth: 2}}
  write:  {type: usd.write_rig, inputs: {rig: ct.rig, regions: ct.regions}, params: {path: rig.usda, preview: false}}
  check:  {type: usd.validate, inputs: {stage: write.stage}}
  n:      {type: core.number, params: {value: 3}}
  total:  {type: core.sum, inputs: {values: [n.value]}}
"""


def copy_kagura(dest: Path) -> Path:
    """The package laid out as an installed `kagura` under dest (what setup.py's ROOTS map)."""
    root = dest / "kagura"
    root.mkdir(parents=True)
    for f in ("__init__.py", "__main__.py"):
        shutil.copy2(REPO / "kagura" / f, root / f)
    for folder in ("runner", "nodes", "usd_schemas", "graphs"):
        shutil.copytree(REPO / folder, root / folder, ignore=shutil.ignore_patterns("__pycache__"))
    return root


def edit_module_docstring(path: Path, prefix: str):
    text = path.read_text()
    assert ast.get_docstring(ast.parse(text)), f"{path} has no module docstring"
    quote = min((q for q in ('"""', "'''") if q in text), key=text.index)
    path.write_text(text.replace(quote, quote + prefix, 1))


def first_function_body_line(tree) -> ast.stmt:
    for fn in tree.body:
        if isinstance(fn, ast.FunctionDef):
            body = fn.body[1:] if ast.get_docstring(fn) else fn.body
            if body:
                return body[0]
    raise AssertionError("no top-level function with a body")


def test_a_cached_character_transfer_survives_comments_and_reruns_after_a_code_edit(tmp_path):
    src = tmp_path / "src"
    kag = copy_kagura(src)
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "KAGURA_PLUGINS", "KAGURA_CACHE")}
    env["PYTHONPATH"] = str(src)
    # the editable install's finder sits after the path finder, so PYTHONPATH wins: checked, not assumed
    where = subprocess.run([sys.executable, "-c", "import kagura.nodes.mesh.nodes as m, kagura.runner.nodes as r; "
                            "print(m.__file__); print(r.__file__); "
                            "print(r.get_node_type('mesh.character_transfer').func.__code__.co_filename)"],
                           env=env, cwd=tmp_path, capture_output=True, text=True, timeout=120)
    assert where.returncode == 0, where.stderr
    for line in where.stdout.split():
        assert Path(line).is_relative_to(kag), f"the subprocess imports {line}, not the copy"
    graph = tmp_path / "ct.yaml"
    graph.write_text(GRAPH)

    def run() -> dict:
        proc = subprocess.run([sys.executable, "-m", "kagura", "run", str(graph), "--cache", str(tmp_path / "C"),
                               "--out", str(tmp_path / "O"), "-q"], env=env, cwd=tmp_path, capture_output=True,
                              text=True, timeout=600)
        assert proc.returncode == 0, proc.stderr
        return {n["node"]: n["status"] for n in json.loads((tmp_path / "O" / "run.json").read_text())["nodes"]}

    everything = {"assets", "corr", "ct", "write", "check", "n", "total"}
    first = run()
    assert set(first) == everything and set(first.values()) == {"ran"}

    # (1) a comment and the module docstring of a live module
    live = kag / "nodes" / "live" / "midi.py"
    edit_module_docstring(live, "Edited docstring. ")
    live.write_text("# an edited comment\n" + live.read_text())
    assert set(run().values()) == {"cached"}

    # (3) comments, docstrings and blank lines in the mesh module the CT node calls
    character = kag / "nodes" / "mesh" / "character.py"
    edit_module_docstring(character, "Edited docstring. ")
    character.write_text(character.read_text().replace("\ndef ", "\n# an edited comment\n\n\ndef "))
    assert character.read_text().count("# an edited comment") >= 2
    assert set(run().values()) == {"cached"}

    # (2) a function body in that module: the mesh nodes and their dependants rerun, the rest does not
    lines = character.read_text().splitlines(keepends=True)
    stmt = first_function_body_line(ast.parse("".join(lines)))
    lines.insert(stmt.lineno - 1, " " * stmt.col_offset + "_edited = None\n")
    character.write_text("".join(lines))
    after = run()
    assert {n for n, s in after.items() if s == "ran"} == {"assets", "corr", "ct", "write", "check"}
    assert after["n"] == after["total"] == "cached"


def test_parsed_modules_are_remembered_across_processes(tmp_path):
    """A second process takes the parsed modules from the memo file, gets the same keys, and a
    module edited in between is parsed again (its size/mtime no longer match)."""
    import json as _json
    import subprocess
    import sys as _sys

    memo = tmp_path / "memo.json"
    script = ("import json, kagura.runner.nodes as N\n"
              "print(json.dumps({t.name: t.code_digest for t in N.all_node_types() if t.name.startswith(('mesh.', 'core.'))}))\n")
    env = {**os.environ, "KAGURA_CODE_MEMO": str(memo)}

    def keys():
        r = subprocess.run([_sys.executable, "-c", script], capture_output=True, text=True, env=env, timeout=300)
        assert r.returncode == 0, r.stderr[-2000:]
        return _json.loads(r.stdout.strip().splitlines()[-1])

    first = keys()
    assert memo.is_file()
    stored = _json.loads(memo.read_text())["modules"]
    assert any(k.split("\0")[0].endswith("mesh/character.py") for k in stored)
    assert keys() == first
    # a forged entry for an unchanged file is believed (that is the memo's point) ...
    key = next(k for k in stored if k.split("\0")[0].endswith("core/nodes.py"))
    doc = _json.loads(memo.read_text())
    doc["modules"][key][0] = "0" * 32
    memo.write_text(_json.dumps(doc))
    assert keys()["core.sum"] != first["core.sum"]
    # ... and an entry whose file changed since (other size or mtime) is not
    path, size, mtime = key.split("\0")
    doc["modules"][f"{path}\0{size}\0{int(mtime) - 1}"] = doc["modules"].pop(key)
    memo.write_text(_json.dumps(doc))
    assert keys()["core.sum"] == first["core.sum"]
