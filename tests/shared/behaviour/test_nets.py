"""Net1 / Net2 shapes, standardisation, PCA start, nonlinearity."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from shared.behaviour.dataset import synthetic_turn_paths
from shared.behaviour.nets import BehaviourNet, NetConfig, init_pca, parameter_count
from shared.behaviour.training import channel_weights, feature_stats
from shared.behaviour.windows import sliding_windows


def _windows(count: int = 30) -> np.ndarray:
    ps = synthetic_turn_paths(count, seed=3)
    return np.concatenate([sliding_windows(p.x, p.y, p.theta, p.kappa) for p in ps.paths])


def test_shapes() -> None:
    net = BehaviourNet(NetConfig())
    x = torch.randn(7, 5, 12)
    p, z = net(x)
    assert p.shape == (7, 3) and z.shape == (7, 5)
    torch.testing.assert_close(p.sum(1), torch.ones(7))
    assert net.reconstruct(x).shape == (7, 5, 12)
    assert net.logits(x).shape == (7, 3)
    assert parameter_count(net) < 20_000


def test_network_is_nonlinear() -> None:
    torch.manual_seed(0)
    net = BehaviourNet(NetConfig(linear_shortcut=False))
    a, b = torch.randn(1, 5, 12), torch.randn(1, 5, 12)
    z = net.encode
    # a linear map would satisfy f(a + b) = f(a) + f(b) − f(0)
    lhs = z(a + b)
    rhs = z(a) + z(b) - z(torch.zeros(1, 5, 12))
    assert not torch.allclose(lhs, rhs, atol=1e-4)


def test_feature_stats_and_normalisation() -> None:
    w = _windows()
    mean, std = feature_stats(w)
    assert mean.shape == (5,) and std.shape == (5,)
    np.testing.assert_allclose(mean, w.mean(axis=(0, 2)), rtol=1e-4, atol=1e-6)
    net = BehaviourNet(NetConfig())
    net.set_normalisation(torch.from_numpy(mean), torch.from_numpy(std))
    xn = net.normalise(torch.from_numpy(w)).numpy()
    np.testing.assert_allclose(xn.mean(axis=(0, 2)), 0, atol=1e-4)
    np.testing.assert_allclose(xn.std(axis=(0, 2)), 1, atol=1e-3)
    with pytest.raises(ValueError):
        net.set_normalisation(torch.zeros(5), torch.zeros(5))


def test_pca_start_equals_best_linear_autoencoder() -> None:
    w = _windows()
    mean, std = feature_stats(w)
    net = BehaviourNet(NetConfig())
    net.set_normalisation(torch.from_numpy(mean), torch.from_numpy(std))
    lw = channel_weights(std, "goal")
    x = torch.from_numpy(w)
    init_pca(net, x, lw)
    with torch.no_grad():
        z = net.encode(x)
        rec = net.reconstruct(x)
    # whitened latents, reconstruction = weighted PCA-5 projection
    np.testing.assert_allclose(z.std(0).numpy(), 1.0, atol=1e-3)
    d = torch.sqrt(lw).expand(5, 12).reshape(-1).double()
    y = net.normalise(x).flatten(1).double() * d
    mu = y.mean(0)
    _, _, vt = torch.linalg.svd(y - mu, full_matrices=False)
    proj = ((y - mu) @ vt[:5].T @ vt[:5] + mu) / d
    ref = proj.reshape(-1, 5, 12).float() * net.std + net.mean
    torch.testing.assert_close(rec, ref, atol=2e-4, rtol=1e-3)
