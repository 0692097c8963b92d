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

__all__ = ["windows", "train_lstm", "predict_lstm", "build_network", "has_skip", "torch_settings",
           "LSTMRunner", "cached_runner", "CellRunner", "resolve_threads", "MODES", "training_runs", "reservoir_state",
           "reservoir_features", "fit_readout"]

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


def build_network(n_in: int, n_out: int, hidden: int = 64, layers: int = 3, dropout: float = 0.0,
                  skip: bool = False):
    """LSTM (batch first) -> linear -> tanh, as a torch module (`dropout` between LSTM layers).

    With `skip` the output is ``skip(x_t) + head(h_t)``, no tanh: a linear map of the frame's
    inputs plus the LSTM's correction, trained together (:func:`train_lstm`'s ``skip_init``
    starts it at a ridge fit with a zero correction). The windowed pass has no skip path.
    """
    import torch
    from torch import nn

    class SingingLSTM(nn.Module):
        def __init__(self):
            super().__init__()
            self.lstm = nn.LSTM(n_in, hidden, num_layers=layers, batch_first=True,
                                dropout=dropout if layers > 1 else 0.0)
            self.head = nn.Linear(hidden, n_out)
            self.skip = nn.Linear(n_in, n_out) if skip else None

        def forward(self, x):
            if self.skip is not None:
                raise ValueError("a network with a skip path runs stateful (sequence), not windowed")
            y, _ = self.lstm(x)
            return torch.tanh(self.head(y[:, -1]))

        def sequence(self, x, state=None, lstm_x=None):
            """Outputs at every step [shape=(B, T, n_out)] and the final (h, c); `lstm_x`: other
            inputs for the LSTM alone (training's noisy copy), the skip path reading `x`."""
            y, state = self.lstm(x if lstm_x is None else lstm_x, state)
            if self.skip is not None:
                return self.skip(x) + self.head(y), state
            return torch.tanh(self.head(y)), state

    return SingingLSTM()


