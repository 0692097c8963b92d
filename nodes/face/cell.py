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
frame's inputs ``x``). A test checks it against torch to 1e-6. Arithmetic is float32 like
torch's; a step is a fixed set of in-place numpy calls on preallocated buffers (a frame's
cost is their count, not their arithmetic).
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
        the recurrent state (copies), zero after :meth:`reset`.
    input : np.ndarray [shape=(D,), float32]
        the next frame's inputs: :meth:`advance` steps from what a caller wrote here
        (:meth:`step` copies its argument in).
    """

    def __init__(self, state: dict, layers: int):
        f32 = lambda k: np.asarray(state[k], dtype=np.float32)  # noqa: E731
        self.layers = int(layers)
        H = self.hidden = int(np.shape(state["lstm.bias_ih_l0"])[0] // 4)
        # sigmoid(z) = (tanh(z / 2) + 1) / 2: one tanh over all four gates; the halving is folded
        # into the weights and biases (a power of two: the products are exact)
        pre = np.full(4 * H, 0.5, np.float32)
        pre[2 * H:3 * H] = 1.0
        self._add = np.full(4 * H, 0.5, np.float32)
        self._add[2 * H:3 * H] = 0.0
        self._pre = pre
        # [x, h] @ W: one matrix product per layer; the skip path's S x rides on layer 0's product
        # as extra columns (zero rows for h), so a frame's inputs are multiplied once
        self._w, self._b = [], []
        for k in range(self.layers):
            w = np.concatenate([f32(f"lstm.weight_ih_l{k}"), f32(f"lstm.weight_hh_l{k}")], axis=1).T * pre
            b = (f32(f"lstm.bias_ih_l{k}") + f32(f"lstm.bias_hh_l{k}")) * pre
            if k == 0 and "skip.weight" in state:
                s = f32("skip.weight").T
                w = np.concatenate([w, np.concatenate([s, np.zeros((H, s.shape[1]), np.float32)])], axis=1)
                b = np.concatenate([b, f32("skip.bias")])
            self._w.append(np.ascontiguousarray(w, dtype=np.float32))
            self._b.append(np.ascontiguousarray(b, dtype=np.float32))
        self._head_w, self._head_b = np.ascontiguousarray(f32("head.weight").T), f32("head.bias").copy()
        self._skip = "skip.weight" in state
        # layer k's buffer [x_k, h_k]: its h slot is the recurrent state, written in place by the
        # step and copied once into the next layer's x slot
        self._xh = [np.zeros(w.shape[0], np.float32) for w in self._w]
        self._z = [np.zeros(w.shape[1], np.float32) for w in self._w]
        self._hs = [xh[xh.shape[0] - H:] for xh in self._xh]
        self._cs = [np.zeros(H, np.float32) for _ in range(self.layers)]
        self._tmp = np.zeros(H, np.float32)
        self._gates = [(z[:4 * H], z[:H], z[H:2 * H], z[2 * H:3 * H], z[3 * H:4 * H]) for z in self._z]
        self._next_x = [self._xh[k + 1][:H] for k in range(self.layers - 1)]
        self.input = self._xh[0][:self._xh[0].shape[0] - H]
        self._out = np.zeros(self._head_b.shape[0], np.float32)
        self.reset()

    @property
    def h(self) -> np.ndarray:
        return np.stack(self._hs)

    @property
    def c(self) -> np.ndarray:
        return np.stack(self._cs)

    def reset(self) -> None:
        """Zero state (the state before a sequence's first frame)."""
        for a in self._hs + self._cs:
            a[:] = 0.0

    def step(self, x: np.ndarray) -> np.ndarray:
        """One frame: inputs [shape=(D,)] -> outputs [shape=(K,), float32]; the state moves on."""
        self.input[:] = x
        return self.advance().copy()

    def advance(self) -> np.ndarray:
        """One frame from :attr:`input`; the outputs [shape=(K,), float32] are a buffer the next
        step overwrites."""
        tmp, add = self._tmp, self._add
        for k in range(self.layers):
            z = self._z[k]
            np.dot(self._xh[k], self._w[k], out=z)
            z += self._b[k]
            a, gi, gf, gg, go = self._gates[k]
            np.tanh(a, out=a)
            a *= self._pre
            a += add
            c = self._cs[k]
            c *= gf
            np.multiply(gi, gg, out=tmp)
            c += tmp
            np.tanh(c, out=tmp)
            h = self._hs[k]
            np.multiply(go, tmp, out=h)
            if k + 1 < self.layers:
                self._next_x[k][:] = h
        out = self._out
        np.dot(h, self._head_w, out=out)
        out += self._head_b
        if self._skip:
            out += self._z[0][4 * self.hidden:]
        else:
            np.tanh(out, out=out)
        return out

    def run(self, x: np.ndarray) -> np.ndarray:
        """Frames [shape=(T, D)] -> outputs [shape=(T, K), float32], continuing from the current state."""
        x = np.asarray(x, dtype=np.float32)
        out = np.empty((len(x), self._head_b.shape[0]), np.float32)
        for t in range(len(x)):
            self.input[:] = x[t]
            out[t] = self.advance()
        return out
