"""Spatio-temporal graph convolutional network (Yu, Yin & Zhu, IJCAI 2018).

Plain PyTorch. Each ST-Conv block is a gated temporal convolution (GLU), a
graph convolution on a sparse normalised adjacency (Chebyshev of order K, or
the first-order Kipf & Welling form), ReLU, another gated temporal
convolution, a LayerNorm over channels and dropout; an output layer
collapses the remaining time steps and maps to the forecast horizon.

Nothing is tied to the number of zones: weights act on channels and time,
the graph is an argument of ``forward`` (built by :func:`graph_operator` for
any adjacency), and batch × time × zones are handled by tensor ops and one
sparse matrix product per graph hop, never a Python loop over them.

The output is a log-rate *residual* added to a given log baseline (the
zone's training rate × the hour-of-week profile), and the last layer starts
at zero, so an untrained model forecasts the baseline and training learns
where and when to depart from it.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
import torch
from torch import nn

from forecasting.models.configs import STGCNConfig


def graph_operator(adjacency: sp.spmatrix, kind: str = "cheb") -> torch.Tensor:
    """The sparse operator a graph conv multiplies by, for any zone count.

    ``cheb``: the scaled Laplacian L̃ = 2L/λ_max − I with λ_max ≈ 2, i.e.
    −D^{-1/2} A D^{-1/2}; ``first_order``: D̃^{-1/2}(A + I)D̃^{-1/2}.
    Isolated zones get zero rows (cheb) or a self loop only (first order).
    """
    a = sp.csr_matrix(adjacency, dtype=np.float64)
    a = ((a + a.T) > 0).astype(np.float64)
    a.setdiag(0)
    a.eliminate_zeros()
    if kind == "first_order":
        a = a + sp.identity(a.shape[0])
    deg = np.asarray(a.sum(axis=1)).ravel()
    inv = np.where(deg > 0, 1.0 / np.sqrt(np.maximum(deg, 1e-12)), 0.0)
    op = sp.diags(inv) @ a @ sp.diags(inv)
    if kind == "cheb":
        op = -op
    op = sp.coo_matrix(op)
    idx = torch.from_numpy(np.vstack([op.row, op.col]).astype(np.int64))
    val = torch.from_numpy(op.data.astype(np.float32))
    return torch.sparse_coo_tensor(idx, val, op.shape, check_invariants=True).coalesce()


def _spmm_nodes(op: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
    """Apply a [Z, Z] sparse operator along the last (zone) axis of x [B, C, T, Z]."""
    b, c, t, z = x.shape
    flat = x.permute(3, 0, 1, 2).reshape(z, b * c * t)
    out = torch.sparse.mm(op, flat)
    return out.reshape(z, b, c, t).permute(1, 2, 3, 0)


class TemporalGatedConv(nn.Module):
    """(P + residual) ⊙ σ(Q): a causal 'valid' convolution along time, per zone."""

    def __init__(self, c_in: int, c_out: int, kt: int) -> None:
        super().__init__()
        self.kt = kt
        self.conv = nn.Conv2d(c_in, 2 * c_out, kernel_size=(kt, 1))
        self.residual = nn.Conv2d(c_in, c_out, kernel_size=1) if c_in != c_out else nn.Identity()

    def forward(self, x: torch.Tensor) -> torch.Tensor:  # [B, C, T, Z] -> [B, C', T-kt+1, Z]
        p, q = self.conv(x).chunk(2, dim=1)
        res = self.residual(x[:, :, self.kt - 1 :, :])
        return (p + res) * torch.sigmoid(q)


class GraphConv(nn.Module):
    """Chebyshev (order K) or first-order spectral graph convolution on channels."""

    def __init__(self, c_in: int, c_out: int, *, kind: str, k: int) -> None:
        super().__init__()
        self.kind = kind
        self.k = k if kind == "cheb" else 1
        self.weight = nn.Parameter(torch.empty(self.k, c_in, c_out))
        self.bias = nn.Parameter(torch.zeros(c_out))
        nn.init.xavier_uniform_(self.weight.view(self.k * c_in, c_out))

    def forward(self, x: torch.Tensor, op: torch.Tensor) -> torch.Tensor:
        if self.kind == "first_order":
            terms = [_spmm_nodes(op, x)]
        else:
            terms = [x]
            if self.k > 1:
                terms.append(_spmm_nodes(op, x))
            for _ in range(2, self.k):
                terms.append(2 * _spmm_nodes(op, terms[-1]) - terms[-2])
        stacked = torch.stack(terms, dim=0)  # [K, B, C, T, Z]
        out = torch.einsum("kbctz,kcd->bdtz", stacked, self.weight)
        return out + self.bias.view(1, -1, 1, 1)


class STConvBlock(nn.Module):
    def __init__(self, c_in: int, cfg: STGCNConfig) -> None:
        super().__init__()
        self.t1 = TemporalGatedConv(c_in, cfg.temporal_channels, cfg.kt)
        self.g = GraphConv(
            cfg.temporal_channels, cfg.spatial_channels, kind=cfg.graph_conv, k=cfg.cheb_k
        )
        self.t2 = TemporalGatedConv(cfg.spatial_channels, cfg.temporal_channels, cfg.kt)
        self.norm = nn.LayerNorm(cfg.temporal_channels)
        self.drop = nn.Dropout(cfg.dropout)

    def forward(self, x: torch.Tensor, op: torch.Tensor) -> torch.Tensor:
        h = self.t1(x)
        h = torch.relu(self.g(h, op))
        h = self.t2(h)
        h = self.norm(h.permute(0, 2, 3, 1)).permute(0, 3, 1, 2)  # over channels only
        return self.drop(h)


class STGCN(nn.Module):
    """x [B, C_in, T, Z], static [Z, S], log_base [B, H, Z or 1] -> log-rate [B, H, Z]."""

    def __init__(self, cfg: STGCNConfig) -> None:
        super().__init__()
        self.cfg = cfg
        c = cfg.in_channels + cfg.static_features
        blocks = []
        for _ in range(cfg.blocks):
            blocks.append(STConvBlock(c, cfg))
            c = cfg.temporal_channels
        self.blocks = nn.ModuleList(blocks)
        remaining = cfg.input_steps - 2 * cfg.blocks * (cfg.kt - 1)
        self.collapse = TemporalGatedConv(c, c, remaining)
        self.out_norm = nn.LayerNorm(c)
        self.head = nn.Sequential(
            nn.Conv2d(c + cfg.static_features, c, kernel_size=1),
            nn.ReLU(),
            nn.Conv2d(c, cfg.residual_blocks, kernel_size=1),
        )
        # hour k of the horizon takes the residual of its block (few outputs: less overfitting)
        block_of_hour = torch.arange(cfg.horizon) * cfg.residual_blocks // cfg.horizon
        self.register_buffer("block_of_hour", block_of_hour, persistent=False)
        # weights of the baseline blend (softmax; equal at the start)
        self.mix_logits = nn.Parameter(torch.zeros(max(cfg.base_components, 1)))
        last = self.head[-1]
        assert isinstance(last, nn.Conv2d) and last.bias is not None
        nn.init.zeros_(last.weight)
        nn.init.zeros_(last.bias)

    def forward(
        self,
        x: torch.Tensor,
        static: torch.Tensor,
        log_base: torch.Tensor,
        op: torch.Tensor,
        components: torch.Tensor | None = None,
    ) -> torch.Tensor:
        """``components`` [B, R, Z]: R rate estimates per zone-hour (e.g. long-term, last
        4 weeks); their learned blend times exp(``log_base``) (then [B, H, 1], the
        hour-of-week profile) is the baseline. Without them ``log_base`` [B, H, Z] is it."""
        b, _, t, z = x.shape
        if t != self.cfg.input_steps:
            msg = f"STGCN: got {t} input steps, configured for {self.cfg.input_steps}"
            raise ValueError(msg)
        s = static.t().reshape(1, -1, 1, z)
        h = torch.cat([x, s.expand(b, -1, t, z)], dim=1)
        for block in self.blocks:
            h = block(h, op)
        h = self.collapse(h)  # [B, C, 1, Z]
        h = self.out_norm(h.permute(0, 2, 3, 1)).permute(0, 3, 1, 2)
        h = torch.cat([h, s.expand(b, -1, 1, z)], dim=1)
        residual = self.head(h)[:, :, 0, :][:, self.block_of_hour, :]  # [B, H, Z]
        if not self.cfg.network:
            residual = torch.zeros_like(residual)
        if components is not None:
            w = torch.softmax(self.mix_logits, dim=0).view(1, -1, 1)
            blend = (w * components).sum(dim=1, keepdim=True)  # [B, 1, Z]
            log_base = log_base + torch.log(blend.clamp_min(1e-9))
        return log_base + residual
