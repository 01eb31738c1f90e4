"""Training the paper's GRU RTT predictor (Section IV-B) with PyTorch; the only torch importer.

Why not ``torch.nn.GRU``: PyTorch's GRU computes the candidate as
``tanh(W_in x + b_in + r * (W_hn h + b_hn))`` (reset applied *after* the recurrent matmul, as
Keras' ``reset_after=True``), whereas the paper's eq. (23) is ``tanh(W_h R + U_h (r * h) + b_h)``
(reset *before* the matmul, no recurrent bias). The two are different functions of the weights,
so :class:`PaperGRUCell` implements (21)-(24) literally, and the numpy runtime
(:mod:`wncs_design.runtime.gru_cell`) reproduces it (test: agreement to 1e-6 and better).

Training as in the paper: inputs R[k] = [RTT[k-1], .., RTT[k-5]], windows of tau = 50 inputs
from h = 0, target RTT[k] (26), MSE, AMSGrad (``Adam(amsgrad=True)``) lr 1e-3, batch 1024,
chronological 80/20 split of every series (training / validation). The paper ran 10,000
epochs; here ``epochs`` (default 30), early stopping on the validation MSE (``patience``) and a
wall-clock limit keep a model within minutes on two CPU cores. Seeds make runs repeatable
(``torch.manual_seed``, a seeded shuffling generator, deterministic algorithms).
Beyond the paper, ``TrainConfig.level_alpha`` > 0 trains the cell on the RTT relative to a
running level (inputs and target; :func:`wncs_design.formats.predictor.relative_to_level`).
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..errors import DataError, DependencyError
from ..formats.predictor import NodeModel, relative_to_level
from ..runtime.gru_cell import GruParams
from .series import RttSeries, split_index

INSTALL_HINT = "install with pip install 'wncs[rtt]'"


def _torch():
    try:
        import torch
    except ImportError:
        raise DependencyError(f"PyTorch is needed to train the RTT predictor: {INSTALL_HINT}"
                              ) from None
    return torch


_CLASSES: dict[str, Any] = {}


def paper_gru_classes() -> tuple[type, type]:
    """(PaperGRUCell, PaperGRU) nn.Module classes, built on first use (torch is optional)."""
    if _CLASSES:
        return _CLASSES["cell"], _CLASSES["net"]
    torch = _torch()
    nn = torch.nn

    class PaperGRUCell(nn.Module):
        """Eq. (21)-(24): reset applied before U_h. Weights as in the paper (W_*, U_*, b_*)."""

        def __init__(self, n_lags: int, hidden: int) -> None:
            super().__init__()
            self.n_lags, self.hidden = n_lags, hidden
            k = 1.0 / np.sqrt(hidden)
            u = lambda *s: nn.Parameter(torch.empty(*s).uniform_(-k, k))  # noqa: E731
            self.W = u(3 * hidden, n_lags)          # [W_r; W_z; W_h]
            self.b = u(3 * hidden)                  # [b_r; b_z; b_h]
            self.U_rz = u(2 * hidden, hidden)       # [U_r; U_z]
            self.U_h = u(hidden, hidden)

        def project(self, X):
            """W_* R + b_* for a whole sequence at once: (B, T, L) -> (B, T, 3n)."""
            return X @ self.W.T + self.b

        def forward(self, P_t, h):
            n = self.hidden
            g = torch.sigmoid(P_t[:, : 2 * n] + h @ self.U_rz.T)     # (21), (22)
            r, z = g[:, :n], g[:, n:]
            h_tilde = torch.tanh(P_t[:, 2 * n:] + (r * h) @ self.U_h.T)   # (23)
            return z * h + (1.0 - z) * h_tilde                          # (24)

    class PaperGRU(nn.Module):
        """Window model: h = 0, tau steps of the cell, y = V h + c (25)."""

        def __init__(self, n_lags: int = 5, hidden: int = 120) -> None:
            super().__init__()
            self.cell = PaperGRUCell(n_lags, hidden)
            self.out = nn.Linear(hidden, 1)

        def forward(self, X):
            # unbind, not P[:, t]: the backward of 50 selects would zero-fill 50 full-size grads
            Ps = self.cell.project(X).unbind(1)
            h = X.new_zeros(X.shape[0], self.cell.hidden)
            for P_t in Ps:
                h = self.cell(P_t, h)
            return self.out(h)[:, 0]

        def to_params(self) -> GruParams:
            n = self.cell.hidden
            W = self.cell.W.detach().cpu().double().numpy()
            b = self.cell.b.detach().cpu().double().numpy()
            Urz = self.cell.U_rz.detach().cpu().double().numpy()
            return GruParams(W_r=W[:n], W_z=W[n:2 * n], W_h=W[2 * n:], U_r=Urz[:n],
                             U_z=Urz[n:], U_h=self.cell.U_h.detach().cpu().double().numpy(),
                             b_r=b[:n], b_z=b[n:2 * n], b_h=b[2 * n:],
                             V=self.out.weight.detach().cpu().double().numpy()[0],
                             c=float(self.out.bias.detach().cpu().double().numpy()[0]))

        @classmethod
        def from_params(cls, p: GruParams, dtype=None) -> PaperGRU:
            net = cls(p.n_lags, p.hidden)
            if dtype is not None:
                net = net.to(dtype)      # before copying: float64 weights stay float64
            with torch.no_grad():
                net.cell.W.copy_(torch.from_numpy(np.concatenate([p.W_r, p.W_z, p.W_h])))
                net.cell.b.copy_(torch.from_numpy(np.concatenate([p.b_r, p.b_z, p.b_h])))
                net.cell.U_rz.copy_(torch.from_numpy(np.concatenate([p.U_r, p.U_z])))
                net.cell.U_h.copy_(torch.from_numpy(p.U_h))
                net.out.weight.copy_(torch.from_numpy(p.V[None, :]))
                net.out.bias.copy_(torch.tensor([p.c], dtype=torch.float64))
            return net

    _CLASSES.update(cell=PaperGRUCell, net=PaperGRU)
    return PaperGRUCell, PaperGRU


def torch_window_predict(p: GruParams, X: np.ndarray, double: bool = True) -> np.ndarray:
    """y_GRU of windows X (B, tau, n_lags) with the torch module (float64 or float32)."""
    torch = _torch()
    _, Net = paper_gru_classes()
    dtype = torch.float64 if double else torch.float32
    net = Net.from_params(p, dtype)
    with torch.no_grad():
        return net(torch.from_numpy(np.asarray(X)).to(dtype)).double().numpy()


@dataclass
class TrainConfig:
    hidden: int = 120
    tau: int = 50
    n_lags: int = 5
    epochs: int = 30
    batch: int = 1024
    lr: float = 1e-3
    train_fraction: float = 0.8
    patience: int = 5
    time_limit_s: float | None = None
    max_train_windows: int | None = None   # per epoch, a random subset (None: all)
    max_val_windows: int | None = 8192     # a fixed evenly spaced subset (None: all)
    seed: int = 0
    threads: int | None = None
    #: "robust": offset = median, scale = 1.4826 MAD (outliers cannot move them); "mean-std": the
    #: training parts' mean and standard deviation (the first shipped predictor)
    scaling: str = "robust"
    #: training inputs and targets clipped to offset +- clip * scale (None: no clipping), so a
    #: few huge RTTs (losses held for 0.5 s) cannot dominate the MSE
    clip: float | None = 8.0
    #: 0: the paper's next-sample target (26); H > 0: the loss is on y_GRU[k+H], the prediction
    #: after H feedback steps of the Section IV-B rollout (what the controller uses), trained
    #: through the rollout (H + 1 windows per sample: about H + 1 times the cost per epoch)
    rollout: int = 0
    #: weight of the squared error where the prediction is below the target (under-prediction
    #: of the RTT, hence of the horizon); 1: MSE (26); > 1 prefers over- to under-prediction
    under_weight: float = 1.0
    #: torch device ("cuda" or "cpu"; None: cuda when available, else cpu)
    device: str | None = None
    #: 0: the cell sees the RTT (offset fixed from the training data); 0 < a <= 1: the RTT
    #: relative to the running level l[t+1] = l[t] + a (RTT[t] - l[t]) (1: differences), so
    #: RTT levels absent from training stay in range (wncs_design.formats.predictor)
    level_alpha: float = 0.0


def input_scaling(x: np.ndarray, how: str = "robust", h_ms: float = 5.0) -> tuple[float, float]:
    """(offset_ms, scale_ms) of the GRU input x' = (RTT - offset) / scale from training data x
    (ms); "robust": median and 1.4826 MAD, at least one sample period h_ms (quantized RTTs)."""
    if how == "robust":
        med = float(np.median(x))
        return med, float(max(1.4826 * np.median(np.abs(x - med)), h_ms))
    if how == "mean-std":
        return float(np.mean(x)), float(max(np.std(x), 1e-3))
    raise ValueError(f"scaling must be 'robust' or 'mean-std', got {how!r}")


def _window_targets(tau: int, n_lags: int, lo: int, hi: int) -> np.ndarray:
    """Target indices t (window inputs R[t-tau+1..t] need samples t-tau-n_lags+1 .. t-1)."""
    first = tau + n_lags - 1
    return np.arange(max(lo, first), hi)


def train_node(series: Sequence[RttSeries], cfg: TrainConfig, name: str = "node1",
               node: int = 1, progress: bool | None = None,
               log: Callable[[str], None] | None = None,
               init: NodeModel | None = None) -> NodeModel:
    """Train one node's predictor on one or more series; returns a NodeModel (float64).

    init: continue from this model's weights and input scaling (fine-tuning, longer runs in
    several sittings); its hidden size, tau, n_lags and running level (level_alpha, clip)
    override ``cfg``'s.
    """
    torch = _torch()
    from tqdm.auto import tqdm

    _, Net = paper_gru_classes()
    if not series:
        raise DataError("no training series")
    h_s = series[0].h_s
    if any(abs(s.h_s - h_s) > 1e-12 for s in series):
        raise DataError("training series are on different control periods")
    torch.manual_seed(cfg.seed)
    dev = torch.device(cfg.device or ("cuda" if torch.cuda.is_available() else "cpu"))
    if dev.type == "cuda":
        import os

        os.environ.setdefault("CUBLAS_WORKSPACE_CONFIG", ":4096:8")   # deterministic cuBLAS
    if cfg.threads:
        torch.set_num_threads(int(cfg.threads))
    torch.use_deterministic_algorithms(True)
    gen = torch.Generator().manual_seed(cfg.seed)

    if init is not None:
        from dataclasses import replace

        cfg = replace(cfg, hidden=init.params.hidden, tau=init.tau, n_lags=init.params.n_lags,
                      level_alpha=init.level_alpha,
                      clip=cfg.clip if init.input_clip is None else init.input_clip)
    if not 0.0 <= cfg.level_alpha <= 1.0:
        raise ValueError(f"level_alpha must be in [0, 1], got {cfg.level_alpha}")
    alpha = float(cfg.level_alpha)
    zs = [relative_to_level(s.x_ms, alpha) for s in series]     # the series the cell sees
    if init is not None:
        offset, scale = init.offset_ms, init.scale_ms
    else:                                   # scaling from the training parts only
        tr_parts = [z[: split_index(len(z), cfg.train_fraction)] for z in zs]
        offset, scale = input_scaling(np.concatenate(tr_parts), cfg.scaling, 1000.0 * h_s)
    xs, tr_idx, va_idx, base = [], [], [], 0
    for s, zr in zip(series, zs, strict=True):
        n = len(s.x_ms)
        sp = split_index(n, cfg.train_fraction)
        H = cfg.rollout
        tr_idx.append(base + _window_targets(cfg.tau, cfg.n_lags, 0, sp - H))
        va_idx.append(base + _window_targets(cfg.tau, cfg.n_lags, sp, n - H))
        z = (zr - offset) / scale
        xs.append(z if cfg.clip is None else np.clip(z, -cfg.clip, cfg.clip))
        base += n
    x = torch.from_numpy(np.concatenate(xs).astype(np.float32)).to(dev)
    tr = torch.from_numpy(np.concatenate(tr_idx)).to(dev)
    va = torch.from_numpy(np.concatenate(va_idx)).to(dev)
    if cfg.max_val_windows and len(va) > cfg.max_val_windows:
        va = va[torch.from_numpy(np.linspace(0, len(va) - 1, cfg.max_val_windows).astype(np.int64)
                                 ).to(dev)]
    if len(tr) == 0 or len(va) == 0:
        raise DataError(f"series too short for tau = {cfg.tau}: need more than "
                        f"{(cfg.tau + cfg.n_lags) / (1 - cfg.train_fraction):.0f} samples")
    L, tau = cfg.n_lags, cfg.tau
    offs = (torch.arange(tau)[:, None] - tau + 1 - 1 - torch.arange(L)[None, :]).to(dev)
    # rollout: buffer x[t - tau - L + 1 .. t - 1] (oldest first), window lags buf[i + L - 1 - l]
    boffs = torch.arange(-(tau + L - 1), 0, device=dev)
    lagidx = (torch.arange(tau)[:, None] + L - 1 - torch.arange(L)[None, :]).to(dev)

    # With a running level (alpha > 0) the rollout's RTT error is not the error of its last z:
    # RTT^[t+H] - RTT[t+H] = alpha sum_{i<H} (z^_i - z_i) + (z^_H - z_H) (the level follows the
    # predicted z), so the rollout loss compares that combination of predictions and targets.
    wts = torch.full((cfg.rollout + 1,), alpha, device=dev)
    wts[-1] = 1.0

    def batch(idx):
        if cfg.rollout:
            if alpha > 0.0:
                return x[idx[:, None] + boffs[None]], \
                    x[idx[:, None] + torch.arange(cfg.rollout + 1, device=dev)[None]] @ wts
            return x[idx[:, None] + boffs[None]], x[idx + cfg.rollout]
        return x[idx[:, None, None] + offs[None]], x[idx]

    def predict(Xb):
        if not cfg.rollout:
            return net(Xb)
        buf, ys = Xb, []
        for _ in range(cfg.rollout + 1):          # Section IV-B: prediction fed back as a lag
            y = net(buf[:, lagidx])
            ys.append(y)
            buf = torch.cat([buf[:, 1:], y[:, None]], dim=1)
        return torch.stack(ys, dim=1) @ wts if alpha > 0.0 else y

    net = Net(cfg.n_lags, cfg.hidden) if init is None else \
        Net.from_params(init.params).to(torch.float32)
    net = net.to(dev)
    opt = torch.optim.Adam(net.parameters(), lr=cfg.lr, amsgrad=True)

    def lossf(pred, y, reduce=True):
        e2 = (pred - y) ** 2
        if cfg.under_weight != 1.0:
            e2 = torch.where(pred < y, cfg.under_weight * e2, e2)
        return e2.mean() if reduce else e2.sum()

    def evaluate(idx) -> float:
        net.eval()
        tot = 0.0
        with torch.no_grad():
            for i in range(0, len(idx), 8192):
                Xb, yb = batch(idx[i:i + 8192])
                tot += float(lossf(predict(Xb), yb, reduce=False))
        net.train()
        return tot / len(idx)

    best, best_state, best_epoch, bad = np.inf, None, 0, 0
    history: list[tuple[float, float]] = []
    t0 = time.monotonic()
    enabled = sys.stderr.isatty() if progress is None else progress
    bar = tqdm(range(cfg.epochs), desc=f"train {name} (hidden {cfg.hidden})", file=sys.stderr,
               disable=not enabled)
    stopped = "epochs"
    for epoch in bar:
        perm = tr[torch.randperm(len(tr), generator=gen).to(dev)]
        if cfg.max_train_windows:
            perm = perm[: cfg.max_train_windows]
        tot = 0.0
        for i in range(0, len(perm), cfg.batch):
            Xb, yb = batch(perm[i:i + cfg.batch])
            opt.zero_grad()
            loss = lossf(predict(Xb), yb)
            loss.backward()
            opt.step()
            tot += float(loss.detach()) * len(yb)
        tr_mse = tot / len(perm)
        va_mse = evaluate(va)
        history.append((tr_mse, va_mse))
        bar.set_postfix(train=f"{tr_mse:.4f}", val=f"{va_mse:.4f}")
        if log:
            log(f"epoch {epoch + 1}: train MSE {tr_mse:.5f}, val MSE {va_mse:.5f} (scaled)")
        if va_mse < best:
            best, best_epoch, bad = va_mse, epoch + 1, 0
            best_state = {k: v.detach().clone() for k, v in net.state_dict().items()}
        else:
            bad += 1
            if bad >= cfg.patience:
                stopped = "early_stopping"
                break
        if cfg.time_limit_s is not None and time.monotonic() - t0 > cfg.time_limit_s:
            stopped = "time_limit"
            break
    bar.close()
    net.load_state_dict(best_state)
    training = {
        "epochs_run": len(history), "epochs_max": cfg.epochs, "best_epoch": best_epoch,
        "stopped_by": stopped, "val_mse_scaled": best,
        "train_mse_scaled": history[best_epoch - 1][0], "val_rmse_ms": float(np.sqrt(best)) * scale,
        "seed": cfg.seed, "scaling": cfg.scaling, "level_alpha": alpha,
        "clip": "none" if cfg.clip is None else cfg.clip,
        "lr": cfg.lr, "batch": cfg.batch, "optimizer": "Adam(amsgrad=True)",
        "loss": ("MSE (26)" if cfg.under_weight == 1.0 else
                 f"squared error, under-prediction weighted {cfg.under_weight:g}")
        + (f", on y_GRU[k+{cfg.rollout}] through the rollout" if cfg.rollout else
           ", next sample"), "rollout": cfg.rollout, "under_weight": cfg.under_weight,
        "device": str(dev), "train_fraction": cfg.train_fraction, "patience": cfg.patience,
        "train_windows": int(len(tr)), "val_windows": int(len(va)),
        "wall_s": round(time.monotonic() - t0, 2), "torch": str(torch.__version__),
        "history_train_mse": np.array([a for a, _ in history]),
        "history_val_mse": np.array([b for _, b in history]),
        "series": [f"{s.source}:{s.column}" for s in series],
        "init": "none" if init is None else f"continued from a model trained "
                f"{init.training.get('epochs_run', '?')} epochs",
        "epochs_before": 0 if init is None else int(init.training.get("epochs_run", 0))
        + int(init.training.get("epochs_before", 0)),
        "series_sha256": [s.sha256 for s in series],
    }
    return NodeModel(name=name, params=net.to_params(), tau=cfg.tau, offset_ms=offset,
                     scale_ms=scale, sample_period_ms=1000.0 * h_s, node=node,
                     rtt_doubled=any(s.doubled for s in series), training=training,
                     level_alpha=alpha, input_clip=cfg.clip if alpha > 0.0 else None)
