"""FoldingNet autoencoder: shapes, loss falls, encode invariances, bad input."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from repair_jax.nn import foldingnet as fn
from repair_jax.train import create_train_state, make_optimizer, make_train_step

TINY = fn.FoldingConfig(
    code=8, encoder_features=(16, 32), grid_size=4, fold_hidden=(16,), batch_size=8, num_steps=3
)


@pytest.fixture(scope="module")
def clouds():
    rng = np.random.default_rng(0)
    flat = rng.normal(size=(8, 32, 3)) * np.array([1.0, 1.0, 0.05])
    line = rng.normal(size=(8, 32, 3)) * np.array([1.0, 0.05, 0.05])
    return fn.normalize_clouds(np.concatenate([flat, line]))


@pytest.fixture(scope="module")
def params(clouds):
    return fn.init_params(TINY.model(), clouds.shape[1], seed=0)


def test_grid_and_reconstruction_shape(clouds, params):
    grid = fn.folding_grid(4)
    assert grid.shape == (16, 2) and grid.min() == -1.0 and grid.max() == 1.0
    recon = TINY.model().apply(params, jnp.asarray(clouds[:3]))
    assert recon.shape == (3, 16, 3)
    assert fn.encode(params, clouds[:3], model=TINY.model()).shape == (3, 8)


@pytest.mark.slow  # training to a target (25 steps)
def test_loss_falls(clouds, params):
    model = TINY.model()
    opt = make_optimizer(3e-3)
    state = create_train_state(params, opt)
    step = make_train_step(model, fn.chamfer_loss, opt, donate=False)
    batch = fn.CloudBatch(jnp.asarray(clouds), jnp.ones(clouds.shape[:2], bool))
    first = float(fn.chamfer_loss(model, params, batch, None)[0])
    for _ in range(25):
        state, metrics = step(state, batch, jax.random.PRNGKey(0))
    last = float(fn.chamfer_loss(model, state.params, batch, None)[0])
    assert last < 0.8 * first, (first, last)


@pytest.mark.slow  # a whole training run
def test_train_foldingnet_runs(clouds):
    p, history = fn.train_foldingnet(clouds, config=TINY, seed=1)
    assert np.isfinite(history[-1]["loss"])
    assert fn.encode(p, clouds, model=TINY.model()).shape == (16, 8)


def test_encode_permutation_invariant_and_padding(clouds, params):
    model = TINY.model()
    x = clouds[:4]
    perm = np.random.default_rng(1).permutation(x.shape[1])
    a = fn.encode(params, x, model=model)
    b = fn.encode(params, x[:, perm], model=model)
    np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-6)
    padded = np.concatenate([x, np.full((4, 10, 3), np.nan, np.float32)], axis=1)
    mask = np.concatenate([np.ones((4, 32), bool), np.zeros((4, 10), bool)], axis=1)
    c = fn.encode(params, padded, mask, model=model)
    np.testing.assert_allclose(a, c, rtol=1e-5, atol=1e-6)
    # chunking (the last chunk is padded) gives the same codes
    np.testing.assert_allclose(fn.encode(params, x, model=model, chunk=3), a, rtol=1e-5, atol=1e-6)


def test_normalize_clouds():
    rng = np.random.default_rng(2)
    x = rng.normal(size=(2, 20, 3)) * 5 + 3
    mask = np.ones((2, 20), bool)
    mask[1, 10:] = False
    out = fn.normalize_clouds(x, mask)
    np.testing.assert_allclose(out[0].mean(0), 0, atol=1e-5)
    np.testing.assert_allclose(np.linalg.norm(out[1, :10], axis=1).max(), 1.0, rtol=1e-5)
    assert np.all(out[1, 10:] == 0)
    with pytest.raises(ValueError, match="no valid points"):
        fn.normalize_clouds(x, np.zeros((2, 20), bool))
    bad = x.copy()
    bad[0, 0, 0] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        fn.normalize_clouds(bad)
