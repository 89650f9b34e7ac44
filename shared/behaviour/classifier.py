"""Behaviour classifier: model artefacts (load/save), inference and evaluation.

A model lives in ``models/<name>/``: ``weights.pt`` (the :class:`~shared.behaviour.nets.BehaviourNet`
state_dict, normalisation buffers included) and ``metadata.json`` (n, δs, feature and class
order, label protocol and thresholds, net config, training-set hash, map hash, training seeds,
metrics, library versions).

Inference: :meth:`Classifier.classify` ``(windows) -> (probabilities (N, 3), latents (N, m))``
for one window (5, n) or a batch (N, 5, n). Encoder + head are re-expressed exactly as dense
layers (each same-padded convolution unrolled into its (C_out·n × C_in·n) matrix, the input
standardisation folded into the first layer and the linear shortcut): a single window runs
through them in numpy (several times faster than a torch call for this tiny network), a
batch through the same matrices as torch GEMMs under ``torch.inference_mode`` (faster than
tiny convolutions). Both are checked against the torch module in the tests.
"""

from __future__ import annotations

import hashlib
import json
import platform
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from shared.behaviour.calibration import apply_temperature
from shared.behaviour.windows import CLASSES, FEATURES
from shared.common.files import atomic_path, atomic_write_text

WEIGHTS_FILE = "weights.pt"
METADATA_FILE = "metadata.json"
FORMAT_VERSION = 1


class ClassifierError(ValueError):
    """A model is missing or malformed, or windows have the wrong shape."""


def models_root() -> Path:
    from shared.settings import REPO_ROOT

    return REPO_ROOT / "models"


def resolve_model_dir(name_or_path: str | Path | None = None) -> Path:
    """``None`` → settings.classifier.model; an existing directory path is used as is; otherwise
    ``models/<name>`` under the repository root."""
    if name_or_path is None:
        from shared.settings import get_settings

        name_or_path = get_settings().classifier.model
    p = Path(name_or_path)
    if p.is_dir():
        return p
    cand = models_root() / str(name_or_path)
    if cand.is_dir():
        return cand
    known = sorted(d.name for d in models_root().glob("*") if (d / METADATA_FILE).is_file()) if models_root().is_dir() else []
    raise ClassifierError(
        f"no model {str(name_or_path)!r}: not a directory and not in {models_root()} "
        f"(available: {', '.join(known) or 'none'}; train one with `humanav train --out models/NAME`)"
    )


def derive_seed(namespace: str, seed: int) -> int:
    """A 31-bit generator seed in a namespace ("train", "eval", …) so train and eval paths never share one."""
    h = hashlib.sha256(f"humanav/{namespace}/{int(seed)}".encode()).digest()
    return int.from_bytes(h[:4], "little") & 0x7FFFFFFF


def library_versions() -> dict[str, str]:
    import scipy
    import torch

    return {"python": platform.python_version(), "torch": torch.__version__, "numpy": np.__version__, "scipy": scipy.__version__}


# ---------------------------------------------------------------------------- numpy fast path
def _elu(x: np.ndarray) -> np.ndarray:
    m = np.minimum(x, 0.0)  # ELU(x) = max(x, 0) + expm1(min(x, 0)) = x − m + expm1(m)
    return x - m + np.expm1(m)


_NP_ACTS = {
    "elu": _elu,
    "relu": lambda x: np.maximum(x, 0.0),
    "tanh": np.tanh,
    "silu": lambda x: x / (1.0 + np.exp(-x)),
}


@dataclass
class _DenseLayer:
    w: np.ndarray  # (out, in)
    b: np.ndarray  # (out,)
    act: bool


