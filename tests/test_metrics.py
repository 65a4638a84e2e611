"""lrxr.metrics against plain-Python references on random walks over real Matterport3D graphs,
the published doctest values, and the padding / batching / jit / vmap contracts."""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import networkx as nx
import numpy as np
import pytest
import walks
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from walks import random_walk

from lrxr import metrics

PAD = -1
L = 32  # padded length of every trajectory in the randomized tests (one compile per metric)
B = 6
# Small scans, one with several connected components (unreachable pairs are inf).
SCANS = ("YVUC4YcDtcY", "q9vSo1VnCiC", "17DRP5sb8fy")

THRESHOLDED = ("ndtw", "sdtw", "cls", "success", "oracle_success", "spl")
ALL = ("dtw", "navigation_error", "path_length", *THRESHOLDED)


# ------------------------------------------------------------------------------ references


def ref_dtw(d, q, r, weight=None):
    """Ilharco et al. 2019 recurrence, double loop as in the published code."""
    n, m = len(q), len(r)
    weight = [1.0] * m if weight is None else weight
    table = [[math.inf] * (m + 1) for _ in range(n + 1)]
    table[0][0] = 0.0
    for i in range(1, n + 1):
        for j in range(1, m + 1):
            cost = float(d[q[i - 1], r[j - 1]]) * weight[j - 1]
            table[i][j] = cost + min(table[i - 1][j], table[i][j - 1], table[i - 1][j - 1])
    return table[n][m]


def ref_path_length(d, p):
    return sum(float(d[a, b]) for a, b in zip(p[:-1], p[1:], strict=True))


def ref_metrics(d, q, r, th):
    ne = float(d[q[-1], r[-1]])
    sr = float(ne < th)
    dtw = ref_dtw(d, q, r)
    ndtw = math.exp(-dtw / (len(r) * th))
    shortest = float(d[q[0], r[-1]])
    pl = ref_path_length(d, q)
    if not math.isfinite(shortest):
        ratio = 0.0
    elif max(shortest, pl) == 0:
        ratio = 1.0
    else:
        ratio = shortest / max(shortest, pl)
    pc = np.mean([math.exp(-min(float(d[x, y]) for y in q) / th) for x in r])
    epl = pc * ref_path_length(d, r) if pc > 0 else 0.0
    if not math.isfinite(epl):
        ls = 0.0
    elif epl + abs(epl - pl) == 0:
        ls = 1.0
    else:
        ls = epl / (epl + abs(epl - pl))
    return {
        "dtw": dtw,
        "ndtw": ndtw,
        "sdtw": sr * ndtw,
        "success": sr,
        "oracle_success": float(any(float(d[x, r[-1]]) < th for x in q)),
        "navigation_error": ne,
        "path_length": pl,
        "spl": sr * ratio,
        "cls": pc * ls,
    }


# ------------------------------------------------------------------------------ helpers


def pad(paths, width=L, fill=PAD):
    return walks.pad(paths, width, fill)


def call(name, d, q, n, r, m, th=3.0):
    fn = getattr(metrics, name)
    if name in THRESHOLDED:
        return np.asarray(fn(d, q, n, r, m, threshold=th))
    return np.asarray(fn(d, q, n, r, m))


def assert_close(actual, expected, name):
    actual, expected = np.asarray(actual, np.float64), np.asarray(expected, np.float64)
    assert not np.isnan(actual).any(), name
    np.testing.assert_array_equal(np.isinf(actual), np.isinf(expected), err_msg=name)
    finite = np.isfinite(expected)
    np.testing.assert_allclose(actual[finite], expected[finite], rtol=1e-5, atol=1e-6, err_msg=name)


@pytest.fixture(scope="module")
def graphs(data_dir):
    """The test scans, distances padded (inf) to one size so each metric compiles once."""
    from lrxr.graphs import load_graph

    loaded = [load_graph(data_dir / "connectivity" / f"{s}_connectivity.json") for s in SCANS]
    size = max(g.distances.shape[0] for g in loaded)
    padded = []
    for g in loaded:
        k = g.distances.shape[0]
        table = np.full((size, size), np.inf, np.float32)
        table[:k, :k] = g.distances
        padded.append(g.replace(distances=table))
    return padded


