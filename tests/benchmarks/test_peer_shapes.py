"""The PyTorch peer's honesty checks that need no torch (CI installs none): its model, counted
from the shapes `PeerModel` registers (`_peer_shapes`, tied to the torch model by
`test_torch_envdrop.py` where torch is installed), is the size of lrxr's `envdrop` row, and its
random inputs are a valid update's."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
from flax import nnx

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "benchmarks"))

from _peer import peer_config  # noqa: E402
from _peer_shapes import PeerConfig, parameter_count, parameter_shapes, random_arrays  # noqa: E402
from _sizes import SIZES  # noqa: E402

from lrxr.policy import Follower, PolicyConfig, count_parameters  # noqa: E402

R2R_VOCAB = 992  # the R2R train vocabulary the benchmark builds (the embeddings scale with it)


def test_peer_parameters_match_the_envdrop_row():
    size = SIZES["envdrop"]
    assert size.peer
    config = PolicyConfig(vocab_size=R2R_VOCAB, **size.policy)
    shapes = nnx.split(nnx.eval_shape(lambda: Follower(config, rngs=nnx.Rngs(0))), nnx.Param)[1]
    ours = count_parameters(shapes)
    theirs = parameter_count(peer_config(size, R2R_VOCAB))
    assert abs(theirs - ours) <= 0.1 * ours, (theirs, ours)


def test_peer_parameter_count_by_hand():
    # H = 16, F + A = 24 + 8 = 32, E = 4, V = 20, word 8; each direction of the encoder H/2 = 8.
    config = PeerConfig(
        vocab_size=20, word_dim=8, hidden=16, visual_size=24, angle_size=8, action_embedding=4
    )
    lstm_direction = 4 * 8 * (8 + 8) + 2 * 4 * 8  # gates x (input + hidden) + two biases
    expected = {
        "stop_feature": 32,
        "embedding": 20 * 8,
        "encoder": 2 * lstm_direction,
        "bridge": 16 * 16 + 16,
        "text_query": 16 * 16 + 16,
        "visual_query": 32 * 16 + 32,
        "action_embedding": 4 * 8 + 4,
        "cell": 4 * 16 * ((16 + 32 + 4) + 16) + 2 * 4 * 16,
        "action_query": 32 * 32 + 32,
    }
    by_layer = {}
    for name, shape in parameter_shapes(config).items():
        layer = name.split(".")[0]
        by_layer[layer] = by_layer.get(layer, 0) + int(np.prod(shape))
    assert by_layer == expected
    assert parameter_count(config) == sum(expected.values())


def test_peer_inputs_are_a_valid_update():
    config = PeerConfig(vocab_size=20, word_dim=8, hidden=16, visual_size=24, angle_size=8)
    lengths = np.array([1, 4, 9, 30])  # 30: clipped to the 10 tokens
    arrays = random_arrays(config, lengths, steps=4, views=5, candidates=4, tokens=10, seed=1)
    np.testing.assert_array_equal(arrays["lengths"], [1, 4, 9, 10])
    assert arrays["tokens"].shape == (4, 10)
    past = np.arange(10)[None, :] >= arrays["lengths"][:, None]
    assert (arrays["tokens"][past] == 0).all() and (arrays["tokens"][~past] >= 1).all()
    assert arrays["panorama"].shape == (4, 4, 5, 32)
    mask, teacher = arrays["candidate_mask"], arrays["teacher"]
    assert mask.shape == (4, 4, 4) and mask[..., -1].all()  # STOP always allowed
    assert mask[..., 0].all()  # at least one move
    assert np.take_along_axis(mask, teacher[..., None], -1).all()  # the teacher's is allowed
    table = arrays["candidates"]
    assert (table[~mask] == 0).all() and (table[..., -1, :] == 0).all()  # padding, STOP slot
    assert {int(t) for t in teacher.ravel()} - {3} and (teacher == 3).any()  # moves and STOPs