def _dense_layers(net: Any) -> tuple[list[_DenseLayer], _DenseLayer | None, _DenseLayer]:
    """Encoder (nonlinear branch), its linear shortcut and the head as dense layers on the
    flattened raw window, with the standardisation folded into the first layer and the shortcut."""
    import torch
    from torch import nn

    n = net.cfg.n
    layers: list[_DenseLayer] = []
    mods = list(net.encoder.conv) + list(net.encoder.fc)
    with torch.no_grad():
        pending: _DenseLayer | None = None
        for m in mods:
            if isinstance(m, nn.Conv1d):
                cin = m.in_channels
                eye = torch.eye(cin * n, dtype=torch.float64).reshape(cin * n, cin, n)
                w = nn.functional.conv1d(eye, m.weight.double(), None, padding=m.padding).reshape(cin * n, -1).T
                b = m.bias.double().repeat_interleave(n)
                pending = _DenseLayer(w.numpy(), b.numpy(), False)
                layers.append(pending)
            elif isinstance(m, nn.Linear):
                pending = _DenseLayer(m.weight.double().numpy().copy(), m.bias.double().numpy().copy(), False)
                layers.append(pending)
            elif isinstance(m, nn.Flatten):
                continue
            else:  # activation
                assert pending is not None
                pending.act = True
        mean = net.mean.double().numpy().reshape(-1).repeat(n)
        std = net.std.double().numpy().reshape(-1).repeat(n)

        def fold(ly: _DenseLayer) -> None:  # W ((x − mean) / std) + b  →  W' x + b'
            ly.b = ly.b - ly.w @ (mean / std)
            ly.w = ly.w / std[None, :]

        fold(layers[0])
        skip = None
        if net.encoder.skip is not None:
            sk = net.encoder.skip
            skip = _DenseLayer(sk.weight.double().numpy().copy(), sk.bias.double().numpy().copy(), False)
            fold(skip)
        head = _DenseLayer(net.head.weight.double().numpy().copy(), net.head.bias.double().numpy().copy(), False)
    return layers, skip, head


