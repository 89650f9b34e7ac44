"""Training Net1 (autoencoder) then Net2 (encoder + 5→3 head), CPU only, seeded.

Protocols:

``paper``
    As written in the paper: Adam, lr 1e-3, batch 64, 300 epochs of Net1 on every training
    window, then 300 epochs of Net2 with the encoder frozen. (Hours on a laptop CPU.)

``default``
    Same architecture and the same two stages, tuned to reach the goals in about a minute:
    Net1 starts at the best linear autoencoder (loss-weighted PCA in the linear shortcuts,
    see :func:`shared.behaviour.nets.init_pca`), then trains with batch 512, lr 3e-3 with cosine decay,
    at most ``net1_epochs`` (10) epochs of at most ``net1_windows_per_epoch`` (60 000) randomly
    drawn training windows each, early stopping on the validation reconstruction loss (best
    weights kept); then Net2's head on the frozen encoder's latents (class-balanced, 20 epochs,
    lr 1e-2, best validation accuracy kept). An optional joint fine-tuning stage (encoder +
    head + decoder, cross-entropy + reconstruction loss so Net1 stays consistent) exists
    (``finetune_epochs``), off by default: the frozen encoder already reaches the goals.

The reconstruction loss is a per-channel weighted MSE in standardised units whose weights
make it Σ_c (error_c / paper_RMSE_c)² (``loss_weights="goal"``), i.e. every feature is
pushed towards its paper target in original units.

Net1 learns from every training window (labels are not needed, ambiguous ones included);
Net2 learns from labelled, class-balanced training windows. Validation windows (held-out
paths) select the epoch; test windows are never touched here.
"""

from __future__ import annotations

import copy
import math
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
import torch
from torch import nn

from shared.behaviour.dataset import TRAIN, VAL, WindowDataset
from shared.behaviour.nets import BehaviourNet, NetConfig, init_pca


class TrainingError(RuntimeError):
    """Training cannot run (empty splits, bad protocol)."""


@dataclass(frozen=True)
class TrainConfig:
    protocol: str = "default"
    seed: int = 0
    threads: int = 1
    loss_weights: str = "goal"  # "goal": channel weights ∝ (std / paper RMSE)², "uniform": plain MSE
    net1_epochs: int = 10
    net1_batch: int = 512
    net1_lr: float = 3e-3
    net1_windows_per_epoch: int = 60_000
    net1_patience: int = 8
    net2_epochs: int = 20
    net2_batch: int = 512
    net2_lr: float = 1e-2
    finetune_epochs: int = 0
    finetune_lr: float = 1e-3
    finetune_recon_weight: float = 1.0
    finetune_windows_per_epoch: int = 60_000
    cosine: bool = True
    time_budget_s: float | None = None

    @classmethod
    def paper(cls, seed: int = 0, threads: int = 2, epochs: int = 300) -> TrainConfig:
        return cls(
            protocol="paper",
            seed=seed,
            threads=threads,
            net1_epochs=epochs,
            net1_batch=64,
            net1_lr=1e-3,
            net1_windows_per_epoch=0,  # 0 = every training window each epoch
            net1_patience=0,  # 0 = no early stopping
            net2_epochs=epochs,
            net2_batch=64,
            net2_lr=1e-3,
            finetune_epochs=0,
            cosine=False,
            loss_weights="uniform",
        )

    def to_json(self) -> dict[str, Any]:
        return asdict(self)


Progress = Callable[[str, int, int, dict[str, float]], None]


def _seed_all(seed: int) -> None:
    torch.manual_seed(seed)
    np.random.seed(seed % (2**32))


