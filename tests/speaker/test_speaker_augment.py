"""Augmented paths: training scans only, 4-6 edge shortest paths, no duplicates and none of the
excluded paths, deterministic, labelled by the speaker and read back by the R2R loader."""

from __future__ import annotations

import hashlib
import math

import jax
import numpy as np
import pytest
from speaker_fixture import ANGLE_REPEAT, SCANS

from lrxr.data import load_r2r, tokenize
from lrxr.speaker import SpeakerConfig, init_speaker
from lrxr.speaker.augment import hop_counts, label_paths, sample_paths, write_r2r


def test_hop_counts_match_the_walked_paths(small_r2r):
    graph = small_r2r.graphs.graph(SCANS[0])
    reachable = np.isfinite(graph.distances) & graph.node_mask[:, None] & graph.node_mask[None]
    hops = hop_counts(graph.next_hop, reachable)
    assert (np.diag(hops)[graph.node_mask] == 0).all()
    rng = np.random.default_rng(0)
    for i, j in rng.integers(0, int(graph.node_mask.sum()), (50, 2)):
        walked, here = 0, i
        while here != j:
            here, walked = graph.next_hop[here, j], walked + 1
        assert hops[i, j] == walked


@pytest.fixture(scope="module")
def sampled(small_r2r):
    return sample_paths(
        small_r2r.graphs,
        SCANS[:2],
        count=300,
        exclude=small_r2r.episodes,
        forbidden_scans=[SCANS[2]],
        seed=3,
    )


def test_paths_are_shortest_4_to_6_edges_deduplicated_and_deterministic(small_r2r, sampled):
    assert len(sampled) == 300
    assert {r["scan"] for r in sampled} <= set(SCANS[:2])
    ends = {(r["scan"], r["path"][0], r["path"][-1]) for r in sampled}
    assert len(ends) == len(sampled)
    excluded = {(e.scan, e.path[0], e.path[-1]) for e in small_r2r.episodes}
    assert not ends & excluded
    assert not {(r["scan"], tuple(r["path"])) for r in sampled} & {
        (e.scan, e.path) for e in small_r2r.episodes
    }
    for record in sampled[:60]:
        graph = small_r2r.graphs.graph(record["scan"])
        nodes = [graph.index_of(v) for v in record["path"]]
        assert 4 <= len(nodes) - 1 <= 6
        length = sum(graph.distances[a, b] for a, b in zip(nodes, nodes[1:], strict=False))
        assert all(graph.is_edge(a, b) for a, b in zip(nodes, nodes[1:], strict=False))
        assert math.isclose(length, graph.distances[nodes[0], nodes[-1]], rel_tol=1e-4)
        assert record["distance"] == round(float(graph.distances[nodes[0], nodes[-1]]), 2)
        assert 0 <= record["heading"] < 2 * math.pi
    again = sample_paths(small_r2r.graphs, SCANS[:2], count=300, exclude=small_r2r.episodes, seed=3)
    assert again == sampled
    assert sample_paths(small_r2r.graphs, SCANS[:2], count=300, seed=4) != sampled


def test_forbidden_scans_and_too_many_paths_are_errors(small_r2r):
    with pytest.raises(ValueError, match="forbidden"):
        sample_paths(small_r2r.graphs, SCANS, count=5, forbidden_scans=[SCANS[2]])
    with pytest.raises(ValueError, match="only .* shortest paths"):
        sample_paths(small_r2r.graphs, SCANS[:1], count=10**6)


def test_labelled_file_loads_through_the_r2r_loader(small_r2r, sampled, tmp_path):
    config = SpeakerConfig(
        vocab_size=len(small_r2r.vocab),
        feature_size=int(small_r2r.data.features.shape[-1]),
        word_dim=8,
        hidden=16,
    )
    graphdef, params = init_speaker(jax.random.key(0), config)
    records = sampled[:40]
    options = dict(angle_repeat=ANGLE_REPEAT, max_len=12, max_path=7, batch_size=32)
    args = (records, small_r2r.graphs, small_r2r.features, graphdef, params, small_r2r.vocab)
    labelled = label_paths(jax.random.key(1), *args, instructions_per_path=2, **options)
    assert labelled == label_paths(jax.random.key(1), *args, instructions_per_path=2, **options)
    assert all(len(r["instructions"]) == 2 and all(r["instructions"]) for r in labelled)
    assert all(r["instructions"] == [] for r in records)  # the input is not changed
    file = tmp_path / "R2R_augmented.json"
    digest = write_r2r(file, labelled)
    assert digest == hashlib.sha256(file.read_bytes()).hexdigest()
    episodes = load_r2r(file, small_r2r.graphs)  # checks every edge on the graphs
    assert len(episodes) == 80 and {e.split for e in episodes} == {"augmented"}
    assert episodes[0].instruction_id == f"{labelled[0]['path_id']}_0"
    assert episodes[1].path == tuple(labelled[0]["path"])
    words = set(small_r2r.vocab.words)
    assert all(set(tokenize(e.instruction)) <= words for e in episodes)
