"""graphs/dance_mix_real.yaml: the DanceDJ graph `make demo` runs on the shared real mocap."""
from pathlib import Path

import pytest

import kagura

GRAPH = Path(__file__).resolve().parents[2] / "graphs" / "dance_mix_real.yaml"
DATA = Path(__file__).resolve().parents[2] / ".." / "shared" / "data"


def test_real_graph_validates_against_the_shared_data():
    if not (DATA / "bvh").is_dir():
        pytest.skip("needs ../shared/data")
    assert kagura.validate(GRAPH, {"data": str(DATA.resolve())}) == []


def test_a_missing_data_folder_is_named_in_the_errors(tmp_path):
    errors = kagura.validate(GRAPH, {"data": str(tmp_path / "nowhere")})
    text = "\n".join(map(str, errors))
    # every reader that cannot find its file says which file, from which line of the graph
    assert "nowhere/bvh/cmu_005_02.bvh" in text and "Vibe_Ace.ogg" in text
    assert "dance_mix_real.yaml" in text