def has_skip(state: dict) -> bool:
    """Whether a state dict is of a network with a linear skip path (:func:`build_network`)."""
    return "skip.weight" in state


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
               mode: str = "windowed", skip_init=None, skip_lr: float = 0.1, input_noise: float = 0.0,
               monitor=None, on_progress=None) -> tuple[dict, dict]:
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
    skip_init : (np.ndarray [shape=(D + 1, K)]) or None
        a linear fit ``[x 1] coef ~= y`` (e.g. ridge on the training frames): the network gets
        a linear skip path (:func:`build_network`) started at it, with the LSTM's head at zero,
        so training starts from the linear fit's predictions; with `held_out`, that start is
        epoch 0 of the early stopping (``best_epoch`` 0: the linear fit alone was best).
        Stateful mode only.
    skip_lr : float
        the skip path's learning rate as a fraction of `lr`: Adam moves every weight by about
        its learning rate per step whatever its gradient, and the skip path's D x K weights
        moving at the LSTM's rate undo the linear fit in a few steps (0 keeps it fixed).
    input_noise : float
        standard deviation of Gaussian noise added to the LSTM's inputs in each training chunk
        (normalised units; the skip path reads them clean), drawn from the seeded generator.
        Stateful mode only; 0: none.
    monitor : callable(net) -> float, or None
        evaluated (no gradients, eval mode) after each epoch, e.g. the loss on a test take, for
        learning curves; recorded in ``history["monitor"]``, it does not steer training.
    on_progress : callable(done) or None
        called after each epoch.

    Returns
    -------
    state : dict of np.ndarray
        the network's state dict.
    history : dict
        ``loss`` per epoch [list], ``val_loss`` per epoch [list] (empty without
        `held_out`; with `skip_init` its first entry is epoch 0, the linear start), ``best_epoch`` (1-based), ``seconds``.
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
        net = build_network(xs[0].shape[1], ys[0].shape[1], hidden, layers, dropout, skip=skip_init is not None)
        if skip_init is not None:
            if mode != "stateful":
                raise ValueError("skip_init: the skip path needs mode='stateful'")
            coef = np.asarray(skip_init, dtype=np.float32)
            with torch.no_grad():
                net.skip.weight.copy_(torch.from_numpy(np.ascontiguousarray(coef[:-1].T)))
                net.skip.bias.copy_(torch.from_numpy(coef[-1]))
                net.head.weight.zero_()
                net.head.bias.zero_()
        if skip_init is None:
            opt = torch.optim.Adam(net.parameters(), lr=lr, weight_decay=weight_decay)
        else:
            rest = [p for n, p in net.named_parameters() if not n.startswith("skip.")]
            opt = torch.optim.Adam([{"params": rest}, {"params": list(net.skip.parameters()), "lr": lr * skip_lr,
                                                        "weight_decay": 0.0}], lr=lr, weight_decay=weight_decay)
        if mode == "windowed":
            run_epoch, val_loss = _windowed_epoch(torch, net, opt, xs, ys, val, look_back, batch, gen)
        else:
            run_epoch, val_loss = _stateful_epoch(torch, net, opt, xs, ys, masks, look_back, batch, gen,
                                                  input_noise)
        losses, val_losses, monitored = [], [], []
        best, best_epoch = None, epochs
        t0 = time.perf_counter()
        if skip_init is not None and val.any():
            net.eval()
            with torch.no_grad():
                val_losses.append(val_loss())
            best, best_epoch = _to_numpy_state(net), 0
        for epoch in range(epochs):
            net.train()
            losses.append(run_epoch())
            if val.any():
                net.eval()
                with torch.no_grad():
                    val_losses.append(val_loss())
                if best is None or val_losses[-1] < min(val_losses[:-1]):
                    best, best_epoch = _to_numpy_state(net), epoch + 1
            if monitor is not None:
                net.eval()
                with torch.no_grad():
                    monitored.append(float(monitor(net)))
            if on_progress is not None:
                on_progress(epoch + 1)
            if val.any() and epoch + 1 - best_epoch >= patience:
                break
        state = best if best is not None else _to_numpy_state(net)
        return state, {"loss": losses, "val_loss": val_losses, "monitor": monitored, "best_epoch": best_epoch,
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


def _stateful_epoch(torch, net, opt, xs, ys, masks, chunk, batch, gen, input_noise=0.0):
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
            xc = X[:, s:s + chunk]
            noisy = xc + input_noise * torch.randn(xc.shape, generator=gen) if input_noise else None
            out, state = net.sequence(xc, state, noisy)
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
        n_in = int(np.shape(state["lstm.weight_ih_l0"])[1])     # a stacked-input network's own width
        self.net = build_network(n_in, n_out, hidden, layers, skip=has_skip(state))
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


_RUNNERS: dict = {}


def cached_runner(state: dict, n_in: int, n_out: int, *, hidden: int, layers: int, threads: int = 1,
                  mode: str = "windowed") -> "LSTMRunner":
    """:class:`LSTMRunner` of a state dict, kept for the next call with the same arrays (a
    prediction rebuilt the torch module and loaded its weights each time: a fifth of an offline
    3-minute song). Keyed by the arrays' identity, which the cache holds, so a key is never reused
    for other weights; the last few state dicts are kept."""
    key = (tuple(sorted((k, id(v)) for k, v in state.items())), n_in, n_out, hidden, layers,
           resolve_threads(threads), mode)
    with _TORCH_LOCK:
        hit = _RUNNERS.pop(key, None)
        if hit is None:
            hit = (list(state.values()), LSTMRunner(state, n_in, n_out, hidden=hidden, layers=layers,
                                                     threads=resolve_threads(threads), mode=mode))
        _RUNNERS[key] = hit
        while len(_RUNNERS) > 4:
            _RUNNERS.pop(next(iter(_RUNNERS)))
    return hit[1]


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


def reservoir_state(n_in: int, n_out: int, *, hidden: int = 256, seed: int = 0, fps: float = 30.0,
                    timescales_s=(0.05, 2.0), input_scale: float = 1.0, recurrent_scale: float = 0.5) -> dict:
    """A one-layer LSTM with fixed random weights made to remember (an echo-state reservoir), as a
    state dict of :func:`build_network` with a skip path (head and skip at zero).

    Each unit is a leaky integrator of a random nonlinear mix of the inputs: its forget gate's bias
    makes it forget with a time constant ``tau`` (log-spaced over `timescales_s`, at `fps`) and its
    input gate's bias lets in about ``1 / tau`` of the new value per frame, so the cell is a moving
    average over about ``tau`` whose gates still depend on the inputs (products of features, as a
    loud note's start). The readout (:func:`fit_readout`) is then a ridge regression: on a minute
    of data, where a network trained end to end learns the training take by heart, only the
    readout's ``(D + H + 1) x K`` weights are fitted, in closed form.

    Parameters
    ----------
    n_in, n_out : int
        inputs (the network's, e.g. stacked frames) and outputs.
    hidden : int
        units.
    seed : int
        seeds the random weights.
    fps : float
        frame rate, for the time constants.
    timescales_s : (float, float)
        shortest and longest memory (s).
    input_scale, recurrent_scale : float
        standard deviation of the input weights times ``sqrt(n_in)``, of the recurrent weights
        times ``sqrt(hidden)``.

    Returns
    -------
    state : dict of np.ndarray [float32]
        ``lstm.weight_ih_l0`` [shape=(4H, n_in)], ``lstm.weight_hh_l0`` [shape=(4H, H)], biases,
        ``head.*``, ``skip.*``.
    """
    rng = np.random.default_rng([int(seed), 0x5e5e])
    H = int(hidden)
    tau = np.exp(rng.permutation(np.linspace(np.log(timescales_s[0] * fps), np.log(timescales_s[1] * fps), H)))
    tau = np.maximum(tau, 1.0 + 1e-3)
    logit = lambda p: np.log(p / (1.0 - p))  # noqa: E731
    b = np.zeros(4 * H)                                  # torch's gate order: i, f, g, o
    b[:H] = logit(np.clip(1.0 / tau, 1e-4, 1 - 1e-4))
    b[H:2 * H] = logit(np.clip(1.0 - 1.0 / tau, 1e-4, 1 - 1e-4))
    b[2 * H:3 * H] = rng.normal(0.0, 0.5, H)
    b[3 * H:] = 2.0
    w_ih = rng.normal(0.0, input_scale / np.sqrt(max(n_in, 1)), (4 * H, n_in))
    w_hh = rng.normal(0.0, recurrent_scale / np.sqrt(H), (4 * H, H))
    f32 = lambda a: np.ascontiguousarray(a, dtype=np.float32)  # noqa: E731
    return {"lstm.weight_ih_l0": f32(w_ih), "lstm.weight_hh_l0": f32(w_hh), "lstm.bias_ih_l0": f32(b),
            "lstm.bias_hh_l0": f32(np.zeros(4 * H)), "head.weight": f32(np.zeros((n_out, H))),
            "head.bias": f32(np.zeros(n_out)), "skip.weight": f32(np.zeros((n_out, n_in))),
            "skip.bias": f32(np.zeros(n_out))}


def reservoir_features(state: dict, xs) -> list:
    """The LSTM's hidden states [shape=(T_i, H)] of each take [shape=(T_i, D)] run from the zero state."""
    import torch

    run = LSTMRunner(state, 0, len(state["head.bias"]), hidden=int(np.shape(state["lstm.weight_hh_l0"])[1]),
                     layers=1, threads=1, mode="stateful")
    out = []
    with torch_settings(1, deterministic=None), torch.inference_mode():
        for x in xs:
            h, _ = run.net.lstm(torch.from_numpy(np.ascontiguousarray(x, dtype=np.float32))[None])
            out.append(h[0].numpy().astype(np.float64))
    return out


def fit_readout(state: dict, xs, ys, masks, alphas) -> tuple[dict, list, float]:
    """The reservoir's readout: ridge from ``[x_t, h_t]`` to the targets (:func:`reservoir_state`).

    Each output gets the penalty with the lowest error on the `masks` frames (fitted on the
    others): a channel the inputs predict well (a brow that follows the pitch) wants little
    penalty, one that is mostly chance (blinks) a large one. Then every output is refitted on
    every frame with its penalty. Returns the state with ``head`` and ``skip`` set, the penalty
    per output [list] and the held-out MSE with those penalties.
    """
    from .mouth import ridge_solve

    hs = reservoir_features(state, xs)
    A = [np.hstack([np.asarray(x, dtype=np.float64), h]) for x, h in zip(xs, hs)]
    Y = [np.asarray(y, dtype=np.float64) for y in ys]
    Yv = np.concatenate([y[m] for y, m in zip(Y, masks)])
    errs = []
    for a in alphas:
        c = ridge_solve([a_[~m] for a_, m in zip(A, masks)], [y[~m] for y, m in zip(Y, masks)], a)
        pv = np.concatenate([a_[m] @ c[:-1] + c[-1] for a_, m in zip(A, masks)])
        errs.append(np.mean((pv - Yv) ** 2, axis=0))
    errs = np.array(errs)                               # [alphas, K]
    pick = np.argmin(errs, axis=0)
    coef = np.zeros((A[0].shape[1] + 1, Yv.shape[1]))
    for j in np.unique(pick):
        cols = pick == j
        coef[:, cols] = ridge_solve(A, [y[:, cols] for y in Y], alphas[j])
    D = np.shape(xs[0])[1]
    out = dict(state)
    out["skip.weight"] = np.ascontiguousarray(coef[:D].T, dtype=np.float32)
    out["head.weight"] = np.ascontiguousarray(coef[D:-1].T, dtype=np.float32)
    out["skip.bias"] = np.asarray(coef[-1], dtype=np.float32)
    out["head.bias"] = np.zeros_like(out["skip.bias"])
    return out, [float(alphas[j]) for j in pick], float(errs[pick, np.arange(len(pick))].mean())
