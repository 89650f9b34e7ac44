"""Net1 (convolutional autoencoder) and Net2 (encoder + 5→3 softmax head), per the paper.

Net1: encoder = 3 × Conv1d (kernel 3, same padding) + 3 fully-connected layers to a
latent of m = 5; the decoder mirrors it (3 FC + 3 ConvTranspose1d). Net2 = Net1's encoder
(transferred) + one Linear(5, 3) + softmax.

Departures from the authors' published code, on purpose:

* Every hidden layer has a nonlinear activation (ELU by default). The published weights
  had none, which collapses the whole network to a single linear map (a rank-5 PCA at
  best for the autoencoder and a linear classifier on top of it). The latent and the
  output layers stay linear.
* Inputs are standardised per feature channel with training-set statistics stored as
  buffers in the module (``mean``/``std``), so the state_dict is self-contained; the
  decoder's output is de-standardised, so reconstructions and RMSEs are in original units.

Everything is one :class:`BehaviourNet` with a single state_dict.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np
import torch
from torch import nn

N_FEATURES = 5
N_CLASSES = 3

_ACTS: dict[str, type[nn.Module]] = {"elu": nn.ELU, "relu": nn.ReLU, "tanh": nn.Tanh, "silu": nn.SiLU}


@dataclass(frozen=True)
class NetConfig:
    n: int = 12
    latent: int = 5
    conv_channels: tuple[int, int, int] = (8, 16, 8)
    kernel: int = 3
    hidden: tuple[int, int] = (32, 16)
    activation: str = "elu"
    linear_shortcut: bool = True
    extra: dict[str, Any] = field(default_factory=dict)

    def to_json(self) -> dict[str, Any]:
        d = asdict(self)
        d["conv_channels"] = list(self.conv_channels)
        d["hidden"] = list(self.hidden)
        return d

    @classmethod
    def from_json(cls, d: dict[str, Any]) -> NetConfig:
        d = dict(d)
        d["conv_channels"] = tuple(d["conv_channels"])
        d["hidden"] = tuple(d["hidden"])
        return cls(**d)

    def __post_init__(self) -> None:
        if self.activation not in _ACTS:
            raise ValueError(f"unknown activation {self.activation!r}; choose one of {', '.join(_ACTS)}")
        if len(self.conv_channels) != 3 or len(self.hidden) != 2:
            raise ValueError("the paper's net has 3 convolutions and 3 fully-connected layers (2 hidden sizes)")
        if self.kernel % 2 != 1:
            raise ValueError("kernel must be odd (same padding)")


def _act(cfg: NetConfig) -> nn.Module:
    return _ACTS[cfg.activation]()


class Encoder(nn.Module):
    def __init__(self, cfg: NetConfig) -> None:
        super().__init__()
        c1, c2, c3 = cfg.conv_channels
        h1, h2 = cfg.hidden
        p = cfg.kernel // 2
        self.conv = nn.Sequential(
            nn.Conv1d(N_FEATURES, c1, cfg.kernel, padding=p),
            _act(cfg),
            nn.Conv1d(c1, c2, cfg.kernel, padding=p),
            _act(cfg),
            nn.Conv1d(c2, c3, cfg.kernel, padding=p),
            _act(cfg),
        )
        self.fc = nn.Sequential(
            nn.Flatten(),
            nn.Linear(c3 * cfg.n, h1),
            _act(cfg),
            nn.Linear(h1, h2),
            _act(cfg),
            nn.Linear(h2, cfg.latent),
        )
        self.skip = nn.Linear(N_FEATURES * cfg.n, cfg.latent) if cfg.linear_shortcut else None

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        z = self.fc(self.conv(x))
        if self.skip is not None:
            z = z + self.skip(x.flatten(1))
        return z


class Decoder(nn.Module):
    def __init__(self, cfg: NetConfig) -> None:
        super().__init__()
        c1, c2, c3 = cfg.conv_channels
        h1, h2 = cfg.hidden
        p = cfg.kernel // 2
        self.fc = nn.Sequential(
            nn.Linear(cfg.latent, h2),
            _act(cfg),
            nn.Linear(h2, h1),
            _act(cfg),
            nn.Linear(h1, c3 * cfg.n),
            _act(cfg),
            nn.Unflatten(1, (c3, cfg.n)),
        )
        self.deconv = nn.Sequential(
            nn.ConvTranspose1d(c3, c2, cfg.kernel, padding=p),
            _act(cfg),
            nn.ConvTranspose1d(c2, c1, cfg.kernel, padding=p),
            _act(cfg),
            nn.ConvTranspose1d(c1, N_FEATURES, cfg.kernel, padding=p),
        )
        self.n = cfg.n
        self.skip = nn.Linear(cfg.latent, N_FEATURES * cfg.n) if cfg.linear_shortcut else None

    def forward(self, z: torch.Tensor) -> torch.Tensor:
        x = self.deconv(self.fc(z))
        if self.skip is not None:
            x = x + self.skip(z).view(-1, N_FEATURES, self.n)
        return x


class BehaviourNet(nn.Module):
    """Net1 (``encoder`` + ``decoder``) and Net2 (``encoder`` + ``head``), with the input standardisation."""

    def __init__(self, cfg: NetConfig) -> None:
        super().__init__()
        self.cfg = cfg
        self.register_buffer("mean", torch.zeros(N_FEATURES, 1))
        self.register_buffer("std", torch.ones(N_FEATURES, 1))
        self.encoder = Encoder(cfg)
        self.decoder = Decoder(cfg)
        self.head = nn.Linear(cfg.latent, N_CLASSES)

    def set_normalisation(self, mean: torch.Tensor, std: torch.Tensor) -> None:
        mean = torch.as_tensor(mean, dtype=torch.float32).reshape(N_FEATURES, 1)
        std = torch.as_tensor(std, dtype=torch.float32).reshape(N_FEATURES, 1)
        if torch.any(std <= 0):
            raise ValueError("feature std must be > 0")
        self.mean.copy_(mean)
        self.std.copy_(std)

    def normalise(self, x: torch.Tensor) -> torch.Tensor:
        return (x - self.mean) / self.std

    def encode(self, x: torch.Tensor) -> torch.Tensor:
        """Raw windows (B, 5, n) → latents (B, m)."""
        return self.encoder(self.normalise(x))

    def reconstruct_normalised(self, x: torch.Tensor) -> torch.Tensor:
        """Net1 in standardised units (the training loss's space)."""
        return self.decoder(self.encoder(self.normalise(x)))

    def reconstruct(self, x: torch.Tensor) -> torch.Tensor:
        """Net1: raw windows → reconstructed raw windows (original units)."""
        return self.reconstruct_normalised(x) * self.std + self.mean

    def logits(self, x: torch.Tensor) -> torch.Tensor:
        """Net2 before the softmax."""
        return self.head(self.encode(x))

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Raw windows → (probabilities (B, 3), latents (B, m))."""
        z = self.encode(x)
        return torch.softmax(self.head(z), dim=1), z


@torch.no_grad()
def init_pca(net: BehaviourNet, windows: torch.Tensor, weights: torch.Tensor | None = None) -> dict[str, float]:
    """Start Net1 at the (loss-weighted, whitened) PCA solution: the linear shortcuts get the top-m
    principal components of the standardised training windows, the nonlinear branches' last layers
    start at zero, so training begins at the best linear autoencoder and learns the nonlinear rest.
    Returns the explained-variance fraction of the m components."""
    if net.encoder.skip is None or net.decoder.skip is None:
        raise ValueError("init_pca needs linear_shortcut=True")
    m, n = net.cfg.latent, net.cfg.n
    xn = net.normalise(windows.float()).double()
    d = torch.ones(N_FEATURES, 1, dtype=torch.float64) if weights is None else weights.double().reshape(N_FEATURES, 1).sqrt()
    dflat = d.expand(N_FEATURES, n).reshape(-1)
    y = xn.flatten(1) * dflat
    mu = y.mean(0)
    _, sv, vt = torch.linalg.svd(y - mu, full_matrices=False)
    v = vt[:m]  # (m, 5n)
    sd = sv[:m] / np.sqrt(max(len(y) - 1, 1))  # component std → whitened latents
    w_enc = (v * dflat[None, :]) / sd[:, None]  # z = w_enc (xn − mu/d)
    net.encoder.skip.weight.copy_(w_enc.float())
    net.encoder.skip.bias.copy_((-(v @ mu) / sd).float())
    w_dec = (v.T * sd[None, :]) / dflat[:, None]  # xn = w_dec z + mu/d
    net.decoder.skip.weight.copy_(w_dec.float())
    net.decoder.skip.bias.copy_((mu / dflat).float())
    for layer in (net.encoder.fc[-1], net.decoder.deconv[-1]):
        layer.weight.zero_()
        layer.bias.zero_()
    return {"explained": float((sv[:m] ** 2).sum() / (sv**2).sum())}


def parameter_count(net: nn.Module) -> int:
    return sum(p.numel() for p in net.parameters())
