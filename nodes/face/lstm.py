"""The singing-face network of seed section 4.3: a unidirectional LSTM over a look-back window.

Seed defaults, every one a parameter: 3 layers, hidden size 64, look-back 20 frames, batch
200, 200 epochs, Adam, tanh on the output layer, L2 (mean squared error) loss. The output
for frame ``t`` is read from the last step of the window ``t - L + 1 .. t``; before the
first frame the window repeats frame 0, so the stream and the offline pass agree from
the first frame on. A ``"stateful"`` model (:data:`MODES`) instead runs over the whole take
from a zero state before frame 0, trained by truncated backpropagation through time in
chunks of the same look-back: one LSTM step per frame, offline and live.

Training is seeded and deterministic on the CPU (``torch.manual_seed``,
``torch.use_deterministic_algorithms(True)``, a fixed thread count); the weights leave
this module as numpy arrays (a state dict), never as a pickle.
"""
from __future__ import annotations

import contextlib
import functools
import threading

import numpy as np

__all__ = ["windows", "train_lstm", "predict_lstm", "build_network", "torch_settings",
           "LSTMRunner", "CellRunner", "resolve_threads", "MODES", "training_runs"]

#: how the network reads the past: ``"windowed"``, the seed's many-to-one pass over the last
#: `look_back` frames from a zero state; ``"stateful"``, one pass over the whole take whose
#: state carries every earlier frame, trained by truncated backpropagation through time over
#: chunks of `look_back` frames
MODES = ("windowed", "stateful")


