"""Attention that stays within a memory budget: `scaled_dot_product_attention` over chunks of the
queries, so that at most `budget` attention scores exist at once (softmax is per query, so chunking is
exact). Used by MP-mining over the M*N pair tokens and by HE-adapting over padded regions."""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor, nn


def chunked_attention(q: Tensor, k: Tensor, v: Tensor, budget: int, key_mask: Tensor | None = None) -> Tensor:
    """softmax(q k^T / sqrt(d)) v for q (..., Lq, d), k and v (..., Lk, d) with the same leading dims;
    `key_mask` (..., Lk) True for the keys that take part (each query needs one). Queries go in chunks of
    at most budget / (batch * Lk) (at least one). The attention always runs on 4-D (batch, heads, L, d)
    tensors: on the CPU only those reach the fused (flash) kernel; 2-D and 3-D ones take the slower
    math path, which materialises the scores."""
    lead, lq, lk = q.shape[:-2], q.shape[-2], k.shape[-2]
    if lq == 0 or lk == 0:
        return q.new_zeros((*q.shape[:-1], v.shape[-1]))
    if q.dim() != 4:
        q, k, v = (x.reshape(-1, 1, *x.shape[-2:]) for x in (q, k, v))
        key_mask = None if key_mask is None else key_mask.reshape(-1, 1, lk)
    step = max(1, budget // max(1, q.shape[0] * q.shape[1] * lk))
    mask = None if key_mask is None else key_mask[..., None, :]
    if step >= lq:
        out = F.scaled_dot_product_attention(q, k, v, attn_mask=mask)
    else:
        out = torch.cat([F.scaled_dot_product_attention(q[..., s : s + step, :], k, v, attn_mask=mask) for s in range(0, lq, step)], -2)
    return out.reshape(*lead, lq, v.shape[-1])


class MultiHeadAttention(nn.Module):
    """Multi-head attention of tokens x (..., L, dim) to memory m (..., Lm, dim) with an output
    projection, chunked to `budget` scores."""

    def __init__(self, dim: int, heads: int, budget: int):
        super().__init__()
        self.heads, self.budget = heads, budget
        self.q, self.k, self.v, self.out = (nn.Linear(dim, dim) for _ in range(4))

    def _split(self, x: Tensor) -> Tensor:
        *lead, n, d = x.shape
        return x.view(*lead, n, self.heads, d // self.heads).transpose(-3, -2)  # (..., heads, n, d/heads)

    def forward(self, x: Tensor, m: Tensor, key_mask: Tensor | None = None) -> Tensor:
        """`key_mask` (..., Lm) True for the memory tokens that take part (at least one per row)."""
        heads = None if key_mask is None else key_mask[..., None, :].expand(*key_mask.shape[:-1], self.heads, key_mask.shape[-1])
        att = chunked_attention(self._split(self.q(x)), self._split(self.k(m)), self._split(self.v(m)), self.budget, heads)
        return self.out(att.transpose(-3, -2).reshape(x.shape))
