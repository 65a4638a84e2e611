"""The navigation metrics: nDTW, SDTW, CLS, SR, OSR, NE, PL, SPL, and their batched forms.

Every metric compares a predicted trajectory with a reference trajectory, both given as node
indices into one geodesic distance matrix. Each has an unbatched single-episode core
(`*_single`, for environment code to `vmap`) and a batched public form built from it by
`lrxr.metrics.factory.batched`, with the signature

    f(distances, prediction, prediction_length, reference, reference_length, *, threshold=3.0)

(`dtw`, `navigation_error` and `path_length` take no threshold). Shapes are those of
`lrxr.metrics`; results are `[B]` float32 and never NaN for valid input.

References:
    Ilharco, Jain, Ku, Ie, Baldridge. "General Evaluation for Instruction Conditioned
    Navigation using Dynamic Time Warping", 2019 (DTW, nDTW, SDTW).
    Jain, Magalhaes, Ku, Vaswani, Ie, Baldridge. "Stay on the Path: Instruction Fidelity in
    Vision-and-Language Navigation", ACL 2019 (CLS).
    Anderson et al. "On Evaluation of Embodied Navigation Agents", 2018 (SPL).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from lrxr.metrics.engine import dtw_single
from lrxr.metrics.factory import batched

__all__ = [
    "DEFAULT_THRESHOLD",
    "cls",
    "cls_single",
    "dtw",
    "navigation_error",
    "navigation_error_single",
    "ndtw",
    "ndtw_single",
    "oracle_success",
    "oracle_success_single",
    "path_length",
    "path_length_single",
    "sdtw",
    "sdtw_single",
    "spl",
    "spl_single",
    "success",
    "success_single",
    "within",
]

DEFAULT_THRESHOLD = 3.0
"""Success radius `d_th` in metres (R2R)."""

_D_TH = DEFAULT_THRESHOLD
"""`DEFAULT_THRESHOLD` under the paper's name `d_th` (short, so that a metric's signature fits
one line)."""


def within(distance: jax.Array, threshold: float | jax.Array = DEFAULT_THRESHOLD) -> jax.Array:
    """The one success comparison used by SR, SDTW, SPL, rewards and re-initialization.

    Success is `distance < threshold`, strictly, as in the R2R evaluation code
    (`eval.py`: `nav_error < error_margin`). Note that the published DTW code of
    Ilharco et al. writes `<=`; lrxr uses `<` everywhere so that all metrics agree.

    Args:
        distance: any shape, metres (`inf` for unreachable: never a success).
        threshold: `d_th` in metres.

    Returns:
        bool array of the shape of `distance`.
    """
    return distance < threshold


def _positions_mask(length: jax.Array, size: int) -> jax.Array:
    """`[size]` bool, True at positions `< length`."""
    return jnp.arange(size) < length


def _sanitize(path: jax.Array, length: jax.Array) -> jax.Array:
    """Replaces padded entries by node 0 so that gathers stay in bounds whatever PAD holds."""
    return jnp.where(_positions_mask(length, path.shape[0]), path, 0)


def _last(path: jax.Array, length: jax.Array) -> jax.Array:
    """Last valid node of a padded `[L]` path."""
    return path[jnp.clip(length - 1, 0, path.shape[0] - 1)]


def _ordered_sum(values: jax.Array) -> jax.Array:
    """The sum of a vector added first to last, one element at a time.

    `jnp.sum`'s reduction order is XLA's choice and follows the shape of the batch an episode
    is scored in, so an episode's PL (and SPL, CLS) would change in the last bits with the
    batch size; a loop's adds keep their order under `vmap`, so an episode scores the same in
    any batch."""
    return jax.lax.fori_loop(
        0, values.shape[0], lambda i, total: total + values[i], jnp.zeros((), values.dtype)
    )


def _pair(distances: jax.Array, a: jax.Array, b: jax.Array) -> jax.Array:
    return distances[a, b]


def ndtw_single(
    distances, prediction, prediction_length, reference, reference_length, *, threshold=_D_TH
):
    """nDTW `= exp(-DTW / (|R| * d_th))` (Ilharco et al. 2019, Eq. 2), in `[0, 1]`.

    One episode (shapes of `dtw_single`); a scalar.
    """
    value = dtw_single(distances, prediction, prediction_length, reference, reference_length)
    return jnp.exp(-value / (reference_length.astype(value.dtype) * threshold))


def navigation_error_single(distances, prediction, prediction_length, reference, reference_length):
    """NE `= d(q_last, r_last)` in metres (`inf` when unreachable).

    One episode (shapes of `dtw_single`); a scalar.
    """
    return _pair(
        distances, _last(prediction, prediction_length), _last(reference, reference_length)
    )


def success_single(
    distances, prediction, prediction_length, reference, reference_length, *, threshold=_D_TH
):
    """SR: `1.0` if `d(q_last, r_last) < d_th` (see `within`), else `0.0`.

    One episode (shapes of `dtw_single`); a scalar.
    """
    error = navigation_error_single(
        distances, prediction, prediction_length, reference, reference_length
    )
    return within(error, threshold).astype(jnp.float32)


def oracle_success_single(
    distances, prediction, prediction_length, reference, reference_length, *, threshold=_D_TH
):
    """OSR: `1.0` if some predicted node is within `d_th` (strictly) of the goal, else `0.0`.

    One episode (shapes of `dtw_single`); a scalar.
    """
    goal = _last(reference, reference_length)
    q = _sanitize(prediction, prediction_length)
    hit = within(distances[q, goal], threshold)
    hit = hit & _positions_mask(prediction_length, prediction.shape[0])
    return jnp.any(hit).astype(jnp.float32)


def path_length_single(distances, path, length):
    """PL: the sum of `d(p_k, p_{k+1})` over consecutive valid nodes of one path.

    For moves along edges these are the edge lengths. `0` for a length-1 path, `inf` if two
    consecutive nodes are unreachable.

    Args:
        distances: `[N, N]`.
        path: `[L]` int, padded.
        length: scalar int.

    Returns:
        scalar, metres.
    """
    p = _sanitize(path, length)
    steps = distances[p[:-1], p[1:]]
    moved = jnp.arange(1, path.shape[0]) < length
    return _ordered_sum(jnp.where(moved, steps, jnp.zeros((), steps.dtype)))


def sdtw_single(
    distances, prediction, prediction_length, reference, reference_length, *, threshold=_D_TH
):
    """SDTW `= SR * nDTW` (Ilharco et al. 2019, Eq. 3).

    One episode (shapes of `dtw_single`); a scalar.
    """
    args = (distances, prediction, prediction_length, reference, reference_length)
    return success_single(*args, threshold=threshold) * ndtw_single(*args, threshold=threshold)


def spl_single(
    distances, prediction, prediction_length, reference, reference_length, *, threshold=_D_TH
):
    """SPL `= SR * l / max(l, PL)` with `l = d(q_first, r_last)` (Anderson et al. 2018).

    When `l = PL = 0` (start at the goal and no move) the ratio is `1`; when `l` is
    `inf` the ratio is `0`. Scalar.
    """
    args = (distances, prediction, prediction_length, reference, reference_length)
    shortest = _pair(distances, prediction[0], _last(reference, reference_length))
    taken = path_length_single(distances, prediction, prediction_length)
    longest = jnp.maximum(shortest, taken)
    positive = longest > 0
    ratio = jnp.where(positive, shortest / jnp.where(positive, longest, 1.0), 1.0)
    ratio = jnp.where(jnp.isfinite(shortest), ratio, 0.0)
    return success_single(*args, threshold=threshold) * ratio


def cls_single(
    distances, prediction, prediction_length, reference, reference_length, *, threshold=_D_TH
):
    """Coverage weighted by Length Score (Jain et al. 2019, Eq. 1-4).

    `PC = mean_r exp(-min_q d(r, q) / d_th)`, `EPL = PC * PL(R)`,
    `LS = EPL / (EPL + |EPL - PL(Q)|)`, `CLS = PC * LS`. Prediction first, reference
    second (a widely copied doctest swaps them). Edge cases, so the result is never NaN:
    `LS = 1` when `EPL = PL(Q) = 0`; `LS = 0` when `EPL` is infinite. Scalar.
    """
    lq, lr = prediction.shape[0], reference.shape[0]
    q = _sanitize(prediction, prediction_length)
    r = _sanitize(reference, reference_length)
    to_prediction = distances[r[:, None], q[None, :]]  # [L_r, L_q]
    to_prediction = jnp.where(
        _positions_mask(prediction_length, lq)[None, :], to_prediction, jnp.inf
    )
    closeness = jnp.exp(-jnp.min(to_prediction, axis=1) / threshold)
    closeness = jnp.where(_positions_mask(reference_length, lr), closeness, 0.0)
    coverage = _ordered_sum(closeness) / reference_length.astype(closeness.dtype)
    reference_path = path_length_single(distances, reference, reference_length)
    predicted_path = path_length_single(distances, prediction, prediction_length)
    expected = jnp.where(coverage > 0, coverage * reference_path, 0.0)
    finite = jnp.isfinite(expected)
    expected = jnp.where(finite, expected, 0.0)
    denominator = expected + jnp.abs(expected - predicted_path)
    positive = denominator > 0
    score = jnp.where(positive, expected / jnp.where(positive, denominator, 1.0), 1.0)
    score = jnp.where(finite, score, 0.0)
    return coverage * score


def _path_length_episode(
    distances, prediction, prediction_length, reference=None, reference_length=None
):
    """The core of `path_length`: `path_length_single` of the prediction."""
    del reference, reference_length
    return path_length_single(distances, prediction, prediction_length)


dtw = batched(dtw_single, module=__name__)
ndtw = batched(ndtw_single)
sdtw = batched(sdtw_single)
cls = batched(cls_single)
success = batched(success_single)
oracle_success = batched(oracle_success_single)
navigation_error = batched(navigation_error_single)
spl = batched(spl_single)
path_length = batched(
    _path_length_episode,
    name="path_length",
    summary="Batched `path_length_single` of the prediction: PL in metres.",
    arg_docs={
        "reference": "not used and may be omitted (accepted so that every metric shares one "
        "signature).",
        "reference_length": "not used, like `reference`.",
    },
)
