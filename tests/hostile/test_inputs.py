"""Special files, symlinks and hostile numbers given as inputs: refused by name, no hang."""
import os
import socket
import subprocess
import sys

import pytest

from .conftest import kagura, one_line_error, write_graph

pytestmark = pytest.mark.timeout(120)

READER = """\
    kagura: 1
    nodes:
      r: {{type: test.read_text, params: {{path: "{path}"}}}}
    """


def _fifo(tmp_path):
    p = tmp_path / "pipe.txt"
    os.mkfifo(p)
    return p


def _socket(tmp_path):
    p = tmp_path / "sock.txt"
    s = socket.socket(socket.AF_UNIX)
    s.bind(str(p))
    return p


def _link_to_fifo(tmp_path):
    link = tmp_path / "link.txt"
    link.symlink_to(_fifo(tmp_path))
    return link


@pytest.mark.parametrize("make, kind", [(_fifo, "a FIFO"), (_socket, "a socket"),
                                        (lambda tmp: "/dev/zero", "a character device"),
                                        (_link_to_fifo, "a FIFO")])
def test_a_special_input_file_is_refused_by_name_before_reading(tmp_path, make, kind):
    path = make(tmp_path)
    g = write_graph(tmp_path / "g.yaml", READER.format(path=path))
    r = kagura("run", g, "--cache", tmp_path / "c", "--out", tmp_path / "o", timeout=60)
    one_line_error(r, 2, "g.yaml:3", "node 'r'", str(path), kind, "not a regular file")


def test_a_special_file_inside_an_input_folder_is_left_out_of_its_digest(tmp_path):
    from kagura.runner.execute import FileDigests

    d = tmp_path / "takes"
    d.mkdir()
    (d / "a.txt").write_text("1")
    before = FileDigests()(str(d))
    os.mkfifo(d / "pipe")
    assert FileDigests()(str(d)) == before          # returned at all: no open() of the FIFO


SECRET = "root-password-hash:$6$do-not-leak"


@pytest.mark.parametrize("node_type, name, says", [("motion.read_bvh", "dance.bvh", "not a BVH file"),
                                                   ("face.read_capture", "take.csv", "no time column")])
def test_a_symlink_to_another_file_does_not_put_its_content_in_errors_or_run_json(tmp_path, node_type, name, says):
    secret = tmp_path / "private" / "shadow"
    secret.parent.mkdir()
    secret.write_text(SECRET + "\nsecond line\nthird line\n")
    (tmp_path / name).symlink_to(secret)
    g = write_graph(tmp_path / "g.yaml", f"""\
        kagura: 1
        nodes:
          b: {{type: {node_type}, params: {{path: {tmp_path / name}}}}}
        """)
    r = kagura("run", g, "--no-cache", "--out", tmp_path / "o")
    assert r.returncode == 1 and name in r.stderr and says in r.stderr, r.stderr
    assert "Traceback" not in r.stderr, r.stderr
    assert SECRET not in r.stderr and SECRET not in (tmp_path / "o" / "run.json").read_text()


@pytest.mark.parametrize("fps", ["inf", "-inf", "nan", "1e400", "0", "-5"])
def test_live_refuses_a_frame_rate_that_is_not_a_positive_finite_number(tmp_path, fps):
    g = write_graph(tmp_path / "g.yaml", """\
        kagura: 1
        nodes:
          src: {type: test.live_source}
        """)
    r = kagura("live", g, f"--fps={fps}", "--frames", 2, "--no-cache", "--out", tmp_path / "o")
    one_line_error(r, 2, "--fps must be positive and finite")
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("args", [("describe", "core.sum"), ("nodes",), ("--help",), ("describe", "test.loop")])
def test_a_reader_that_leaves_early_ends_the_output_quietly(args):
    # the reader closes the pipe before kagura writes (as `| head -1` does after its line)
    p = subprocess.Popen([sys.executable, "-m", "kagura", *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    p.stdout.close()
    err = p.stderr.read().decode()
    assert p.wait(timeout=60) == 0, err
    assert "Traceback" not in err and "BrokenPipe" not in err and "Exception ignored" not in err, err


def test_head_of_nodes_in_a_shell_pipeline():
    r = subprocess.run(f"{sys.executable} -m kagura nodes | head -1; {sys.executable} -m kagura describe core.sum | "
                       "head -1", shell=True, capture_output=True, text=True, timeout=60)
    first, second = r.stdout.splitlines()
    assert "." in first.split()[0] and second.startswith("core.sum  (version")
    assert r.stderr == "", r.stderr
