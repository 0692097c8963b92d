"""The singing-face network of seed section 4.3: a unidirectional LSTM over a look-back window.

Seed defaults, every one a parameter: 3 layers, hidden size 64, look-back 20 frames, batch
200, 200 epochs, Adam, tanh on the output layer, L2 (mean squared error) loss. The output
for frame ``t`` is read from the last step of the window ``t - L + 1 .. t``; before the
first frame the window repeats frame 0, so the stream and the offline pass agree from
the first frame on.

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
           "LSTMRunner", "resolve_threads"]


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

    return SingingLSTM()


def _to_numpy_state(net) -> dict:
    return {k: v.detach().cpu().numpy().copy() for k, v in net.state_dict().items()}


def train_lstm(inputs, targets, *, look_back: int = 20, hidden: int = 64, layers: int = 3,
               batch: int = 200, epochs: int = 200, lr: float = 1e-3, weight_decay: float = 0.0,
               dropout: float = 0.0, seed: int = 0, threads="auto", held_out=None, patience: int = 20,
               on_progress=None) -> tuple[dict, dict]:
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

    X = np.concatenate([windows(np.asarray(x, dtype=np.float32), look_back) for x in inputs])
    Y = np.concatenate([np.asarray(y, dtype=np.float32) for y in targets])
    if len(X) != len(Y):
        raise ValueError(f"{len(X)} input frames for {len(Y)} target frames")
    val = np.zeros(len(X), dtype=bool) if held_out is None else np.concatenate([np.asarray(m, bool) for m in held_out])
    if val.all():
        raise ValueError("every frame is held out: nothing to train on")
    with torch_settings(threads) as torch:
        torch.manual_seed(seed)
        gen = torch.Generator().manual_seed(seed)
        net = build_network(X.shape[2], Y.shape[1], hidden, layers, dropout)
        opt = torch.optim.Adam(net.parameters(), lr=lr, weight_decay=weight_decay)
        Xt, Yt = torch.from_numpy(np.ascontiguousarray(X[~val])), torch.from_numpy(Y[~val])
        Xv, Yv = torch.from_numpy(np.ascontiguousarray(X[val])), torch.from_numpy(Y[val])
        losses, val_losses = [], []
        best, best_epoch = None, epochs
        t0 = time.perf_counter()
        for epoch in range(epochs):
            net.train()
            order = torch.randperm(len(Xt), generator=gen)
            total = 0.0
            for s in range(0, len(order), batch):
                idx = order[s:s + batch]
                opt.zero_grad()
                loss = torch.mean((net(Xt[idx]) - Yt[idx]) ** 2)
                loss.backward()
                opt.step()
                total += float(loss.detach()) * len(idx)
            losses.append(total / len(order))
            if len(Xv):
                net.eval()
                with torch.no_grad():
                    val_losses.append(float(torch.mean((net(Xv) - Yv) ** 2)))
                if best is None or val_losses[-1] < min(val_losses[:-1]):
                    best, best_epoch = _to_numpy_state(net), epoch + 1
            if on_progress is not None:
                on_progress(epoch + 1)
            if len(Xv) and epoch + 1 - best_epoch >= patience:
                break
        state = best if best is not None else _to_numpy_state(net)
        return state, {"loss": losses, "val_loss": val_losses, "best_epoch": best_epoch,
                       "seconds": time.perf_counter() - t0}


class LSTMRunner:
    """A network rebuilt from a numpy state dict, for repeated prediction (offline and stream)."""

    def __init__(self, state: dict, n_in: int, n_out: int, *, hidden: int, layers: int, threads: int = 1):
        import torch

        self.threads = threads
        self.net = build_network(n_in, n_out, hidden, layers)
        self.net.load_state_dict({k: torch.from_numpy(np.asarray(v)) for k, v in state.items()})
        self.net.eval()

    def __call__(self, win: np.ndarray, chunk: int = 4096) -> np.ndarray:
        """Outputs [shape=(N, n_out)] for windows [shape=(N, L, D)]."""
        import torch

        with torch_settings(self.threads, deterministic=None), torch.inference_mode():
            outs = [self.net(torch.from_numpy(np.ascontiguousarray(win[s:s + chunk], dtype=np.float32))).numpy()
                    for s in range(0, len(win), chunk)]
        return np.concatenate(outs) if outs else np.zeros((0, self.net.head.out_features), np.float32)


def predict_lstm(state: dict, inputs: np.ndarray, n_out: int, *, look_back: int = 20, hidden: int = 64,
                 layers: int = 3, threads="auto") -> np.ndarray:
    """Outputs [shape=(T, n_out)] for a whole normalised input sequence [shape=(T, D)]."""
    run = LSTMRunner(state, inputs.shape[1], n_out, hidden=hidden, layers=layers, threads=threads)
    return run(windows(np.asarray(inputs, dtype=np.float32), look_back))
