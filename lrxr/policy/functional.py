"""The functional boundary of the follower: `init_policy` splits it once, `make_policy` gives
the pure `Policy` functions that re-merge it inside the caller's `jit` / `vmap` / `lax.scan`."""

from __future__ import annotations

import functools
import math
from typing import Any

import jax
import jax.numpy as jnp
from flax import nnx

from lrxr.policy.config import PolicyConfig
from lrxr.policy.modules import Follower, PolicyState
from lrxr.rollout import Policy

__all__ = ["count_parameters", "init_policy", "make_policy"]


def init_policy(
    key: jax.Array, config: PolicyConfig, *, embeddings: Any | None = None
) -> tuple[nnx.GraphDef, nnx.State]:
    """Builds a `Follower` and splits it once into `(graphdef, params)`.

    Args:
        key: PRNG key for the parameter initialisation.
        config: model sizes.
        embeddings: optional `[vocab_size, word_dim]` matrix (e.g. GloVe rows aligned with the
            vocabulary) copied into the word embeddings.

    Returns:
        The static graph definition (for `make_policy`) and the `nnx.Param` state, a
        pytree to optimise, checkpoint and pass to `start` / `act` / `update`.
    """
    if embeddings is not None:
        matrix = jnp.asarray(embeddings, dtype=jnp.float32)
        expected = (config.vocab_size, config.word_dim)
        if matrix.shape != expected:
            raise ValueError(
                f"embeddings must have shape {expected} (vocab_size, word_dim), got {matrix.shape}"
            )
        if not bool(jnp.all(jnp.isfinite(matrix))):
            raise ValueError("embeddings contain NaN or inf")

    model = Follower(config, rngs=nnx.Rngs(params=key))
    if embeddings is not None:
        model.encoder.embedding.embedding[...] = matrix
    return nnx.split(model, nnx.Param)


def count_parameters(params: Any) -> int:
    """Number of scalar parameters in a params pytree (works on `jax.ShapeDtypeStruct` too)."""
    return sum(math.prod(leaf.shape) for leaf in jax.tree.leaves(params))


@functools.lru_cache(maxsize=64)
def make_policy(graphdef: nnx.GraphDef, *, train: bool) -> Policy:
    """The `Policy` functions of a split `Follower` (see the module docstring).

    Args:
        graphdef: from `init_policy` (static; no arrays are closed over).
        train: dropout on (keys required) or off (deterministic; keys ignored).
    """
    deterministic = not train

    def start(params, tokens, length, key=None) -> PolicyState:
        if train and key is None:
            raise ValueError(
                "a train-mode policy needs start(params, tokens, length, key) for "
                "encoder dropout; use make_policy(..., train=False) to evaluate"
            )
        model = nnx.merge(graphdef, params)
        return model.start(
            jnp.asarray(tokens), jnp.asarray(length), deterministic=deterministic, key=key
        )

    def act(params, policy_state, observation, key=None):
        if train and key is None:
            raise ValueError("a train-mode policy needs a PRNG key in act for dropout")
        model = nnx.merge(graphdef, params)
        out = model.step(policy_state, observation, deterministic=deterministic, key=key)
        state = policy_state.replace(hidden=out.hidden, cell=out.cell)
        if out.progress is not None:
            state = state.replace(progress=out.progress)
        return state, out.logits

    def update(params, policy_state, observation, action):
        model = nnx.merge(graphdef, params)
        return model.commit(policy_state, observation, jnp.asarray(action))

    return Policy(start=start, act=act, update=update)