class _NumpyForward:
    """Encoder + head on one flattened window; the first layer and the shortcut share one matmul."""

    def __init__(self, net: Any) -> None:
        layers, skip, head = _dense_layers(net)
        self.act = _NP_ACTS[net.cfg.activation]
        self._act_name = net.cfg.activation
        first = layers[0]
        self.k = first.w.shape[0]
        w0, b0 = first.w, first.b
        if skip is not None:  # rows [first layer; shortcut]
            w0, b0 = np.vstack([w0, skip.w]), np.concatenate([b0, skip.b])
        self.w0, self.b0, self.a0 = w0.astype(np.float32), b0.astype(np.float32), first.act
        self.has_skip = skip is not None
        self.enc = [(ly.w.astype(np.float32), ly.b.astype(np.float32), ly.act) for ly in layers[1:]]
        self.head_w = head.w.astype(np.float32)
        self.head_b = head.b.astype(np.float32)

    def __call__(self, flat: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        act = self.act
        h0 = self.w0 @ flat + self.b0
        h = h0[: self.k]
        if self.a0:
            h = act(h)
        for w, b, a in self.enc:
            h = w @ h + b
            if a:
                h = act(h)
        if self.has_skip:
            h = h + h0[self.k :]
        logits = self.head_w @ h + self.head_b
        e = np.exp(logits - logits.max())
        return e / e.sum(), h

    def batch_torch(self, x: Any) -> tuple[Any, Any]:
        """The same dense layers on a (B, 5n) torch tensor (used for batches: GEMMs beat tiny convs)."""
        import torch

        if not hasattr(self, "_t"):
            self._t = [(torch.from_numpy(w).T.contiguous(), torch.from_numpy(b), a) for w, b, a in
                       [(self.w0, self.b0, self.a0), *self.enc, (self.head_w, self.head_b, False)]]
            self._tact = {"elu": torch.nn.functional.elu, "relu": torch.relu, "tanh": torch.tanh,
                          "silu": torch.nn.functional.silu}[self._act_name]
        (w0, b0, a0), *mid, (hw, hb, _) = self._t
        h0 = torch.addmm(b0, x, w0)
        h = h0[:, : self.k]
        if a0:
            h = self._tact(h)
        for w, b, a in mid:
            h = torch.addmm(b, h, w)
            if a:
                h = self._tact(h)
        if self.has_skip:
            h = h + h0[:, self.k :]
        return torch.softmax(torch.addmm(hb, h, hw), dim=1), h


# ---------------------------------------------------------------------------- classifier
class Classifier:
    """A loaded model: ``classify(windows) -> (probabilities, latents)``."""

    def __init__(self, net: Any, meta: dict[str, Any], threads: int | None = None) -> None:
        self.net = net.eval()
        self.meta = meta
        self.n = int(net.cfg.n)
        self.latent = int(net.cfg.latent)
        self._np = _NumpyForward(net)
        # temperature scaling of the class probabilities (shared.behaviour.calibration); 1 = as trained
        self.temperature = float(meta.get("temperature", 1.0))
        if not (self.temperature > 0 and np.isfinite(self.temperature)):
            raise ClassifierError(f"model temperature must be a positive number, got {meta.get('temperature')!r}")
        if threads is not None:
            self.set_threads(threads)

    # ------------------------------------------------------------------ config
    @staticmethod
    def set_threads(threads: int) -> None:
        import torch

        if threads < 1:
            raise ClassifierError(f"thread count must be ≥ 1, got {threads}")
        torch.set_num_threads(int(threads))

    @property
    def label_protocol(self) -> str:
        return str(self.meta.get("label_protocol", "geometric"))

    @property
    def ds(self) -> float:
        return float(self.meta.get("ds_m", 0.1))

    # ------------------------------------------------------------------ inference
    def _check(self, windows: np.ndarray) -> np.ndarray:
        w = np.asarray(windows, dtype=np.float32)
        if w.ndim == 2:
            w = w[None]
        if w.ndim != 3 or w.shape[1] != 5 or w.shape[2] != self.n:
            raise ClassifierError(f"windows must have shape (5, {self.n}) or (N, 5, {self.n}), got {np.shape(windows)}")
        return w

    def classify_one(self, window: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """One window (5, n) → (probabilities (3,), latent (m,)) through the numpy fast path."""
        w = np.asarray(window, dtype=np.float32)
        if w.shape != (5, self.n):
            raise ClassifierError(f"a window must have shape (5, {self.n}), got {w.shape}")
        p, z = self._np(w.reshape(-1))
        return (p if self.temperature == 1.0 else apply_temperature(p, self.temperature).astype(p.dtype)), z

    def classify(self, windows: np.ndarray, batch: int = 8192) -> tuple[np.ndarray, np.ndarray]:
        """Windows (5, n) or (N, 5, n) → (probabilities (N, 3) float32, latents (N, m) float32)."""
        w = self._check(windows)
        if len(w) == 1:
            p, z = self.classify_one(w[0])
            return p[None].astype(np.float32), z[None].astype(np.float32)
        import torch

        probs = np.empty((len(w), 3), dtype=np.float32)
        lat = np.empty((len(w), self.latent), dtype=np.float32)
        flat = w.reshape(len(w), -1)
        with torch.inference_mode():
            for i in range(0, len(w), batch):
                p, z = self._np.batch_torch(torch.from_numpy(flat[i : i + batch]))
                probs[i : i + batch] = p.numpy()
                lat[i : i + batch] = z.numpy()
        if self.temperature != 1.0:
            probs = apply_temperature(probs, self.temperature).astype(np.float32)
        return probs, lat

    def predict(self, windows: np.ndarray) -> np.ndarray:
        """Class index per window."""
        return self.classify(windows)[0].argmax(axis=1)

    def reconstruct(self, windows: np.ndarray, batch: int = 8192) -> np.ndarray:
        """Net1 reconstruction in original units, (N, 5, n)."""
        import torch

        w = self._check(windows)
        out = np.empty_like(w)
        with torch.inference_mode():
            for i in range(0, len(w), batch):
                out[i : i + batch] = self.net.reconstruct(torch.from_numpy(w[i : i + batch])).numpy()
        return out


# ---------------------------------------------------------------------------- artefacts
def save_model(out_dir: str | Path, net: Any, meta: dict[str, Any]) -> Path:
    """Write ``weights.pt`` + ``metadata.json`` into ``out_dir`` (created)."""
    import torch

    d = Path(out_dir)
    d.mkdir(parents=True, exist_ok=True)
    full = {
        "format": FORMAT_VERSION,
        "n": int(net.cfg.n),
        "features": list(FEATURES),
        "classes": list(CLASSES),
        "net_config": net.cfg.to_json(),
        "normalisation": {
            "mean": [float(v) for v in net.mean.reshape(-1)],
            "std": [float(v) for v in net.std.reshape(-1)],
        },
        "versions": library_versions(),
        **meta,
    }
    state = {k: v.detach().clone().contiguous() for k, v in net.state_dict().items()}
    with atomic_path(d / WEIGHTS_FILE) as tmp:  # a path, so torch names the archive "weights.pt" as before
        torch.save(state, tmp)
    atomic_write_text(d / METADATA_FILE, json.dumps(full, indent=2, sort_keys=True) + "\n")
    return d


def load_model(name_or_path: str | Path | None = None, threads: int | None = None) -> Classifier:
    """Load ``models/<name>`` (or a directory path); ``None`` = settings.classifier.model."""
    import torch

    from shared.behaviour.nets import BehaviourNet, NetConfig

    d = resolve_model_dir(name_or_path)
    mpath, wpath = d / METADATA_FILE, d / WEIGHTS_FILE
    if not mpath.is_file() or not wpath.is_file():
        raise ClassifierError(f"model {d} is incomplete: needs {METADATA_FILE} and {WEIGHTS_FILE}")
    try:
        meta = json.loads(mpath.read_text(encoding="utf-8"))
    except json.JSONDecodeError as exc:
        raise ClassifierError(f"model {d}: {METADATA_FILE} is not valid JSON ({exc})") from exc
    if meta.get("format") != FORMAT_VERSION:
        raise ClassifierError(f"model {d}: format {meta.get('format')}, expected {FORMAT_VERSION}")
    if list(meta.get("features", [])) != list(FEATURES) or list(meta.get("classes", [])) != list(CLASSES):
        raise ClassifierError(f"model {d}: feature/class order {meta.get('features')}/{meta.get('classes')} differs from "
                              f"{FEATURES}/{CLASSES}")
    try:
        net = BehaviourNet(NetConfig.from_json(meta["net_config"]))
        state = torch.load(wpath, map_location="cpu", weights_only=True)
        net.load_state_dict(state)
    except Exception as exc:  # noqa: BLE001
        raise ClassifierError(f"model {d}: cannot load weights ({exc})") from exc
    meta["_dir"] = str(d)
    return Classifier(net, meta, threads=threads)


# ---------------------------------------------------------------------------- evaluation
def confusion_matrix(true: np.ndarray, pred: np.ndarray, k: int = 3) -> np.ndarray:
    cm = np.zeros((k, k), dtype=np.int64)
    np.add.at(cm, (true, pred), 1)
    return cm


def accuracy_report(true: np.ndarray, pred: np.ndarray) -> dict[str, Any]:
    """Per-class accuracy (recall; rows of the confusion matrix = true class), their mean, the matrix."""
    sel = true >= 0
    cm = confusion_matrix(true[sel], pred[sel])
    acc = {c: (float(cm[i, i] / cm[i].sum()) if cm[i].sum() else float("nan")) for i, c in enumerate(CLASSES)}
    acc["average"] = float(np.nanmean([acc[c] for c in CLASSES]))
    return {"accuracy": acc, "confusion": cm.tolist(), "overall": float(np.trace(cm) / max(cm.sum(), 1))}


def rmse_report(clf: Classifier, windows: np.ndarray) -> dict[str, float]:
    """Net1 reconstruction RMSE per feature, original units, over every sample of every window."""
    rec = clf.reconstruct(windows)
    err = (rec.astype(np.float64) - windows.astype(np.float64)) ** 2
    r = np.sqrt(err.mean(axis=(0, 2)))
    return {f: float(v) for f, v in zip(FEATURES, r, strict=False)}


def evaluate(clf: Classifier, windows: np.ndarray, labels: np.ndarray) -> dict[str, Any]:
    """Accuracy (ambiguous windows, label −1, excluded), confusion and Net1 RMSE (all windows)."""
    pred = clf.predict(windows) if len(windows) else np.zeros(0, dtype=np.int64)
    out = accuracy_report(np.asarray(labels), pred)
    out["rmse"] = rmse_report(clf, windows)
    out["windows"] = int(len(windows))
    out["scored_windows"] = int(np.sum(np.asarray(labels) >= 0))
    return out
