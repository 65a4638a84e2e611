"""The benchmarks' matmul FLOP counter (`benchmarks/_flops.py`) on programs whose FLOPs are
known by hand: scan bodies count once per step, cond its costliest branch, gradients their
backward dots."""

from __future__ import annotations

import sys
from pathlib import Path

import jax
import jax.numpy as jnp

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "benchmarks"))

from _flops import matmul_flops, matmul_rate, top_shapes  # noqa: E402

B, K, N, STEPS = 8, 16, 32, 5


def scan_of_matmuls(x, w, v):
    """`STEPS` x (`[B, K] @ [K, N]` then `[B, N] @ [N, K]`), and one `[B, K] @ [K, N]` after."""

    def body(carry, _):
        return jnp.tanh((carry @ w) @ v), None

    carry, _ = jax.lax.scan(body, x, None, length=STEPS)
    return carry @ w


def test_scan_of_matmuls_counts_every_step():
    x, w, v = jnp.ones((B, K)), jnp.ones((K, N)), jnp.ones((N, K))
    flops, shapes = matmul_flops(jax.jit(scan_of_matmuls), x, w, v)  # through the pjit too
    assert flops == STEPS * (2 * B * K * N + 2 * B * N * K) + 2 * B * K * N
    assert shapes[(1, B, K, N)] == STEPS + 1 and shapes[(1, B, N, K)] == STEPS
    assert top_shapes(shapes, 1)[0][0] == (1, B, K, N)


def test_gradient_counts_the_backward_dots_and_cond_its_costliest_branch():
    x, w = jnp.ones((B, K)), jnp.ones((K, N))
    loss = lambda w: (x @ w).sum()  # noqa: E731
    flops, _ = matmul_flops(jax.grad(loss), w)
    assert flops == 2 * (2 * B * K * N)  # forward and the weight cotangent x^T g

    def branchy(p, x, w):
        return jax.lax.cond(p, lambda: (x @ w) @ w.T, lambda: x)

    flops, _ = matmul_flops(branchy, True, x, w)
    assert flops == 2 * B * K * N + 2 * B * N * K
    batched, shapes = matmul_flops(
        jax.vmap(lambda a, b: a @ b), jnp.ones((3, B, K)), w[None] * jnp.ones((3, 1, 1))
    )
    assert batched == 3 * 2 * B * K * N and shapes[(3, B, K, N)] == 1


def test_matmul_rate_is_positive():
    assert matmul_rate((1, 32, 32, 32), seconds=0.01) > 0
