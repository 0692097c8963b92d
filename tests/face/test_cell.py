"""The numpy LSTM cell gives torch's network, step by step and over long sequences."""
import numpy as np
import pytest
import torch

from kagura.nodes.face.cell import LSTMCell
from kagura.nodes.face.lstm import LSTMRunner, _to_numpy_state, build_network


@pytest.mark.parametrize("layers,hidden,skip", [(3, 64, False), (1, 8, False), (2, 16, False), (2, 16, True)])
def test_cell_equals_torch_to_1e6(layers, hidden, skip):
    torch.manual_seed(layers)
    net = build_network(11, 5, hidden=hidden, layers=layers, skip=skip)
    # trained weights are larger than the initial ones: spread them so every gate saturates somewhere
    with torch.no_grad():
        for p in net.parameters():
            p.mul_(3.0)
    state = _to_numpy_state(net)
    x = np.random.default_rng(0).uniform(-0.5, 1.5, (400, 11)).astype(np.float32)
    with torch.no_grad():
        ref, (h, c) = net.sequence(torch.from_numpy(x)[None])
    ref = ref[0].numpy()
    assert ref.std() > 0.1  # not a constant output the comparison would pass trivially

    cell = LSTMCell(state, layers)
    step = np.stack([cell.step(v) for v in x])
    np.testing.assert_allclose(step, ref, atol=1e-6, rtol=0)
    np.testing.assert_allclose(cell.h, h[:, 0].numpy(), atol=1e-6, rtol=0)
    np.testing.assert_allclose(cell.c, c[:, 0].numpy(), atol=1e-6, rtol=0)

    # run() continues from the state; reset() starts the sequence over
    cell.reset()
    np.testing.assert_array_equal(np.concatenate([cell.run(x[:150]), cell.run(x[150:])]), step)
    # the offline runner of a stateful model is the same sequence
    run = LSTMRunner(state, 11, 5, hidden=hidden, layers=layers, mode="stateful")
    np.testing.assert_allclose(run(x[:, None, :]), step, atol=1e-6, rtol=0)