def feature_stats(windows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-channel mean and std over all samples of all windows (N, 5, n)."""
    w = windows.astype(np.float64)
    mean = w.mean(axis=(0, 2))
    std = w.std(axis=(0, 2))
    std = np.where(std < 1e-6, 1.0, std)
    return mean.astype(np.float32), std.astype(np.float32)


def _batches(n: int, batch: int, rng: np.random.Generator, limit: int = 0) -> list[np.ndarray]:
    order = rng.permutation(n)
    if limit and limit < n:
        order = order[:limit]
    return [order[i : i + batch] for i in range(0, len(order), batch)]


# The paper's Net1 RMSE per feature (x m, y m, cos, sin, κ 1/m): the goal-weighted loss scales each
# channel's squared error by (std / goal)², i.e. it minimises the errors relative to these goals.
PAPER_RMSE: tuple[float, ...] = (0.0076, 0.0118, 0.0293, 0.0449, 0.0241)


def _recon_loss(net: BehaviourNet, xb: torch.Tensor, w: torch.Tensor | None = None) -> torch.Tensor:
    err = (net.reconstruct_normalised(xb) - net.normalise(xb)) ** 2
    if w is None:
        return torch.mean(err)
    return torch.mean(err * w)


def channel_weights(std: np.ndarray, mode: str) -> torch.Tensor | None:
    """Per-channel loss weights (5, 1), mean 1; None for plain MSE."""
    if mode == "uniform":
        return None
    if mode != "goal":
        raise TrainingError(f"unknown loss weighting {mode!r} (goal | uniform)")
    w = (np.asarray(std, dtype=np.float64) / np.asarray(PAPER_RMSE)) ** 2
    w = w / w.mean()
    return torch.tensor(w, dtype=torch.float32).reshape(5, 1)


@torch.no_grad()
def _eval_recon(net: BehaviourNet, x: torch.Tensor, w: torch.Tensor | None = None, batch: int = 8192) -> float:
    net.eval()
    tot = 0.0
    for i in range(0, len(x), batch):
        xb = x[i : i + batch]
        tot += float(_recon_loss(net, xb, w)) * len(xb)
    return tot / max(len(x), 1)


@torch.no_grad()
def _eval_acc(net: BehaviourNet, x: torch.Tensor, y: torch.Tensor, batch: int = 8192) -> float:
    """Mean per-class accuracy (recall)."""
    net.eval()
    pred = torch.cat([net.logits(x[i : i + batch]).argmax(1) for i in range(0, len(x), batch)])
    accs = [float((pred[y == c] == c).float().mean()) for c in range(3) if int((y == c).sum()) > 0]
    return float(np.mean(accs)) if accs else float("nan")


def train(
    ds: WindowDataset,
    net_cfg: NetConfig,
    cfg: TrainConfig,
    progress: Progress | None = None,
) -> tuple[BehaviourNet, dict[str, Any]]:
    """Train Net1 then Net2 on ``ds``'s train split (validation split for model selection)."""
    if cfg.protocol not in ("default", "paper"):
        raise TrainingError(f"unknown training protocol {cfg.protocol!r} (default | paper)")
    if ds.windows.shape[2] != net_cfg.n:
        raise TrainingError(f"dataset windows have n={ds.windows.shape[2]}, the net expects n={net_cfg.n}")
    t0 = time.perf_counter()
    torch.set_num_threads(max(1, cfg.threads))
    _seed_all(cfg.seed)
    rng = np.random.default_rng(cfg.seed)
    deadline = t0 + cfg.time_budget_s if cfg.time_budget_s else math.inf

    tr_all = np.flatnonzero(ds.split == TRAIN)
    va_all = np.flatnonzero(ds.split == VAL)
    if len(tr_all) == 0 or len(va_all) == 0:
        raise TrainingError(f"empty split: {len(tr_all)} train and {len(va_all)} validation windows")
    x_tr = torch.from_numpy(ds.windows[tr_all])
    va_sub = va_all if len(va_all) <= 30_000 else np.sort(rng.choice(va_all, 30_000, replace=False))
    x_va = torch.from_numpy(ds.windows[va_sub])

    net = BehaviourNet(net_cfg)
    mean, std = feature_stats(ds.windows[tr_all])
    net.set_normalisation(torch.from_numpy(mean), torch.from_numpy(std))
    lw = channel_weights(std, cfg.loss_weights)
    if net_cfg.linear_shortcut:
        sub = tr_all if len(tr_all) <= 100_000 else np.sort(rng.choice(tr_all, 100_000, replace=False))
        report_pca = init_pca(net, torch.from_numpy(ds.windows[sub]), lw)
    else:
        report_pca = {}
    report: dict[str, Any] = {"train_config": cfg.to_json(), "net1": [], "net2": [], "finetune": [], "pca": report_pca}
    report["net1_pca_val_loss"] = _eval_recon(net, x_va, lw)

    # ------------------------------------------------------------------ Net1
    opt = torch.optim.Adam(list(net.encoder.parameters()) + list(net.decoder.parameters()), lr=cfg.net1_lr)
    steps_per_epoch = math.ceil(
        (min(cfg.net1_windows_per_epoch, len(tr_all)) if cfg.net1_windows_per_epoch else len(tr_all)) / cfg.net1_batch
    )
    sched = (
        torch.optim.lr_scheduler.CosineAnnealingLR(opt, T_max=max(1, cfg.net1_epochs * steps_per_epoch))
        if cfg.cosine
        else None
    )
    best = (math.inf, copy.deepcopy(net.state_dict()), -1)
    bad = 0
    for epoch in range(cfg.net1_epochs):
        net.train()
        tot, cnt = 0.0, 0
        for bi in _batches(len(x_tr), cfg.net1_batch, rng, cfg.net1_windows_per_epoch):
            xb = x_tr[bi]
            loss = _recon_loss(net, xb, lw)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            if sched is not None:
                sched.step()
            tot += float(loss.detach()) * len(bi)
            cnt += len(bi)
        val = _eval_recon(net, x_va, lw)
        report["net1"].append({"epoch": epoch, "train_loss": tot / cnt, "val_loss": val})
        if progress:
            progress("net1", epoch + 1, cfg.net1_epochs, {"train": tot / cnt, "val": val})
        if val < best[0] - 1e-7:
            best = (val, copy.deepcopy(net.state_dict()), epoch)
            bad = 0
        else:
            bad += 1
        if cfg.net1_patience and bad >= cfg.net1_patience:
            break
        if time.perf_counter() > deadline * 0.6 + t0 * 0.4:  # Net1 gets ~60 % of a time budget
            break
    net.load_state_dict(best[1])
    report["net1_best_epoch"] = best[2]
    report["net1_val_loss"] = best[0]
    report["net1_s"] = time.perf_counter() - t0

    # ------------------------------------------------------------------ Net2 (frozen encoder)
    t1 = time.perf_counter()
    tr_lab = ds.indices(TRAIN, labelled=True, balanced=True, seed=cfg.seed)
    va_lab = ds.indices(VAL, labelled=True, balanced=False)
    if len(tr_lab) == 0 or len(va_lab) == 0:
        raise TrainingError("no labelled training or validation windows")
    y_tr = torch.from_numpy(ds.labels[tr_lab])
    x_va_l = torch.from_numpy(ds.windows[va_lab])
    y_va = torch.from_numpy(ds.labels[va_lab])
    net.eval()
    with torch.no_grad():
        z_tr = torch.cat([net.encode(torch.from_numpy(ds.windows[tr_lab[i : i + 8192]])) for i in range(0, len(tr_lab), 8192)])
    for p in net.encoder.parameters():
        p.requires_grad_(False)
    opt2 = torch.optim.Adam(net.head.parameters(), lr=cfg.net2_lr)
    ce = nn.CrossEntropyLoss()
    best2 = (-1.0, copy.deepcopy(net.head.state_dict()), -1)
    for epoch in range(cfg.net2_epochs):
        net.head.train()
        tot, cnt = 0.0, 0
        for bi in _batches(len(z_tr), cfg.net2_batch, rng):
            loss = ce(net.head(z_tr[bi]), y_tr[bi])
            opt2.zero_grad(set_to_none=True)
            loss.backward()
            opt2.step()
            tot += float(loss.detach()) * len(bi)
            cnt += len(bi)
        acc = _eval_acc(net, x_va_l, y_va)
        report["net2"].append({"epoch": epoch, "train_loss": tot / cnt, "val_acc": acc})
        if progress:
            progress("net2", epoch + 1, cfg.net2_epochs, {"train": tot / cnt, "val_acc": acc})
        if acc > best2[0]:
            best2 = (acc, copy.deepcopy(net.head.state_dict()), epoch)
        if time.perf_counter() > deadline * 0.8 + t0 * 0.2:
            break
    net.head.load_state_dict(best2[1])
    for p in net.encoder.parameters():
        p.requires_grad_(True)
    report["net2_frozen_val_acc"] = best2[0]
    report["net2_s"] = time.perf_counter() - t1

    # ------------------------------------------------------------------ joint fine-tuning (default protocol)
    t2 = time.perf_counter()
    if cfg.finetune_epochs > 0:
        x_lab = torch.from_numpy(ds.windows[tr_lab])
        opt3 = torch.optim.Adam(net.parameters(), lr=cfg.finetune_lr)
        best3 = (best2[0], copy.deepcopy(net.state_dict()), -1)
        for epoch in range(cfg.finetune_epochs):
            net.train()
            tot, cnt = 0.0, 0
            for bi in _batches(len(x_lab), cfg.net2_batch, rng, cfg.finetune_windows_per_epoch):
                xb = x_lab[bi]
                xn = net.normalise(xb)
                z = net.encoder(xn)
                recon = torch.mean((net.decoder(z) - xn) ** 2 * (1.0 if lw is None else lw))
                loss = ce(net.head(z), y_tr[bi]) + cfg.finetune_recon_weight * recon
                opt3.zero_grad(set_to_none=True)
                loss.backward()
                opt3.step()
                tot += float(loss.detach()) * len(bi)
                cnt += len(bi)
            acc = _eval_acc(net, x_va_l, y_va)
            val = _eval_recon(net, x_va, lw)
            report["finetune"].append({"epoch": epoch, "train_loss": tot / cnt, "val_acc": acc, "val_recon": val})
            if progress:
                progress("finetune", epoch + 1, cfg.finetune_epochs, {"val_acc": acc, "val_recon": val})
            # keep fine-tuned weights only if classification improves and Net1 does not degrade much
            if acc > best3[0] and val <= 1.25 * report["net1_val_loss"]:
                best3 = (acc, copy.deepcopy(net.state_dict()), epoch)
            if time.perf_counter() > deadline:
                break
        net.load_state_dict(best3[1])
        report["finetune_best_epoch"] = best3[2]
    report["finetune_s"] = time.perf_counter() - t2
    net.eval()
    report["val_acc"] = _eval_acc(net, x_va_l, y_va)
    report["val_recon"] = _eval_recon(net, x_va, lw)
    report["train_windows"] = int(len(tr_all))
    report["train_labelled_balanced"] = int(len(tr_lab))
    report["val_windows"] = int(len(va_all))
    report["seconds"] = time.perf_counter() - t0
    return net, report
