"""A domain function never answers a user's mistake with a bare ValueError.

The executor reports InputError (kagura.runner.errors) as the user's mistake, one line naming
the file, line or frame, and any other exception as a bug with its traceback. This reads every
``raise ValueError`` in nodes/ (ast) and fails on one that is not listed below as a programming
error: a precondition that the callers check for the user first, with the reason.
"""
from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

#: (file under nodes/, function): why a ValueError there is a bug, never the user's input
PROGRAMMING_ERRORS = {
    ("core/quat.py", "normalize"): "callers with user data check zero quaternions first (BVH, USD readers)",
    ("core/quat.py", "_parse_order"): "the BVH reader refuses bad channel orders with file:line before",
    ("core/quat.py", "from_euler"): "shape precondition; readers build the arrays",
    ("usd/skel.py", "joint_paths"): "writer precondition: check_clip orders joints before",
    ("usd/skel.py", "define_animation"): "writer precondition between its own arguments",
    ("usd/skel.py", "_check_shape"): "writer precondition: callers validated the data",
    ("usd/skel.py", "_write_mesh"): "writer precondition: the regions length is checked in mesh.usdrig",
    ("usd/skel.py", "skinned_points"): "UsdSkel failing on a stage kagura wrote is a bug",
    ("audio/normalize.py", "fit_minmax"): "train_singing refuses an empty take set first",
    ("face/modelio.py", "save_model"): "a reserved array name chosen by code, not by the user",
    ("face/lstm.py", "train_lstm"): "frame counts and held-out masks come from train_singing",
    ("face/lstm.py", "forward"): "train_singing builds a skip-path network for the stateful mode only",
    ("face/lstm.py", "build_network"): "its one raise is the nested forward's (the line above)",
    ("face/lstm.py", "__init__"): "LSTMRunner's mode comes from train_singing or a model file modelio.load_model checked",
    ("face/capture.py", "parse_timecode"): "its callers re-raise as InputError with the CSV line",
    ("face/usdface.py", "write_face_usd"): "values and channels come from one Track",
    ("face/voicefaces.py", "style_capture"): "benchmark generator: styles are named by code",
}


def _bare_value_errors():
    found = []
    for f in sorted((ROOT / "nodes").rglob("*.py")):
        tree = ast.parse(f.read_text(encoding="utf-8"))
        for fn in ast.walk(tree):
            if not isinstance(fn, (ast.FunctionDef, ast.AsyncFunctionDef)):
                continue
            for n in ast.walk(fn):
                exc = getattr(n, "exc", None) if isinstance(n, ast.Raise) else None
                call = exc.func if isinstance(exc, ast.Call) else exc
                if isinstance(call, ast.Name) and call.id == "ValueError":
                    found.append((f.relative_to(ROOT / "nodes").as_posix(), fn.name, n.lineno))
    return found


def test_no_bare_value_error_for_a_users_mistake():
    bad = [f"nodes/{f}:{line} in {fn}()" for f, fn, line in _bare_value_errors() if (f, fn) not in PROGRAMMING_ERRORS]
    assert not bad, ("raise InputError (the user's mistake, naming file/line/frame) or list the function in "
                     "PROGRAMMING_ERRORS with the reason:\n  " + "\n  ".join(bad))


def test_the_list_has_no_stale_entries():
    seen = {(f, fn) for f, fn, _ in _bare_value_errors()}
    assert not set(PROGRAMMING_ERRORS) - seen, sorted(set(PROGRAMMING_ERRORS) - seen)
