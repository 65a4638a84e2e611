"""`lrxr.metrics.trajectory`: local distance tables and the standard metric set over the
`[S, N, N]` distances of several scans, against the batched metrics on full tables."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from metric_refs import PAD, pad
from walks import random_walk

from lrxr import metrics

KEYS = ("sr", "osr", "ne", "tl", "spl", "ndtw", "sdtw", "cls")


def line_distances():
    """One scan: seven viewpoints on a line, 4 m apart (`[1, 7, 7]`)."""
    index = np.arange(7)
    return jnp.asarray(4.0 * np.abs(index[:, None] - index[None, :]), jnp.float32)[None]


def test_trajectory_metrics_of_a_known_walk():
    distances = line_distances()
    prediction = jnp.array([[0, 1, 2, 3, -1]])
    reference = jnp.array([[0, 1, 2, 3, 4]])
    values = metrics.trajectory_metrics(
        distances, jnp.array([0]), prediction, jnp.array([4]), reference, jnp.array([5])
    )
    assert sorted(values) == sorted(KEYS)
    assert float(values["ne"][0]) == pytest.approx(4.0)
    assert float(values["sr"][0]) == 0.0 and float(values["osr"][0]) == 0.0
    assert float(values["tl"][0]) == pytest.approx(12.0)
    wider = metrics.trajectory_metrics(
        distances,
        jnp.array([0]),
        prediction,
        jnp.array([4]),
        reference,
        jnp.array([5]),
        threshold=4.5,
    )
    assert float(wider["sr"][0]) == 1.0 and float(wider["spl"][0]) == pytest.approx(1.0)


def test_local_distances_renumber_into_the_visited_nodes(graphs):
    rng = np.random.default_rng(4)
    stack = np.stack([g.distances for g in graphs])  # [S, N, N]
    scan_index = np.array([0, 2, 1, 2], np.int32)
    q, n = pad([random_walk(graphs[s], rng, 6) for s in scan_index], 8)
    r, m = pad([random_walk(graphs[s], rng, 5) for s in scan_index], 7)
    table, q_local, r_local = metrics.local_distances(jnp.asarray(stack), scan_index, q, r)
    assert table.shape == (4, 15, 15) and q_local.shape == q.shape and r_local.shape == r.shape
    nodes = np.where(np.concatenate([q, r], 1) == PAD, 0, np.concatenate([q, r], 1))
    for b, s in enumerate(scan_index):
        want = stack[s][nodes[b][:, None], nodes[b][None, :]]
        np.testing.assert_array_equal(np.asarray(table[b]), want)
        np.testing.assert_array_equal(nodes[b][np.asarray(q_local[b])], nodes[b][:8])
        np.testing.assert_array_equal(nodes[b][np.asarray(r_local[b])], nodes[b][8:])


def test_trajectory_metrics_equal_the_metrics_on_full_tables(graphs):
    """The local tables change nothing: every metric equals the batched metric on each
    episode's full distance matrix, bit for bit, for walks across three real scans."""
    rng = np.random.default_rng(9)
    stack = np.stack([g.distances for g in graphs])
    scan_index = rng.integers(0, len(graphs), 10).astype(np.int32)
    q, n = pad([random_walk(graphs[s], rng, int(rng.integers(1, 13))) for s in scan_index], 12)
    r, m = pad([random_walk(graphs[s], rng, int(rng.integers(1, 10))) for s in scan_index], 9)
    values = metrics.trajectory_metrics(jnp.asarray(stack), scan_index, q, n, r, m)
    full = stack[scan_index]  # [B, N, N]
    args = (full, q, n, r, m)
    want = {
        "sr": metrics.success(*args),
        "osr": metrics.oracle_success(*args),
        "ne": metrics.navigation_error(*args),
        "tl": metrics.path_length(*args),
        "spl": metrics.spl(*args),
        "ndtw": metrics.ndtw(*args),
        "sdtw": metrics.sdtw(*args),
        "cls": metrics.cls(*args),
    }
    for key in KEYS:
        assert values[key].dtype == jnp.float32, key
        np.testing.assert_array_equal(np.asarray(values[key]), np.asarray(want[key]), key)
    jitted = jax.jit(metrics.trajectory_metrics)(jnp.asarray(stack), scan_index, q, n, r, m)
    for key in KEYS:
        np.testing.assert_array_equal(np.asarray(jitted[key]), np.asarray(values[key]), key)


def test_an_episode_scores_the_same_in_any_batch(graphs):
    """Scored alone, in batches of 16 or all 256 at once, every episode gets the same values
    bit for bit: what makes an evaluation at one batch size and `lrxr.evaluate` at another
    agree exactly. (With `jnp.sum` in PL and CLS, a batch of 64 against one of 256 moved PL
    in the last bits for 114 of 256 real walks.)"""
    rng = np.random.default_rng(11)
    stack = jnp.asarray(np.stack([g.distances for g in graphs]))
    scan_index = rng.integers(0, len(graphs), 256).astype(np.int32)
    q, n = pad([random_walk(graphs[s], rng, int(rng.integers(1, 22))) for s in scan_index], 21)
    r, m = pad([random_walk(graphs[s], rng, int(rng.integers(2, 8))) for s in scan_index], 7)
    score = jax.jit(metrics.trajectory_metrics)
    whole = score(stack, scan_index, q, n, r, m)
    for size in (16, 1):
        parts = [
            score(stack, *(x[i : i + size] for x in (scan_index, q, n, r, m)))
            for i in range(0, 32 if size == 1 else 256, size)
        ]
        for key in KEYS:
            joined = np.concatenate([np.asarray(p[key]) for p in parts])
            np.testing.assert_array_equal(joined, np.asarray(whole[key])[: len(joined)], key)
