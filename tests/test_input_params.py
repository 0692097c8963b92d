"""Every node parameter that names a file or folder to read is an InputFile or an InputDir,
so its content is in the cache key (a plain string would leave an edited input cached)."""
from __future__ import annotations

import re
import types
import typing

from kagura.runner.nodes import InputDir, InputFile, OutputFile, all_node_types

#: a parameter that names a path by its name ...
PATHLIKE_NAME = re.compile(r"(^|_)(path|file|filename|folder|dir|directory|mapping)(_|$)")
#: ... or by its documentation (a file to read, a folder, a file suffix)
PATHLIKE_DOC = re.compile(r"\b(file|folder|directory)\b|\.(obj|ply|usda?|usdc|ya?ml|json|csv|npz|wav|mid|bvh)\b",
                          re.I)

#: string parameters whose documentation mentions files but which read none, each with why
NOT_READ = {
    ("motion.read_bvh", "name"): "a clip name; the file name is only its default",
    ("motion.read_usd", "name"): "a clip name; the file name is only its default",
    ("mesh.read_rig", "neutral"): "a file stem inside `folder`, which is keyed as a whole",
    ("live.midi_in", "source"): "a live source (socket, port or file:PATH); live nodes are never cached",
}


def _takes_str(tp) -> bool:
    if tp is str:
        return True
    return typing.get_origin(tp) in (typing.Union, types.UnionType) and \
        any(_takes_str(a) for a in typing.get_args(tp))


def _unkeyed_paths():
    for nt in all_node_types():
        for p in nt.params.values():
            if isinstance(p.meta, (InputFile, OutputFile)) or not _takes_str(p.type):
                continue
            if (nt.name, p.name) in NOT_READ:
                continue
            if PATHLIKE_NAME.search(p.name) or PATHLIKE_DOC.search(p.meta.doc or ""):
                yield f"{nt.name}.{p.name}: {p.meta.doc!r}"


def test_every_parameter_naming_a_file_or_folder_to_read_is_in_the_cache_key():
    bad = list(_unkeyed_paths())
    assert not bad, ("plain string parameters that name something to read (make them InputFile or "
                     "InputDir, or list them in NOT_READ with the reason):\n" + "\n".join(bad))


def test_the_exceptions_still_exist_and_still_are_plain_strings():
    by_name = {nt.name: nt for nt in all_node_types()}
    for name, param in NOT_READ:
        assert name in by_name and param in by_name[name].params, f"{name}.{param} is gone: drop it from NOT_READ"
        assert not isinstance(by_name[name].params[param].meta, InputFile), f"{name}.{param} is keyed now"


def test_folders_read_are_input_dirs_and_key_like_input_files():
    by_name = {nt.name: nt for nt in all_node_types()}
    folder = by_name["mesh.read_rig"].params["folder"]
    assert isinstance(folder.meta, InputDir) and folder.is_dir and folder.kind == "input_file"
    assert not by_name["mesh.read_mesh"].params["path"].is_dir


def test_the_check_catches_a_plain_string_path():
    from kagura.runner.nodes import ParamSpec, Param

    p = ParamSpec("rig_folder", str, meta=Param("folder of sculpts"))
    assert PATHLIKE_NAME.search(p.name) and PATHLIKE_DOC.search(p.meta.doc)
