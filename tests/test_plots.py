"""lrxr.plots: every figure holds what it is asked to draw (its axes, lines, images, titles and
the episodes, paths and landmarks it was given) and renders to a PNG without a display; the host
DTW is the metrics' DTW."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")  # before pyplot is imported anywhere: no display needed

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
from hypothesis import given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402
from matplotlib.text import Annotation  # noqa: E402

from lrxr import metrics, plots  # noqa: E402
from lrxr.data import load_landmark_rxr  # noqa: E402
from lrxr.graphs import load_graphs  # noqa: E402
from lrxr.synthetic import WorldConfig, WorldFiles, generate_world  # noqa: E402


@pytest.fixture(scope="module")
def world(tmp_path_factory):
    """A tiny synthetic world (two floors in some houses): graphs and one episode per scan."""
    config = WorldConfig.tiny(stairs_prob=1.0)
    files = WorldFiles(generate_world(tmp_path_factory.mktemp("world") / "w", config))
    graphs = load_graphs(files.connectivity_dir)
    episodes = load_landmark_rxr(files.landmark_rxr("train"), graphs)
    episode = max(episodes, key=lambda e: len(e.sub_paths))
    return graphs.graph(episode.scan), episode


def saved(fig, tmp_path, name: str):
    """Writes `fig` as a PNG and checks the file is a non-empty PNG."""
    path = tmp_path / f"{name}.png"
    fig.savefig(path, dpi=60)
    plots.pyplot().close(fig)
    data = path.read_bytes()
    assert len(data) > 1000 and data[:8] == b"\x89PNG\r\n\x1a\n"
    return path


def edge_count(graph) -> int:
    """Undirected edges of `graph`, each once."""
    return int(np.asarray(graph.neighbor_count).sum()) // 2


def legend_labels(ax) -> list[str]:
    return [text.get_text() for text in ax.get_legend().get_texts()]


def drawn(ax, color) -> list:
    """The lines of `ax` drawn in `color`."""
    rgba = matplotlib.colors.to_rgba(color)
    return [line for line in ax.lines if matplotlib.colors.to_rgba(line.get_color()) == rgba]


def test_plot_scan_with_path_sub_paths_and_sub_instructions(world, tmp_path):
    graph, episode = world
    fig = plots.plot_scan(
        graph,
        path=episode.path,
        sub_paths=episode.sub_paths,
        sub_instructions=episode.sub_instructions,
    )
    (ax,) = fig.axes
    assert ax.get_title() == graph.scan
    # Every edge, the path, and each sub-path in its own colour.
    assert len(ax.lines) == edge_count(graph) + 1 + len(episode.sub_paths)
    (path_line,) = [line for line in ax.lines if line.get_label() == "path"]
    positions = np.asarray(graph.positions)[[graph.index_of(v) for v in episode.path]]
    np.testing.assert_allclose(path_line.get_ydata(), positions[:, 1])  # floors shift only x
    sub_lines = ax.lines[-len(episode.sub_paths) :]
    assert [len(line.get_xdata()) for line in sub_lines] == [len(p) for p in episode.sub_paths]
    assert len({line.get_color() for line in sub_lines}) == len(episode.sub_paths)
    texts = [text.get_text() for text in ax.texts]
    numbers = [str(i + 1) for i in range(len(episode.sub_paths))]
    assert [t for t in texts if t.isdigit()] == numbers  # a numbered disc per landmark
    caption = next(t for t in texts if t.startswith("1. "))
    assert caption.count("\n") >= len(episode.sub_instructions) - 1
    assert all(f"{i + 1}. " in caption for i in range(len(episode.sub_instructions)))
    assert legend_labels(ax) == ["path", "start"]
    saved(fig, tmp_path, "scan")


def test_floor_labels_split_at_height_gaps():
    heights = np.array([0.1, 3.4, 0.0, 3.2, 6.9, 0.3])
    np.testing.assert_array_equal(plots.floor_labels(heights), [0, 1, 0, 1, 2, 0])
    assert plots.floor_labels(np.zeros(0)).shape == (0,)


def test_plot_episode_and_plot_reinit(world, tmp_path):
    graph, episode = world
    segments = [list(p) for p in episode.sub_paths]
    landmarks = [p[-1] for p in episode.sub_paths]
    failures = [(0, episode.sub_paths[0][0])]
    fig = plots.plot_episode(graph, episode.path, landmarks, segments, failures=failures)
    (ax,) = fig.axes
    assert ax.get_title() == graph.scan
    # One reference and one red line per predicted sub-trajectory: the episode drawn once.
    (reference,) = [line for line in ax.lines if line.get_label() == "reference"]
    assert len(reference.get_xdata()) == len(episode.path)
    assert len(drawn(ax, "tab:red")) == len(segments)
    assert legend_labels(ax) == [
        "reference",
        "landmarks",
        "prediction",
        "failure (re-initialized)",
        "start",
    ]
    stars = next(c for c in ax.collections if c.get_label() == "landmarks")
    assert len(stars.get_offsets()) == len(landmarks)
    saved(fig, tmp_path, "episode")

    fig = plots.plot_reinit(
        graph,
        episode.sub_paths,
        segments,
        failures,
        sub_instructions=episode.sub_instructions,
    )
    (ax,) = fig.axes
    assert ax.get_title() == f"{graph.scan}: 1 re-initialization(s)"
    wide = [line for line in ax.lines if line.get_linewidth() == 6]
    assert len(wide) == len(episode.sub_paths)  # the reference sub-paths, pale
    walked = [line for line in ax.lines if line.get_marker() == "."]
    assert len(walked) == sum(len(s) > 1 for s in segments)
    # The failure's arrow points at the landmark it was put back at (the sub-path's end).
    (arrow,) = [child for child in ax.get_children() if isinstance(child, Annotation)]
    np.testing.assert_allclose(arrow.xy, wide[0].get_xydata()[-1])
    caption = next(t.get_text() for t in ax.texts if t.get_text().startswith("1. "))
    assert caption.count("[failed]") == 1 and "[failed]" in caption.split("\n2. ")[0]
    assert legend_labels(ax) == ["failed -> put back", "start"]
    saved(fig, tmp_path, "reinit")


def test_plot_learning_curves(tmp_path):
    records = [
        {"phase": "il", "step": s, "metrics": {"loss": 1.0 / (s + 1), "sr": s / 10}}
        for s in range(5)
    ]
    records.append({"phase": "il/eval", "step": 4, "metrics": {"val_unseen/sr": 0.3}})
    records.append({"phase": "rl", "step": 6, "metrics": {"loss": 0.2, "sr": 0.5}})
    records.append({"phase": "rl/eval", "step": 6, "metrics": {"val_unseen/sr": 0.4}})
    fig = plots.plot_learning_curves(records)
    training, validation = fig.axes
    assert (training.get_title(), validation.get_title()) == ("training", "validation SR")
    lines = {line.get_label(): line for line in training.lines}
    assert list(lines) == ["IL loss", "IL train SR", "RL loss", "RL train SR"]
    np.testing.assert_allclose(lines["IL loss"].get_ydata(), [1 / (s + 1) for s in range(5)])
    np.testing.assert_allclose(lines["RL train SR"].get_xydata(), [[6, 0.5]])
    (curve, boundary) = validation.lines
    assert curve.get_label() == "val_unseen"
    np.testing.assert_allclose(curve.get_xydata(), [[4, 0.3], [6, 0.4]])
    np.testing.assert_allclose(boundary.get_xdata(), [4, 4])  # where IL ends
    saved(fig, tmp_path, "curves")


def test_plot_dtw_alignment_attention_histograms_bars_and_spread(tmp_path):
    rng = np.random.default_rng(0)
    cost = rng.random((6, 8)).astype(np.float32) * 5
    critical = np.array([False, False, True, False, False, True])
    fig = plots.plot_dtw_alignment(cost, critical=critical, weight=10)
    ax, colorbar = fig.axes
    weighted = cost * np.where(critical, 10, 1)[:, None]
    value, path = plots.dtw_alignment(weighted)
    (image,) = ax.images
    np.testing.assert_allclose(image.get_array(), weighted)
    assert ax.get_title() == f"DTW = {value:.2f} m"
    (warping,) = ax.lines
    np.testing.assert_array_equal(warping.get_xydata(), [(j, i) for i, j in path])
    boxed = [p for p in ax.patches if p.get_edgecolor() == matplotlib.colors.to_rgba("crimson")]
    assert len(boxed) == critical.sum()
    assert colorbar.get_ylabel() == "cell cost (m) x lambda"
    saved(fig, tmp_path, "dtw")

    words = ["walk", "past", "the", "sofa", "and", "stop", "at", "the", "door"]
    weights = rng.random((4, len(words) + 3))
    actions = ["turn left", "forward", "forward", "STOP"]
    fig = plots.plot_attention(weights, words, actions)
    ax, _ = fig.axes
    (image,) = ax.images
    np.testing.assert_allclose(image.get_array(), weights[:, : len(words)].T)  # words x steps
    boxes = [(p.get_x() + 0.5, p.get_y() + 0.5) for p in ax.patches]
    expected = [(step, token) for step, token in enumerate(weights[:, : len(words)].argmax(1))]
    assert boxes == expected  # the most attended word of each step
    assert [t.get_text() for t in ax.get_yticklabels()] == words
    assert [t.get_text() for t in ax.get_xticklabels()][-1] == "4\nSTOP"
    saved(fig, tmp_path, "attention")

    series = {"a": rng.random(50), "b": rng.random(30) + 1}
    fig = plots.plot_histograms(series, xlabel="x", bins=10)
    (ax,) = fig.axes
    assert len(ax.patches) == 2 and ax.get_xlabel() == "x"  # one outline per series
    assert legend_labels(ax) == [f"{n} (mean {v.mean():.1f})" for n, v in series.items()]
    saved(fig, tmp_path, "histograms")

    table = {"nDTW": {"p": 0.5, "q": 0.7}, "SDTW": {"p": 0.2, "q": 0.6}}
    fig = plots.plot_bars(table)
    (ax,) = fig.axes
    p_bars, q_bars = ax.containers
    assert [b.get_height() for b in p_bars] == [0.5, 0.2]
    assert [b.get_height() for b in q_bars] == [0.7, 0.6]
    assert [t.get_text() for t in ax.get_xticklabels()] == ["nDTW", "SDTW"]
    assert legend_labels(ax) == ["p", "q"]
    saved(fig, tmp_path, "bars")

    values = {"#1": [0.2, 0.4], "#2": [0.5, 0.5, 0.8]}
    fig = plots.plot_spread(values, ylabel="SR", title="spread")
    (ax,) = fig.axes
    bars = next(c for c in ax.containers if hasattr(c, "patches"))
    np.testing.assert_allclose([b.get_height() for b in bars], [0.3, 0.6])
    dots = [line.get_ydata() for line in ax.lines if line.get_marker() == "."]
    assert [list(d) for d in dots] == list(values.values())  # every seed a dot
    assert ax.get_title() == "spread"
    saved(fig, tmp_path, "spread")


def test_bad_input_is_a_one_line_error():
    with pytest.raises(ValueError, match="action labels"):
        plots.plot_attention(np.ones((3, 4)), list("abcd"), ["STOP"])
    with pytest.raises(ValueError, match="non-empty"):
        plots.dtw_alignment(np.zeros((0, 3)))


@settings(max_examples=40, deadline=None)
@given(
    nodes=st.integers(2, 9),
    lengths=st.tuples(st.integers(1, 7), st.integers(1, 7)),
    seed=st.integers(0, 2**31 - 1),
    weighted=st.booleans(),
)
def test_host_dtw_equals_lrxr_metrics_dtw_and_its_path_is_a_warping_path(
    nodes, lengths, seed, weighted
):
    rng = np.random.default_rng(seed)
    points = rng.random((nodes, 2)) * 10
    distances = np.linalg.norm(points[:, None] - points[None], axis=-1).astype(np.float32)
    prediction = rng.integers(0, nodes, lengths[0])
    reference = rng.integers(0, nodes, lengths[1])
    weights = rng.choice([1.0, 10.0], lengths[1]).astype(np.float32) if weighted else None
    value, path = plots.dtw_alignment(
        plots.alignment_costs(distances, prediction, reference, weights)
    )
    args = (
        jnp.asarray(distances),
        jnp.asarray(prediction)[None],
        jnp.asarray([lengths[0]]),
        jnp.asarray(reference)[None],
        jnp.asarray([lengths[1]]),
    )
    if weighted:
        expected = metrics.batched_dtw(*args, jnp.asarray(weights)[None])[0]
    else:
        expected = metrics.dtw(*args)[0]
    assert value == pytest.approx(float(expected), rel=1e-6, abs=1e-6)
    # A warping path: from the first cell to the last, one step right / down / diagonal.
    assert path[0] == (0, 0) and path[-1] == (lengths[1] - 1, lengths[0] - 1)
    steps = np.diff(np.array(path), axis=0)
    assert set(map(tuple, steps)) <= {(0, 1), (1, 0), (1, 1)}
    cost = plots.alignment_costs(distances, prediction, reference, weights)
    assert sum(cost[i, j] for i, j in path) == pytest.approx(value, rel=1e-5, abs=1e-5)
