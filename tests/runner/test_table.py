"""Table, the evaluation nodes' result: its JSON records keep every column."""
import pytest

from kagura.runner.types import Table


def test_records_keep_every_column_and_repeated_names_are_refused():
    t = Table(title="t", columns=["a", "a std", "b"], rows=[[1.0, 0.1, 2.0]])
    assert t.to_records() == [{"a": 1.0, "a std": 0.1, "b": 2.0}]
    with pytest.raises(ValueError, match=r"column names must be unique, repeated: \['± std'\]"):
        Table(title="q", columns=["a", "± std", "b", "± std"], rows=[])
