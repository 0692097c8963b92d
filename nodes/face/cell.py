"""The singing-face LSTM (seed section 4.3) as a small numpy cell, for one frame at a time.

A streaming face frame of a stateful model (:mod:`kagura.nodes.face.lstm`) is one LSTM step
per layer: about 37K multiply-adds for the seed's 3 x 64 network, tens of microseconds in
numpy, where a call into torch's ``nn.LSTM`` costs its dispatch overhead several times
over. The weights are those of torch's state dict, unchanged; the gates follow torch's
definition (``torch.nn.LSTM``, gate order i, f, g, o)::

    z = W_ih x + b_ih + W_hh h + b_hh
    i, f, o = sigmoid(z_i, z_f, z_o);  g = tanh(z_g)
    c' = f * c + i * g;  h' = o * tanh(c')

and the head is ``tanh(W h' + b)`` on the last layer's ``h'``, or ``W h' + b + S x + s``
without tanh for a network with a linear skip path (``skip.weight``, ``skip.bias``: the
frame's inputs ``x``). A test checks it against
torch to 1e-6. Arithmetic is float32 like torch's.
"""
from __future__ import annotations

import numpy as np

__all__ = ["LSTMCell"]


class LSTMCell:
    """A stacked LSTM + linear + tanh head from a torch state dict (numpy arrays), stepped in numpy.

    Parameters
    ----------
    state : dict of np.ndarray
        ``lstm.weight_ih_l{k}`` [shape=(4H, D_k)], ``lstm.weight_hh_l{k}`` [shape=(4H, H)],
        ``lstm.bias_ih_l{k}``, ``lstm.bias_hh_l{k}`` [shape=(4H,)], ``head.weight``
        [shape=(K, H)], ``head.bias`` [shape=(K,)] (:func:`kagura.nodes.face.lstm.build_network`);
        ``skip.weight`` [shape=(K, D)], ``skip.bias`` [shape=(K,)] when it has a skip path.
    layers : int

    Attributes
    ----------
    h, c : np.ndarray [shape=(layers, H), float32]
        the recurrent state, zero after :meth:`reset`.
    """

    def __init__(self, state: dict, layers: int):
        f32 = lambda k: np.ascontiguousarray(np.asarray(state[k], dtype=np.float32))  # noqa: E731
        # [x, h] @ W: one matrix product per layer instead of two
        self._w = [np.ascontiguousarray(np.concatenate([f32(f"lstm.weight_ih_l{k}"), f32(f"lstm.weight_hh_l{k}")],
                                                       axis=1).T) for k in range(layers)]
        self._b = [f32(f"lstm.bias_ih_l{k}") + f32(f"lstm.bias_hh_l{k}") for k in range(layers)]
        self._head_w, self._head_b = np.ascontiguousarray(f32("head.weight").T), f32("head.bias")
        self._skip = (np.ascontiguousarray(f32("skip.weight").T), f32("skip.bias")) if "skip.weight" in state else None
        self.layers, self.hidden = int(layers), int(self._b[0].shape[0] // 4)
        H = self.hidden
        # sigmoid(z) = (tanh(z / 2) + 1) / 2: one tanh over all four gates
        self._pre = np.full(4 * H, 0.5, np.float32)
        self._pre[2 * H:3 * H] = 1.0
        self._add = np.full(4 * H, 0.5, np.float32)
        self._add[2 * H:3 * H] = 0.0
        self._xh = [np.zeros(w.shape[0], np.float32) for w in self._w]
        self.reset()

    def reset(self) -> None:
        """Zero state (the state before a sequence's first frame)."""
        self.h = np.zeros((self.layers, self.hidden), np.float32)
        self.c = np.zeros((self.layers, self.hidden), np.float32)

    def step(self, x: np.ndarray) -> np.ndarray:
        """One frame: inputs [shape=(D,)] -> outputs [shape=(K,), float32]; the state moves on."""
        H = self.hidden
        inp = np.asarray(x, dtype=np.float32)
        for k in range(self.layers):
            xh = self._xh[k]
            d = xh.shape[0] - H
            xh[:d] = inp
            xh[d:] = self.h[k]
            a = np.tanh((xh @ self._w[k] + self._b[k]) * self._pre)
            a *= self._pre
            a += self._add
            c = self.c[k]
            c *= a[H:2 * H]
            c += a[:H] * a[2 * H:3 * H]
            inp = self.h[k]
            np.multiply(a[3 * H:], np.tanh(c), out=inp)
        if self._skip is not None:
            return inp @ self._head_w + self._head_b + np.asarray(x, dtype=np.float32) @ self._skip[0] + self._skip[1]
        return np.tanh(inp @ self._head_w + self._head_b)

    def run(self, x: np.ndarray) -> np.ndarray:
        """Frames [shape=(T, D)] -> outputs [shape=(T, K), float32], continuing from the current state."""
        x = np.asarray(x, dtype=np.float32)
        out = np.empty((len(x), self._head_b.shape[0]), np.float32)
        for t in range(len(x)):
            out[t] = self.step(x[t])
        return out
