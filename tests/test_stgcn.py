"""ST-GCN: shapes and gradients for any zone count, a planted pattern, checkpoints."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp
import torch
from testkit import grid_tensor

from forecasting.models.baselines import HourOfWeekAverage, history_view
from forecasting.models.stgcn import STGCN, STGCNConfig, graph_operator
from forecasting.models.train import STGCNForecaster, TrainConfig, cumulative, step_features


def _ring(z: int) -> sp.csr_matrix:
    rows = np.arange(z)
    a = sp.coo_matrix((np.ones(z), (rows, (rows + 1) % z)), shape=(z, z))
    return ((a + a.T) > 0).astype(np.float32).tocsr()


@pytest.mark.parametrize("kind", ["cheb", "first_order"])
@pytest.mark.parametrize("n_zones", [1, 7, 60])
def test_shapes_and_gradients_for_any_zone_count(kind: str, n_zones: int) -> None:
    cfg = STGCNConfig(
        in_channels=7,
        static_features=3,
        input_steps=10,
        temporal_channels=8,
        spatial_channels=4,
        graph_conv=kind,
    )
    model = STGCN(cfg)  # one model, any zone count: weights act on channels and time only
    for z in (n_zones, n_zones + 5):
        op = graph_operator(_ring(z), kind)
        x = torch.randn(3, 7, 10, z, requires_grad=True)
        static = torch.randn(z, 3)
        base = torch.zeros(3, cfg.horizon, z)
        out = model(x, static, base, op)
        assert out.shape == (3, cfg.horizon, z)
        out.exp().sum().backward()
        assert x.grad is not None and torch.isfinite(x.grad).all()
        grads = [p.grad for p in model.parameters() if p.grad is not None]
        assert grads and all(torch.isfinite(g).all() for g in grads)
        model.zero_grad()


@pytest.mark.parametrize(
    ("conv", "reach"),
    [
        # the default: Chebyshev terms T_0..T_2 of L~, so L~^2 reaches two hops
        ({}, {10, 11, 0, 1, 2}),
        ({"graph_conv": "cheb", "cheb_k": 2}, {11, 0, 1}),  # T_0, T_1: one hop
        ({"graph_conv": "cheb", "cheb_k": 3, "blocks": 2}, {8, 9, 10, 11, 0, 1, 2, 3, 4}),
        ({"graph_conv": "first_order"}, {11, 0, 1}),  # (A + I) once: one hop
    ],
    ids=["cheb-default", "cheb-k2", "cheb-2blocks", "first_order"],
)
def test_graph_conv_mixes_neighbours_only(conv: dict, reach: set[int]) -> None:
    """A zone's forecast reads the zones within the conv's hops on the graph, and no others.

    On a ring of 12 each block's graph conv reaches (cheb_k − 1) hops for Chebyshev
    (first order: one), the temporal convs none, so zone 0 reads exactly ``reach``: a
    conv that never mixed zones would give {0}, one that mixed everything all twelve.
    """
    cfg = STGCNConfig(
        **{"in_channels": 1, "static_features": 0, "input_steps": 6, "blocks": 1, **conv},
        kt=2,
        dropout=0.0,
    )
    if not conv:
        assert (cfg.graph_conv, cfg.cheb_k) == ("cheb", 3)  # what the reach above assumes
    model = STGCN(cfg)
    with torch.no_grad():  # an untrained model outputs its baseline (zero head): wake it up
        for p in model.parameters():
            p.normal_(0.0, 0.5, generator=torch.Generator().manual_seed(p.numel()))
    z = 12
    op = graph_operator(_ring(z), cfg.graph_conv)
    x = torch.randn(1, 1, 6, z, generator=torch.Generator().manual_seed(0), requires_grad=True)
    out = model(x, torch.zeros(z, 0), torch.zeros(1, cfg.horizon, z), op)
    out[0, :, 0].sum().backward()
    assert x.grad is not None
    touched = (x.grad.abs().sum(dim=(0, 1, 2)) > 0).nonzero().ravel().tolist()
    assert set(touched) == reach


def test_untrained_model_forecasts_its_baseline() -> None:
    cfg = STGCNConfig(in_channels=2, static_features=1, input_steps=9)
    model = STGCN(cfg).eval()
    base = torch.randn(2, cfg.horizon, 4)
    out = model(torch.randn(2, 2, 9, 4), torch.randn(4, 1), base, graph_operator(_ring(4)))
    torch.testing.assert_close(out, base)


def test_features_read_only_the_past() -> None:
    values = np.random.default_rng(0).poisson(0.3, size=(24 * 40, 3)).astype(float)
    cs = cumulative(values)
    wd = np.zeros(len(values), int)
    origin = np.array([24 * 35])
    before = step_features(cs, wd, origin, 7, None)
    values[24 * 35 :] += 100.0  # the future changes …
    after = step_features(cumulative(values), wd, origin, 7, None)
    np.testing.assert_array_equal(before, after)  # … the inputs do not
    # the last step's four blocks are the last 24 hours in six-hour sums
    np.testing.assert_allclose(
        before[0, :4, -1, 1], values[24 * 34 : 24 * 35, 1].reshape(4, 6).sum(axis=1)
    )


def _planted(days: int = 150, n_cols: int = 3) -> tuple:
    rng = np.random.default_rng(1)
    z = n_cols * n_cols
    counts = rng.poisson(0.01, size=(24 * days, z)).astype(float)
    tensor = grid_tensor(counts, n_cols=n_cols)  # local time, across a DST change
    tensor.counts[tensor.hours.hour == 18, 4] += 1.0  # zone 4 fires every day at 18:00
    tensor.severity[:] = tensor.counts
    return tensor, 4


def test_stgcn_and_hour_of_week_find_a_planted_pattern(tmp_path) -> None:
    tensor, hot = _planted()
    midnights = np.flatnonzero(tensor.hours.hour == 0)
    train = history_view(tensor, midnights[130])
    hist = history_view(tensor, midnights[140])  # forecast day 140 from its midnight
    ha = HourOfWeekAverage().fit(train).predict(hist)
    assert ha[18].argmax() == hot and ha[:, hot].argmax() == 18
    assert ha[18, hot] == pytest.approx(1.0, abs=0.05)

    model = STGCNForecaster(
        model={
            "temporal_channels": 16,
            "spatial_channels": 8,
            "input_steps": 7,
            "blocks": 1,
            "dropout": 0.0,
        },
        train=TrainConfig(epochs=40, lr=1e-2, validation_days=20, seed=0),
    ).fit(train)
    pred = model.predict(hist)
    assert pred.shape == (24, tensor.n_zones)
    assert pred[18].argmax() == hot  # the right zone at 18:00 …
    assert pred[:, hot].argmax() == 18  # … and the right hour in that zone
    assert pred[18, hot] > 5 * np.median(pred[:, hot])

    # a checkpoint carries its config, and the reloaded model predicts identically
    path = model.save(tmp_path / "stgcn.pt")
    again = STGCNForecaster.load(path)
    assert again.model is not None and again.model.cfg == model.model.cfg
    np.testing.assert_array_equal(again.predict(hist), pred)


def test_training_is_seeded() -> None:
    tensor, _ = _planted(days=70)
    train = history_view(tensor, 24 * 65)
    kw = dict(
        model={"temporal_channels": 4, "spatial_channels": 2, "input_steps": 7, "blocks": 1},
        train=TrainConfig(epochs=3, validation_days=10, seed=3),
    )
    a = STGCNForecaster(**kw).fit(train).predict(train)
    kw["train"] = TrainConfig(epochs=3, validation_days=10, seed=3)
    b = STGCNForecaster(**kw).fit(train).predict(train)
    np.testing.assert_array_equal(a, b)