def grid_graph():
    """The 3x4 unit grid of the published DTW / CLS doctests; node (x, y)."""
    g = nx.grid_2d_graph(4, 3)
    nodes = sorted(g.nodes())
    index = {v: i for i, v in enumerate(nodes)}
    d = np.full((len(nodes), len(nodes)), np.inf, np.float32)
    for a, lengths in nx.all_pairs_shortest_path_length(g):
        for b, v in lengths.items():
            d[index[a], index[b]] = v
    return d, index


# ------------------------------------------------------------------------------ published values


def test_published_dtw_values():
    d, index = grid_graph()
    prediction = [index[p] for p in [(0, 0), (1, 0), (2, 0), (3, 0)]]
    reference = [index[p] for p in [(0, 0), (1, 0), (2, 1), (3, 2)]]
    q, n = pad([prediction, prediction[:2]], 8)
    r, m = pad([reference, reference], 8)
    assert call("dtw", d, q, n, r, m)[0] == pytest.approx(3.0, rel=1e-6)
    assert call("ndtw", d, q, n, r, m)[0] == pytest.approx(0.7788007830714049, rel=1e-6)
    assert call("sdtw", d, q, n, r, m)[1] == 0.0


def test_published_cls_values():
    d, index = grid_graph()
    reference = [(0, 0), (1, 0), (1, 1), (2, 1), (2, 2), (3, 2)]
    predictions = [
        reference,
        [(0, 0), (0, 1), (1, 1), (2, 1), (3, 1), (3, 2)],
        [(0, 1), (1, 1), (2, 1), (3, 1)],
    ]
    q, n = pad([[index[p] for p in path] for path in predictions], 8)
    r, m = pad([[index[p] for p in reference]] * 3, 8)
    np.testing.assert_allclose(
        call("cls", d, q, n, r, m), [1.0, 0.8199491512586387, 0.6435694620652272], rtol=1e-6
    )


# ------------------------------------------------------------------------------ randomized