def resolve_threads(threads) -> int:
    """A torch thread count from ``"auto"`` or a number.

    ``"auto"`` is half the CPUs this process may use, at least 1 and at most 4: a 3 x 64
    LSTM on batches of 200 windows gains little past a few threads, and on a machine whose
    other cores are busy extra threads cost more than they give (measured on a 2-core
    machine under load: 3.8 s per epoch with 2 threads, 0.3 s with 1). Results are
    deterministic for a given count; give a number to reproduce a run on another machine.
    """
    import os

    if threads == "auto" or threads is None:
        try:
            n = len(os.sched_getaffinity(0))
        except (AttributeError, OSError):
            n = os.cpu_count() or 1
        return max(1, min(4, n // 2))
    return max(1, int(threads))

def windows(x: np.ndarray, look_back: int) -> np.ndarray:
    """Look-back windows of a sequence [shape=(T, D)] -> [shape=(T, look_back, D)] (a view).

    Window ``t`` holds frames ``t - look_back + 1 .. t``; frames before 0 repeat frame 0.
    """
    pad = np.concatenate([np.repeat(x[:1], look_back - 1, axis=0), x])
    return np.lib.stride_tricks.sliding_window_view(pad, look_back, axis=0).transpose(0, 2, 1)


#: torch's thread count and deterministic flag are process-wide, and two trainings that
#: overlap in one process (the runner runs independent nodes in threads) change each other's
#: floating-point results: torch work in this module runs one block at a time
_TORCH_LOCK = threading.RLock()


def one_training_at_a_time(fn):
    """Run `fn` under :data:`_TORCH_LOCK` as a whole, not only its torch blocks.

    A training's numpy and scikit-learn steps (NMF, ridge fits, normalisers) call BLAS, whose
    summation order depends on how many threads are free; two trainings overlapping in one
    process then start their networks from inputs a few ulps apart, and three epochs make that
    a different model. Serialised, a training gives the same weights alone or beside another.
    """
    @functools.wraps(fn)
    def serialised(*args, **kwargs):
        with _TORCH_LOCK:
            return fn(*args, **kwargs)

    return serialised


@contextlib.contextmanager
def torch_settings(threads: int, deterministic: bool | None = True):
    """Set torch's thread count and determinism for a block, then restore them.

    Blocks are serialised across threads (:data:`_TORCH_LOCK`), so results do not depend on
    what else the process runs. ``deterministic=None`` leaves the flag alone: setting it
    costs about half a millisecond, too much for a streaming frame, and a forward pass
    does not need it.
    """
    import torch

    threads = resolve_threads(threads)
    with _TORCH_LOCK:
        old_threads = torch.get_num_threads()
        old_det = torch.are_deterministic_algorithms_enabled()
        if old_threads != int(threads):
            torch.set_num_threads(int(threads))
        if deterministic is not None and deterministic != old_det:
            torch.use_deterministic_algorithms(deterministic)
        try:
            yield torch
        finally:
            if torch.get_num_threads() != old_threads:
                torch.set_num_threads(old_threads)
            if torch.are_deterministic_algorithms_enabled() != old_det:
                torch.use_deterministic_algorithms(old_det)


def build_network(n_in: int, n_out: int, hidden: int = 64, layers: int = 3, dropout: float = 0.0):
    """LSTM (batch first) -> linear -> tanh, as a torch module (`dropout` between LSTM layers)."""
    import torch
    from torch import nn

    class SingingLSTM(nn.Module):
        def __init__(self):
            super().__init__()
            self.lstm = nn.LSTM(n_in, hidden, num_layers=layers, batch_first=True,
                                dropout=dropout if layers > 1 else 0.0)
            self.head = nn.Linear(hidden, n_out)

        def forward(self, x):
            y, _ = self.lstm(x)
            return torch.tanh(self.head(y[:, -1]))

        def sequence(self, x, state=None):
            """Outputs at every step [shape=(B, T, n_out)] and the final (h, c)."""
            y, state = self.lstm(x, state)
            return torch.tanh(self.head(y)), state

    return SingingLSTM()


def _to_numpy_state(net) -> dict:
    return {k: v.detach().cpu().numpy().copy() for k, v in net.state_dict().items()}


def training_runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """Runs ``(start, stop)`` of consecutive True frames in a mask [shape=(T,), bool]."""
    m = np.concatenate([[False], np.asarray(mask, bool), [False]])
    edges = np.flatnonzero(np.diff(m.astype(np.int8)))
    return list(zip(edges[0::2].tolist(), edges[1::2].tolist()))


def _stateful_pieces(runs, length: int, offset: int, burn_in: int):
    """The sequences one stateful epoch trains on: each run of training frames cut into pieces of
    `length` frames from a shifted first cut, as ``(take, start, stop, first_scored)``.

    A piece that starts at its take's frame 0 starts from the zero state, as a prediction does,
    and every frame is scored; one that starts inside a take starts from a zero state the
    prediction never has there, so its first `burn_in` frames only build the state up.
    """
    out = []
    for i, (a, b) in runs:
        cuts = [a] + list(range(a + offset if offset else a + length, b, length)) + [b]
        for s, e in zip(cuts[:-1], cuts[1:]):
            if e > s:
                out.append((i, s, e, s if s == 0 else min(s + burn_in, e)))
    return out


def train_lstm(inputs, targets, *, look_back: int = 20, hidden: int = 64, layers: int = 3,
               batch: int = 200, epochs: int = 200, lr: float = 1e-3, weight_decay: float = 0.0,
               dropout: float = 0.0, seed: int = 0, threads="auto", held_out=None, patience: int = 20,
               mode: str = "windowed", on_progress=None) -> tuple[dict, dict]:
    """Train the network on one or more takes.

    Parameters
    ----------
    inputs : list of np.ndarray [shape=(T_i, D)]
        normalised input features per take (windows never cross takes).
    targets : list of np.ndarray [shape=(T_i, K)]
        targets in [0, 1] (NMF activations scaled by their training maximum, or the
        normalised face parameters themselves).
    look_back, hidden, layers, batch, epochs, lr, weight_decay :
        the seed's hyper-parameters (module docstring); ``weight_decay`` is Adam's L2
        penalty on the weights (0 by default: the seed's "L2" is its loss).
    dropout : float
        dropout between LSTM layers while training (0: the seed's network).
    seed : int
        seeds initialisation and batch order.
    threads : int or "auto"
        torch CPU threads (:func:`resolve_threads`).
    held_out : list of np.ndarray [shape=(T_i,), bool] or None
        frames of each take kept out of training for early stopping (their windows may
        reach back into trained frames: the context is known, the answer is not). With
        them, training runs at most `epochs` epochs and returns the weights of the epoch
        with the lowest held-out loss, stopping `patience` epochs after it; without them,
        exactly `epochs` epochs (the seed's recipe).
    mode : {"windowed", "stateful"}
        ``"windowed"`` (the seed's): every frame is a `look_back` window from a zero state,
        batches of `batch` windows in a shuffled order; each frame is recomputed in
        `look_back` windows. ``"stateful"``: truncated backpropagation through time over
        the takes themselves; each epoch cuts the training frames into about
        ``batch / look_back`` pieces (cut points shifted at random every epoch), runs them
        side by side in chunks of `look_back` frames and carries the state from chunk to
        chunk, so a step still scores `batch` frames and gradients reach `look_back`
        frames back, the seed's look-back, while each frame is computed once. The
        held-out loss is that of the whole takes run from their first frame, as
        :class:`LSTMRunner` predicts them.
    on_progress : callable(done) or None
        called after each epoch.

    Returns
    -------
    state : dict of np.ndarray
        the network's state dict.
    history : dict
        ``loss`` per epoch [list], ``val_loss`` per epoch [list] (empty without
        `held_out`), ``best_epoch`` (1-based), ``seconds``.
    """
    import time

    if mode not in MODES:
        raise ValueError(f"mode: one of {list(MODES)}, got {mode!r}")
    xs = [np.asarray(x, dtype=np.float32) for x in inputs]
    ys = [np.asarray(y, dtype=np.float32) for y in targets]
    if sum(map(len, xs)) != sum(map(len, ys)):
        raise ValueError(f"{sum(map(len, xs))} input frames for {sum(map(len, ys))} target frames")
    masks = [np.zeros(len(x), bool) for x in xs] if held_out is None else [np.asarray(m, bool) for m in held_out]
    val = np.concatenate(masks)
    if val.all():
        raise ValueError("every frame is held out: nothing to train on")
    with torch_settings(threads) as torch:
        torch.manual_seed(seed)
        gen = torch.Generator().manual_seed(seed)
        net = build_network(xs[0].shape[1], ys[0].shape[1], hidden, layers, dropout)
        opt = torch.optim.Adam(net.parameters(), lr=lr, weight_decay=weight_decay)
        if mode == "windowed":
            run_epoch, val_loss = _windowed_epoch(torch, net, opt, xs, ys, val, look_back, batch, gen)
        else:
            run_epoch, val_loss = _stateful_epoch(torch, net, opt, xs, ys, masks, look_back, batch, gen)
        losses, val_losses = [], []
        best, best_epoch = None, epochs
        t0 = time.perf_counter()
        for epoch in range(epochs):
            net.train()
            losses.append(run_epoch())
            if val.any():
                net.eval()
                with torch.no_grad():
                    val_losses.append(val_loss())
                if best is None or val_losses[-1] < min(val_losses[:-1]):
                    best, best_epoch = _to_numpy_state(net), epoch + 1
            if on_progress is not None:
                on_progress(epoch + 1)
            if val.any() and epoch + 1 - best_epoch >= patience:
                break
        state = best if best is not None else _to_numpy_state(net)
        return state, {"loss": losses, "val_loss": val_losses, "best_epoch": best_epoch,
                       "seconds": time.perf_counter() - t0}


def _windowed_epoch(torch, net, opt, xs, ys, val, look_back, batch, gen):
    """The seed's epoch (shuffled batches of look-back windows) and its held-out loss, as closures."""
    X = np.concatenate([windows(x, look_back) for x in xs])
    Y = np.concatenate(ys)
    Xt, Yt = torch.from_numpy(np.ascontiguousarray(X[~val])), torch.from_numpy(Y[~val])
    Xv, Yv = torch.from_numpy(np.ascontiguousarray(X[val])), torch.from_numpy(Y[val])

    def run_epoch():
        order = torch.randperm(len(Xt), generator=gen)
        total = 0.0
        for s in range(0, len(order), batch):
            idx = order[s:s + batch]
            opt.zero_grad()
            loss = torch.mean((net(Xt[idx]) - Yt[idx]) ** 2)
            loss.backward()
            opt.step()
            total += float(loss.detach()) * len(idx)
        return total / len(order)

    return run_epoch, lambda: float(torch.mean((net(Xv) - Yv) ** 2))


def _stateful_epoch(torch, net, opt, xs, ys, masks, chunk, batch, gen):
    """A truncated-BPTT epoch over the takes (:func:`train_lstm`'s ``mode="stateful"``) and the
    held-out loss of the whole takes, as closures."""
    runs = [(i, r) for i, m in enumerate(masks) for r in training_runs(~m)]
    n_train = sum(b - a for _, (a, b) in runs)
    n_pieces = max(1, int(round(batch / chunk)))
    length = max(chunk, int(np.ceil(n_train / n_pieces)))
    D, K = xs[0].shape[1], ys[0].shape[1]
    T = max(map(len, xs))
    # every take side by side from frame 0, zero-padded at the end: the held-out pass
    Xall = np.zeros((len(xs), T, D), np.float32)
    Yall = np.zeros((len(xs), T, K), np.float32)
    Vall = np.zeros((len(xs), T), bool)
    for i, (x, y, m) in enumerate(zip(xs, ys, masks)):
        Xall[i, :len(x)], Yall[i, :len(x)], Vall[i, :len(x)] = x, y, m
    Xv, Yv, Vv = torch.from_numpy(Xall), torch.from_numpy(Yall), torch.from_numpy(Vall)

    def run_epoch():
        offset = int(torch.randint(0, length, (1,), generator=gen))
        pieces = _stateful_pieces(runs, length, offset, chunk)
        P = max(e - s for _, s, e, _ in pieces)
        X = np.zeros((len(pieces), P, D), np.float32)
        Y = np.zeros((len(pieces), P, K), np.float32)
        W = np.zeros((len(pieces), P), np.float32)
        for j, (i, s, e, f) in enumerate(pieces):
            X[j, :e - s], Y[j, :e - s] = xs[i][s:e], ys[i][s:e]
            W[j, f - s:e - s] = 1.0
        X, Y, W = torch.from_numpy(X), torch.from_numpy(Y), torch.from_numpy(W)
        state, total, count = None, 0.0, 0.0
        for s in range(0, P, chunk):
            w = W[:, s:s + chunk]
            n = float(w.sum())
            out, state = net.sequence(X[:, s:s + chunk], state)
            state = tuple(v.detach() for v in state)
            if n == 0:
                continue
            opt.zero_grad()
            loss = torch.sum(((out - Y[:, s:s + chunk]) ** 2).mean(dim=2) * w) / n
            loss.backward()
            opt.step()
            total += float(loss.detach()) * n
            count += n
        return total / max(count, 1.0)

    def val_loss():
        out, _ = net.sequence(Xv)
        return float(((out - Yv) ** 2).mean(dim=2)[Vv].mean())

    return run_epoch, val_loss


class LSTMRunner:
    """A network rebuilt from a numpy state dict, for repeated prediction (offline and stream).

    Called with look-back windows [shape=(N, L, D)]. A ``"windowed"`` model reads each window
    from a zero state; a ``"stateful"`` one takes the windows' last frames as one sequence from
    its first frame (the windows of :func:`windows` over a whole take) and runs it in one pass
    of ``nn.LSTM``.
    """

    def __init__(self, state: dict, n_in: int, n_out: int, *, hidden: int, layers: int, threads: int = 1,
                 mode: str = "windowed"):
        import torch

        if mode not in MODES:
            raise ValueError(f"mode: one of {list(MODES)}, got {mode!r}")
        self.threads, self.mode = threads, mode
        self.net = build_network(n_in, n_out, hidden, layers)
        self.net.load_state_dict({k: torch.from_numpy(np.asarray(v)) for k, v in state.items()})
        self.net.eval()

    def __call__(self, win: np.ndarray, chunk: int = 4096) -> np.ndarray:
        """Outputs [shape=(N, n_out)] for windows [shape=(N, L, D)]."""
        import torch

        if self.mode == "stateful":
            return self.sequence(win[:, -1])
        with torch_settings(self.threads, deterministic=None), torch.inference_mode():
            outs = [self.net(torch.from_numpy(np.ascontiguousarray(win[s:s + chunk], dtype=np.float32))).numpy()
                    for s in range(0, len(win), chunk)]
        return np.concatenate(outs) if outs else np.zeros((0, self.net.head.out_features), np.float32)

    def sequence(self, x: np.ndarray) -> np.ndarray:
        """Outputs [shape=(T, n_out)] of one sequence [shape=(T, D)] run from the zero state."""
        import torch

        if not len(x):
            return np.zeros((0, self.net.head.out_features), np.float32)
        with torch_settings(self.threads, deterministic=None), torch.inference_mode():
            y, _ = self.net.sequence(torch.from_numpy(np.array(x, dtype=np.float32))[None])
        return y[0].numpy()


class CellRunner:
    """A stateful model's stream: each call continues the sequence one numpy LSTM step per frame
    (:class:`kagura.nodes.face.cell.LSTMCell`), with :class:`LSTMRunner`'s call signature."""

    def __init__(self, state: dict, *, layers: int):
        from .cell import LSTMCell

        self.cell = LSTMCell(state, layers)

    def __call__(self, win: np.ndarray) -> np.ndarray:
        """Outputs [shape=(N, n_out)] for the next N frames, the last frames of windows [shape=(N, L, D)]."""
        return self.cell.run(win[:, -1])


def predict_lstm(state: dict, inputs: np.ndarray, n_out: int, *, look_back: int = 20, hidden: int = 64,
                 layers: int = 3, threads="auto", mode: str = "windowed") -> np.ndarray:
    """Outputs [shape=(T, n_out)] for a whole normalised input sequence [shape=(T, D)]."""
    run = LSTMRunner(state, inputs.shape[1], n_out, hidden=hidden, layers=layers, threads=threads, mode=mode)
    return run(windows(np.asarray(inputs, dtype=np.float32), look_back))
