"""RoPE 2D against the SPEC formula on hand-checkable cases."""

import math

import torch

from mfos_ref import RoPE2D, attention_core


def rope(x, pos, freq=100.0):
    """x: [T, D] single head; pos: [T, 2]."""
    return RoPE2D(freq)(x[None, None].double(), torch.as_tensor(pos)[None])[0, 0]


def test_position_zero_is_identity():
    x = torch.randn(3, 16, dtype=torch.float64)
    assert torch.equal(rope(x, [[0, 0]] * 3), x)


def test_single_pair_known_angle():
    # D = 8: y-half [0, 4), pairs (0, 2) and (1, 3); x-half [4, 8), pairs (4, 6), (5, 7).
    # Pair j = 0 has theta = p; j = 1 has theta = p * 100^(-2/4) = p / 10.
    x = torch.zeros(1, 8, dtype=torch.float64)
    x[0, 0] = 1.0            # a of the first y pair
    x[0, 5] = 1.0            # a of the second x pair
    y = rope(x, [[2, 3]])
    expect = torch.zeros(8, dtype=torch.float64)
    expect[0], expect[2] = math.cos(2.0), math.sin(2.0)      # rotated by y = 2
    expect[5], expect[7] = math.cos(0.3), math.sin(0.3)      # rotated by x * 0.1 = 0.3
    torch.testing.assert_close(y[0], expect, rtol=0, atol=1e-12)


def test_b_component_formula():
    # b' = b cos + a sin, a' = a cos - b sin, with a = 0, b = 1, theta = 1 (y = 1, j = 0)
    x = torch.zeros(1, 8, dtype=torch.float64)
    x[0, 2] = 1.0
    y = rope(x, [[1, 0]])
    assert abs(y[0, 0] - (-math.sin(1.0))) < 1e-12
    assert abs(y[0, 2] - math.cos(1.0)) < 1e-12


def test_frequency_base():
    # D = 16, half H = 8: pair j rotates by p * freq^(-2j/8).
    freq = 37.0
    for j in range(4):
        x = torch.zeros(1, 16, dtype=torch.float64)
        x[0, 8 + j] = 1.0                       # x-half, pair j
        p = 5
        y = rope(x, [[0, p]], freq)
        theta = p * freq ** (-2 * j / 8)
        assert abs(y[0, 8 + j] - math.cos(theta)) < 1e-12
        assert abs(y[0, 8 + j + 4] - math.sin(theta)) < 1e-12


def test_norm_preserved():
    x = torch.randn(20, 32, dtype=torch.float64)
    pos = torch.randint(0, 50, (20, 2))
    torch.testing.assert_close(rope(x, pos).norm(dim=-1), x.norm(dim=-1))


def test_relative_position_invariance():
    q = torch.randn(1, 24, dtype=torch.float64)
    k = torch.randn(1, 24, dtype=torch.float64)
    p, pk = torch.tensor([[3, 7]]), torch.tensor([[11, 2]])
    base = (rope(q, p) * rope(k, pk)).sum()
    for d in ([1, 0], [0, 5], [-3, 4], [40, 17]):
        d = torch.tensor([d])
        shifted = (rope(q, p + d) * rope(k, pk + d)).sum()
        assert abs(shifted - base) < 1e-10
    # and it does depend on the offset itself
    assert abs((rope(q, p) * rope(k, pk + torch.tensor([[1, 0]]))).sum() - base) > 1e-6


def test_heads_rotated_independently():
    # attention_core splits heads by columns h*hd..(h+1)*hd before RoPE.
    heads, hd = 3, 8
    q = torch.randn(1, 4, heads * hd, dtype=torch.float64)
    k = torch.randn(1, 5, heads * hd, dtype=torch.float64)
    v = torch.randn(1, 5, heads * hd, dtype=torch.float64)
    qpos, kpos = torch.randint(0, 9, (1, 4, 2)), torch.randint(0, 9, (1, 5, 2))
    out = attention_core(q, k, v, heads, qpos, kpos, RoPE2D(100.0))
    for h in range(heads):
        sl = slice(h * hd, (h + 1) * hd)
        qh = torch.stack([rope(q[0, :, sl][t:t + 1], qpos[0, t:t + 1])[0] for t in range(4)])
        kh = torch.stack([rope(k[0, :, sl][t:t + 1], kpos[0, t:t + 1])[0] for t in range(5)])
        att = torch.softmax(qh @ kh.T / math.sqrt(hd), dim=-1)
        torch.testing.assert_close(out[0, :, sl], att @ v[0, :, sl])