@settings(
    max_examples=12, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(
    scan=st.integers(0, len(SCANS) - 1),
    seed=st.integers(0, 2**31 - 1),
    th=st.sampled_from([1.0, 3.0, 5.5]),
)
def test_metrics_match_reference_on_real_graphs(graphs, scan, seed, th):
    graph = graphs[scan]
    rng = np.random.default_rng(seed)
    preds = [random_walk(graph, rng, int(rng.integers(1, L + 1))) for _ in range(B)]
    refs = [random_walk(graph, rng, int(rng.integers(1, L + 1))) for _ in range(B)]
    preds[0] = refs[0]  # identical trajectories
    refs[1] = refs[1][:1]  # a length-1 reference
    q, n = pad(preds)
    r, m = pad(refs)
    expected = [ref_metrics(graph.distances, p, rr, th) for p, rr in zip(preds, refs, strict=True)]
    for name in ALL:
        assert_close(call(name, graph.distances, q, n, r, m, th), [e[name] for e in expected], name)


def test_shared_and_per_episode_distances_agree(graphs):
    rng = np.random.default_rng(0)
    rows = [(g, random_walk(g, rng, 7), random_walk(g, rng, 9)) for g in graphs]
    tables = np.stack([g.distances for g, _, _ in rows])  # [B, N, N]
    q, n = pad([p for _, p, _ in rows], 12)
    r, m = pad([p for _, _, p in rows], 12)
    for name in ALL:
        batched = call(name, tables, q, n, r, m)
        for b in range(len(rows)):
            shared = call(name, tables[b], q, n, r, m)
            np.testing.assert_array_equal(batched[b], shared[b], err_msg=name)


# ------------------------------------------------------------------------------ contracts


@pytest.fixture(scope="module")
def episode(graphs):
    graph = graphs[1]
    rng = np.random.default_rng(7)
    preds = [random_walk(graph, rng, int(rng.integers(1, 20))) for _ in range(9)]
    refs = [random_walk(graph, rng, int(rng.integers(1, 20))) for _ in range(9)]
    return graph.distances, preds, refs


def test_padding_never_changes_results(episode):
    d, preds, refs = episode
    q, n = pad(preds, 20)
    r, m = pad(refs, 20)
    rng = np.random.default_rng(1)
    q_wide, _ = pad(preds, 31, fill=0)
    r_wide, _ = pad(refs, 25, fill=0)
    # garbage in the padding: huge, negative and in-range values
    garbage = rng.integers(-(2**30), 2**30, q_wide.shape).astype(np.int32)
    mask = np.arange(31)[None, :] >= n[:, None]
    q_wide = np.where(mask, garbage, q_wide)
    r_wide = np.where(
        np.arange(25)[None, :] >= m[:, None], rng.integers(0, d.shape[0], r_wide.shape), r_wide
    ).astype(np.int32)
    same_width_q = np.where(np.arange(20)[None, :] >= n[:, None], garbage[:, :20], q)
    same_width_r = np.where(np.arange(20)[None, :] >= m[:, None], r_wide[:, :20], r)
    for name in ALL:
        expected = call(name, d, q, n, r, m)
        # same shapes, garbage in the padding: bit-identical
        np.testing.assert_array_equal(
            expected, call(name, d, same_width_q, n, same_width_r, m), err_msg=name
        )
        # wider padding: equal up to float summation order
        np.testing.assert_allclose(
            expected, call(name, d, q_wide, n, r_wide, m), rtol=1e-6, err_msg=name
        )


def test_batch_size_invariance(episode):
    d, preds, refs = episode
    q, n = pad(preds, 20)
    r, m = pad(refs, 20)
    for name in ("dtw", "cls", "spl"):
        full = call(name, d, q, n, r, m)
        for lo, hi in [(0, 1), (5, 9)]:
            np.testing.assert_array_equal(
                full[lo:hi], call(name, d, q[lo:hi], n[lo:hi], r[lo:hi], m[lo:hi]), name
            )


def test_jit_and_vmap_equivalence(episode):
    d, preds, refs = episode
    q, n = pad(preds, 20)
    r, m = pad(refs, 20)
    d = jnp.asarray(d)
    singles = {
        "dtw": metrics.dtw_single,
        "ndtw": metrics.ndtw_single,
        "cls": metrics.cls_single,
        "spl": metrics.spl_single,
        "oracle_success": metrics.oracle_success_single,
    }
    for name, single in singles.items():
        eager = call(name, d, q, n, r, m)
        jitted = jax.jit(getattr(metrics, name))(d, q, n, r, m)
        vmapped = jax.vmap(single, in_axes=(None, 0, 0, 0, 0))(d, q, n, r, m)
        one = jax.jit(single)(d, q[3], n[3], r[3], m[3])
        np.testing.assert_allclose(jitted, eager, rtol=1e-6, err_msg=name)
        np.testing.assert_allclose(vmapped, eager, rtol=1e-6, err_msg=name)
        np.testing.assert_allclose(one, eager[3], rtol=1e-6, err_msg=name)
    # nested vmap ([S, B] batches) equals the flat batch
    qs, ns, rs, ms = (x[:8].reshape(2, 4, *x.shape[1:]) for x in (q, n, r, m))
    nested = jax.vmap(
        jax.vmap(metrics.dtw_single, in_axes=(None, 0, 0, 0, 0)), in_axes=(None, 0, 0, 0, 0)
    )(d, qs, ns, rs, ms)
    np.testing.assert_allclose(nested.reshape(-1), call("dtw", d, q, n, r, m)[:8], rtol=1e-6)
    # vmapping over the distances only
    stack = jnp.stack([d, d * 2])
    over_d = jax.vmap(metrics.dtw_single, in_axes=(0, None, None, None, None))(
        stack, q[0], n[0], r[0], m[0]
    )
    np.testing.assert_allclose(
        over_d, [call("dtw", d, q, n, r, m)[0] * k for k in (1, 2)], rtol=1e-6
    )


def test_unreachable_pairs_are_inf_never_nan():
    inf = np.inf
    d = np.array([[0, 1, inf], [1, 0, inf], [inf, inf, 0]], np.float32)
    q, n = pad([[0, 1], [2], [0, 2], [2, 2]], 4)
    r, m = pad([[0, 1], [0, 1], [1], [2]], 4)
    out = {name: call(name, d, q, n, r, m) for name in ALL}
    for name, value in out.items():
        assert not np.isnan(value).any(), name
    np.testing.assert_array_equal(out["dtw"], [0.0, inf, inf, 0.0])
    np.testing.assert_array_equal(out["ndtw"], [1.0, 0.0, 0.0, 1.0])
    np.testing.assert_array_equal(out["navigation_error"], [0.0, inf, inf, 0.0])
    np.testing.assert_array_equal(out["path_length"], [1.0, 0.0, inf, 0.0])
    np.testing.assert_array_equal(out["success"], [1.0, 0.0, 0.0, 1.0])
    np.testing.assert_array_equal(out["spl"], [1.0, 0.0, 0.0, 1.0])
    assert out["cls"][2] == 0.0 and out["cls"][3] == 1.0


def test_length_one_and_identical_trajectories():
    d, _ = grid_graph()
    q, n = pad([[3], [0, 1, 2]], 4)
    out = {name: call(name, d, q, n, q, n) for name in ALL}
    np.testing.assert_array_equal(out["dtw"], [0.0, 0.0])
    for name in ("ndtw", "sdtw", "success", "oracle_success", "spl", "cls"):
        np.testing.assert_array_equal(out[name], [1.0, 1.0], err_msg=name)


def test_success_is_strict_everywhere():
    d = np.array([[0.0, 3.0], [3.0, 0.0]], np.float32)
    q, n = pad([[0]], 2)
    r, m = pad([[1]], 2)
    assert not bool(metrics.within(jnp.float32(3.0), 3.0))
    for name in ("success", "oracle_success", "sdtw", "spl"):
        assert call(name, d, q, n, r, m, th=3.0)[0] == 0.0, name
        assert call(name, d, q, n, r, m, th=3.0001)[0] > 0.0, name


def test_bad_input_raises_clear_errors():
    d, _ = grid_graph()
    q, n = pad([[0, 1]], 4)
    with pytest.raises(ValueError, match="prediction_length must lie in"):
        metrics.dtw(d, q, np.array([0]), q, n)
    with pytest.raises(ValueError, match="reference_length must lie in"):
        metrics.dtw(d, q, n, q, np.array([5]))
    with pytest.raises(ValueError, match="not a node index"):
        metrics.dtw(d, np.array([[0, 99, PAD, PAD]]), n, q, n)
    with pytest.raises(ValueError, match=r"\[N, N\] or \[B, N, N\]"):
        metrics.dtw(d[:, :5], q, n, q, n)
    with pytest.raises(ValueError, match="batch"):
        metrics.dtw(np.stack([d, d]), q, n, q, n)
    with pytest.raises(ValueError, match="integer"):
        metrics.dtw(d, q.astype(np.float32), n, q, n)
    with pytest.raises(ValueError, match="threshold must be positive"):
        metrics.ndtw(d, q, n, q, n, threshold=0.0)


BACKENDS = ("xla", "cpu") if metrics.dtw_cpu.available() else ("xla",)


@pytest.mark.parametrize("backend", BACKENDS)
def test_large_batches_run_in_chunks(monkeypatch, backend):
    """Batches above _CHUNK are split into chunks (XLA); results do not depend on it."""
    rng = np.random.default_rng(11)
    d = rng.random((7, 7)).astype(np.float32) * 5
    d = d + d.T
    q = rng.integers(0, 7, (11, 5)).astype(np.int32)
    r = rng.integers(0, 7, (11, 3)).astype(np.int32)
    n = rng.integers(1, 6, 11).astype(np.int32)
    m = rng.integers(1, 4, 11).astype(np.int32)
    whole = [ref_dtw(d, q[b, : n[b]], r[b, : m[b]]) for b in range(11)]
    monkeypatch.setattr(metrics, "_CHUNK", 3)
    chunked = metrics.batched_dtw(d, q, n, r, m, backend=backend)
    np.testing.assert_allclose(chunked, whole, rtol=1e-6)
    per_episode = metrics.batched_dtw(np.stack([d] * 11), q, n, r, m, backend=backend)
    np.testing.assert_allclose(per_episode, whole, rtol=1e-6)


def bucket_case():
    """23 episodes of 1-20 nodes on a 9-node graph with an unreachable node, focal-style
    weights (1 or 10), extreme shapes; and the reference DTW of each."""
    rng = np.random.default_rng(12)
    size, batch, length = 9, 23, 20  # buckets 8/16/20 on both axes
    d = rng.random((size, size)).astype(np.float32) * 5
    d = d + d.T
    d[:, 8] = d[8, :] = np.inf  # node 8 is unreachable from the others
    d[8, 8] = 0.0
    q = rng.integers(0, size, (batch, length)).astype(np.int32)
    r = rng.integers(0, size, (batch, length)).astype(np.int32)
    n = rng.integers(1, length + 1, batch).astype(np.int32)
    m = rng.integers(1, length + 1, batch).astype(np.int32)
    n[:3], m[:3] = length, 1  # extreme shapes
    n[3:6], m[3:6] = 1, length
    w = np.where(rng.random((batch, length)) < 0.3, 10.0, 1.0).astype(np.float32)
    want = [ref_dtw(d, q[b, : n[b]], r[b, : m[b]], list(w[b, : m[b]])) for b in range(batch)]
    assert np.isinf(want).any() and np.isfinite(want).any()
    return d, q, n, r, m, w, want


def test_length_buckets_are_exact_and_bit_identical(monkeypatch):
    """Large batches are sorted into static length buckets (several ``lax.switch`` branches
    here, and chunks that mix buckets); every episode's DTW is the same, bit for bit, as
    with the single full-shape kernel, with shared and per-episode distances, weights,
    unreachable pairs, under jit and with concrete inputs."""
    d, q, n, r, m, w, want = bucket_case()
    batch = len(want)

    def batched(distances):
        return metrics.batched_dtw(distances, q, n, r, m, w, backend="xla")

    full = batched(d)  # B <= _CHUNK: one kernel
    monkeypatch.setattr(metrics, "_CHUNK", 4)
    shared = batched(d)
    per_episode = batched(np.stack([d] * batch))
    traced = jax.jit(batched)(d)
    np.testing.assert_allclose(full, want, rtol=1e-5)
    for got in (shared, per_episode, traced):
        np.testing.assert_array_equal(got, full)


needs_numba = pytest.mark.skipif(
    not metrics.dtw_cpu.available(), reason="numba is not installed: no CPU DTW kernel"
)


@needs_numba
@pytest.mark.parametrize("chunk", [256, 5])
def test_cpu_and_xla_kernels_agree_bit_for_bit(graphs, monkeypatch, chunk):
    """The compiled row DP and the XLA wavefront (one kernel, or length buckets when the
    batch exceeds ``_CHUNK``) give identical float32 values on random walks over real graphs,
    weighted or not, shared or per-episode distances, concrete or under ``jit``."""
    monkeypatch.setattr(metrics, "_CHUNK", chunk)
    rng = np.random.default_rng(chunk)
    batch = 24
    g = graphs[2]
    size = g.distances.shape[0]
    paths = [random_walk(g, rng, int(rng.integers(1, L + 1))) for _ in range(2 * batch)]
    q, n = pad(paths[:batch])
    r, m = pad(paths[batch:])
    w = np.where(rng.random((batch, L)) < 0.2, 10.0, 1.0).astype(np.float32)
    tables = (g.distances, np.stack([graphs[b % 3].distances for b in range(batch)]))
    for table in tables:
        assert table.shape[-1] == size
        for weight in (None, w):
            cpu = metrics.batched_dtw(table, q, n, r, m, weight, backend="cpu")
            xla = metrics.batched_dtw(table, q, n, r, m, weight, backend="xla")
            auto = jax.jit(metrics.batched_dtw)(table, q, n, r, m, weight)
            np.testing.assert_array_equal(cpu, xla)
            np.testing.assert_array_equal(auto, cpu)
    finite = np.isfinite(cpu)
    assert finite.any()
    want = [ref_dtw(tables[1][b], q[b, : n[b]], r[b, : m[b]], list(w[b, : m[b]]))
            for b in range(batch)]
    assert_close(cpu, want, "weighted dtw, per-episode distances")


@needs_numba
def test_auto_backend_runs_the_cpu_kernel_on_cpu():
    """Under jit on CPU the metrics lower to the host callback of the compiled kernel; with
    ``backend="xla"`` to the wavefront scan."""
    d = np.ones((4, 4), np.float32)
    q = np.zeros((3, 5), np.int32)
    n = np.ones(3, np.int32)
    auto = jax.jit(metrics.dtw).lower(d, q, n, q, n).as_text()
    xla = jax.jit(lambda *a: metrics.batched_dtw(*a, backend="xla")).lower(d, q, n, q, n)
    assert "callback" in auto and "while" not in auto
    assert "callback" not in xla.as_text()


def test_backend_choice_and_missing_numba(monkeypatch):
    d = np.ones((4, 4), np.float32)
    q = np.zeros((2, 3), np.int32)
    n = np.array([1, 3], np.int32)
    with pytest.raises(ValueError, match="backend must be one of"):
        metrics.batched_dtw(d, q, n, q, n, backend="gpu")
    monkeypatch.setattr(metrics.dtw_cpu, "numba", None)
    with pytest.raises(RuntimeError, match="needs numba"):
        metrics.batched_dtw(d, q, n, q, n, backend="cpu")
    np.testing.assert_array_equal(metrics.batched_dtw(d, q, n, q, n), [1.0, 3.0])


@needs_numba
def test_cpu_kernel_is_memory_safe_on_unchecked_traced_input():
    """Under jit nothing validates lengths or node ids; the compiled kernel clamps them
    instead of reading outside its arrays (garbage in, a defined value out, no crash)."""
    d = np.arange(16, dtype=np.float32).reshape(4, 4)
    q = np.array([[0, 99, -5], [3, 2, 1]], np.int32)
    n = np.array([0, 7], np.int32)  # 0 -> 1 node, 7 -> all 3
    out = jax.jit(metrics.dtw)(d, q, n, q, n)
    want = [ref_dtw(d, [0], [0]), ref_dtw(d, [3, 2, 1], [3, 2, 1])]
    np.testing.assert_array_equal(out, want)


@needs_numba
def test_cpu_kernel_serves_concurrent_threads():
    """Two Python threads evaluating at once (the kernel's thread pool is entered under a
    lock) give the same numbers as one."""
    from concurrent.futures import ThreadPoolExecutor

    rng = np.random.default_rng(3)
    d = rng.random((30, 30)).astype(np.float32)
    batch = metrics.dtw_cpu._PARALLEL_MIN_BATCH  # the multi-threaded kernel
    q = rng.integers(0, 30, (batch, 12)).astype(np.int32)
    n = rng.integers(1, 13, batch).astype(np.int32)
    kernel = jax.jit(metrics.dtw)
    want = np.asarray(kernel(d, q, n, q[::-1], n[::-1]))
    with ThreadPoolExecutor(2) as pool:
        results = list(pool.map(lambda _: np.asarray(kernel(d, q, n, q[::-1], n[::-1])), range(8)))
    for got in results:
        np.testing.assert_array_equal(got, want)
