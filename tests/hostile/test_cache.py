"""The cache owns only what it made, recomputes what is corrupt, and reads a read-only cache."""
import json
import os

import pytest

from .conftest import HELLO, kagura, one_line_error, tree

pytestmark = pytest.mark.timeout(180)


def _filled_cache(tmp_path):
    cache = tmp_path / "cache"
    r = kagura("run", HELLO, "--cache", cache, "--out", tmp_path / "o")
    assert r.returncode == 0, r.stderr
    return cache


@pytest.mark.parametrize("action", ["clear", "gc"])
def test_clear_and_gc_refuse_a_folder_kagura_did_not_make(tmp_path, action):
    # the audit's case: `--cache proj` (or ~) whose tmp/ holds the user's notes
    proj = tmp_path / "proj"
    (proj / "tmp").mkdir(parents=True)
    (proj / "tmp" / "notes.txt").write_text("x")
    (proj / "entries").mkdir()
    (proj / "entries" / "todo.md").write_text("mine")
    before = tree(proj)
    r = kagura("cache", action, "--cache", proj, "--older-than", "0s")
    one_line_error(r, 2, str(proj), "not a kagura cache", "did not write")
    assert tree(proj) == before


def test_a_home_like_folder_is_refused_by_every_command_and_left_unchanged(tmp_path):
    home = tmp_path / "home"
    (home / "tmp").mkdir(parents=True)
    (home / ".bashrc").write_text("alias ll='ls -l'\n")
    (home / "tmp" / "draft.txt").write_text("draft")
    before = tree(home)
    for args in (("cache", "clear"), ("cache", "gc", "--older-than", "0s"), ("cache", "info"),
                 ("run", HELLO, "--out", tmp_path / "o")):
        r = kagura(*args, "--cache", home)
        one_line_error(r, 2, str(home), "not a kagura cache")
    assert tree(home) == before
    assert not (tmp_path / "o" / "run.json").exists()


def test_a_cache_made_before_the_marker_is_adopted_by_info_only(tmp_path):
    cache = _filled_cache(tmp_path)
    (cache / "CACHEDIR.TAG").unlink()            # as an older kagura left it
    before = tree(cache)
    r = kagura("cache", "clear", "--cache", cache)
    one_line_error(r, 2, "no CACHEDIR.TAG", "kagura cache info")
    assert tree(cache) == before
    info = kagura("cache", "info", "--cache", cache)
    assert info.returncode == 0 and "entries: 3" in info.stdout, info.stderr
    assert "Signature: 8a477f597d28d172789f06886806bc55" in (cache / "CACHEDIR.TAG").read_text()
    assert "removed 3 entries" in kagura("cache", "clear", "--cache", cache).stdout
    assert not list((cache / "entries").rglob("manifest.json"))


def test_a_user_file_beside_the_layout_blocks_adoption(tmp_path):
    cache = _filled_cache(tmp_path)
    (cache / "CACHEDIR.TAG").unlink()
    (cache / "corrupt" / "keep.txt").write_text("mine")
    one_line_error(kagura("cache", "info", "--cache", cache), 2, "corrupt/keep.txt")
    assert not (cache / "CACHEDIR.TAG").exists() and (cache / "corrupt" / "keep.txt").read_text() == "mine"


def test_clear_and_gc_never_follow_symlinks_out_of_the_cache(tmp_path):
    cache = _filled_cache(tmp_path)
    victim = tmp_path / "victim"
    (victim / "sub").mkdir(parents=True)
    (victim / "sub" / "precious.txt").write_text("keep me")
    (victim / "manifest.json").write_text("{}")
    key = "ab" * 20
    # links where kagura's own entries, shards, temp and quarantine folders would be
    (cache / "entries" / "ab").mkdir(exist_ok=True)
    os.symlink(victim, cache / "entries" / "ab" / key)
    os.symlink(victim, cache / "entries" / "cd")
    os.symlink(victim, cache / "tmp" / f"{key}.1.deadbeef")
    os.symlink(victim, cache / "corrupt" / f"{key}.deadbeef")
    before = tree(victim)
    gc = kagura("cache", "gc", "--older-than", "0s", "--cache", cache)
    assert gc.returncode == 0 and "removed 3 entries" in gc.stdout, gc.stderr + gc.stdout
    clear = kagura("cache", "clear", "--cache", cache)
    assert clear.returncode == 0, clear.stderr
    assert tree(victim) == before


def test_clear_leaves_files_with_names_kagura_never_writes(tmp_path):
    cache = _filled_cache(tmp_path)
    (cache / "entries" / "README.txt").write_text("mine")
    (cache / "tmp" / "notes.txt").write_text("mine too")
    r = kagura("cache", "clear", "--cache", cache)
    assert r.returncode == 0 and "removed 3 entries" in r.stdout
    assert (cache / "entries" / "README.txt").exists() and (cache / "tmp" / "notes.txt").exists()


@pytest.mark.parametrize("damage", ["output_bytes", "manifest_truncated", "entry_files_removed"])
def test_a_corrupt_entry_of_a_graph_output_is_recomputed_in_the_same_run(tmp_path, damage):
    cache = _filled_cache(tmp_path)
    report = json.loads((tmp_path / "o" / "run.json").read_text())
    key = next(n["key"] for n in report["nodes"] if n["node"] == "sum")
    entry = cache / "entries" / key[:2] / key
    if damage == "output_bytes":
        (entry / "out-value.json").write_text("99.0")
    elif damage == "manifest_truncated":
        (entry / "manifest.json").write_text((entry / "manifest.json").read_text()[:20])
    else:
        for f in entry.iterdir():
            if f.name != "manifest.json":
                f.unlink()
    r = kagura("run", HELLO, "--cache", cache, "--out", tmp_path / "o")
    assert r.returncode == 0, r.stderr
    assert "Traceback" not in r.stderr and "KeyError" not in r.stderr
    assert "failed verification" in r.stderr and "total = 8.0" in r.stderr, r.stderr
    assert "1 ran, 2 cached" in r.stderr
    # and it is stored again: the next run is all hits
    assert "0 ran, 3 cached" in kagura("run", HELLO, "--cache", cache, "--out", tmp_path / "o").stderr


def test_a_read_only_cache_serves_hits_and_computes_misses_without_storing(tmp_path):
    cache = _filled_cache(tmp_path)
    before = tree(cache)
    # b is a hit, a and sum are misses: computed, not stored, one warning
    r = kagura("run", HELLO, "--cache", cache, "--out", tmp_path / "o", "--set", "a=4", read_only=[cache])
    assert r.returncode == 0, r.stderr
    assert "Traceback" not in r.stderr and "FAILED" not in r.stderr
    assert r.stderr.count("read-only") == 1, r.stderr
    assert "2 ran, 1 cached" in r.stderr and "total = 13.0" in r.stderr, r.stderr
    assert tree(cache) == before
    info = kagura("cache", "info", "--cache", cache, read_only=[cache])
    assert info.returncode == 0 and "read-only" in info.stdout and "entries: 3" in info.stdout


def test_a_cache_that_cannot_be_created_runs_uncached_with_one_warning(tmp_path):
    locked = tmp_path / "locked"
    locked.mkdir()
    r = kagura("run", HELLO, "--cache", locked / "cache", "--out", tmp_path / "o", read_only=[locked])
    assert r.returncode == 0, r.stderr
    assert r.stderr.count("read-only") == 1 and "3 ran" in r.stderr, r.stderr
    assert not (locked / "cache").exists()
