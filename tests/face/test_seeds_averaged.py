"""The real-voice evaluation's "seeds averaged" row (the seeds' models' mean prediction, an
ensemble scored once): one seed is the full model itself, and by the convexity of the squared
error an average is never worse than the seeds' mean error, channel group by channel group."""
import warnings

import pytest

from kagura.nodes.face.evaluate import CHANNEL_GROUPS, evaluate_real_voice

from .test_stateful import _cut


@pytest.mark.parametrize("seeds", [(0,), (0, 1)])
def test_seeds_averaged_row(aiko_takes, seeds):
    takes = {"aiko": [_cut(aiko_takes["song_a"], 30.0)]}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = evaluate_real_voice(takes, seeds=seeds, train={"epochs": 2, "hidden": 8, "layers": 1, "threads": 1})
    full, avg = res["overall"]["full model"], res["overall"]["seeds averaged"]
    for k in ("all", *CHANNEL_GROUPS):
        if len(seeds) == 1:
            assert avg[k] == pytest.approx(full[k], rel=1e-12)
        else:
            assert avg[k] <= full[k] + 1e-12
    if len(seeds) > 1:
        assert avg["all"] < full["all"]  # two different models: the average gains something
