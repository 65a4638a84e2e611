"""Several seeds branched from one runner: one IL checkpoint, `S` RL runs with their own keys.

A comparison of RL rewards over seeds should start every run from the same IL phase, so that
the spread over seeds is the RL phase's own and the rewards differ in nothing else. A runner
(`RunnerState`) carries its PRNG key beside the parameters and optimizer state, and that key is
the run's whole random state (data order, dropout, sampled actions: `updates.update`), so a
branch is the runner repeated on a leading seed axis with a new key per seed:

    il = checkpointer.restore(2000, template).state               # one seed, key []
    runners = branch_seeds(il, branch_keys(il.key, seeds=2))      # key [2], the rest repeated
    runners, info = run_seeds_chunk(runners, remaining, phase="rl", ...)

Seed `s` of the branch then trains as a single run started from `il.replace(key=keys[s])`
would (to float tolerance: `run_seeds_chunk`'s batched matmuls round a little differently).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from lrxr.training.updates import RunnerState

__all__ = ["branch_keys", "branch_seeds", "rekey"]


def branch_keys(key: jax.Array, seeds: int) -> jax.Array:
    """The `[seeds]` keys of a branch from a runner whose key is `key` ([] typed PRNG key):
    seed `s` gets `jax.random.fold_in(key, s)`.

    Deterministic in the checkpoint (its key), so a resumed or repeated comparison branches
    the same runs, and the same for every run branched from that checkpoint: seed `s` of every
    reward draws the same training batches, so rewards are compared on the same data order.
    No seed reuses `key` itself, whose continuation is the checkpoint's own run.
    """
    if seeds < 1:
        raise ValueError(f"seeds must be at least 1, got {seeds}")
    return jnp.stack([jax.random.fold_in(key, s) for s in range(seeds)])


def branch_seeds(runner: RunnerState, keys: jax.Array) -> RunnerState:
    """One runner (no seed axis) as `S = len(keys)` runners on a leading seed axis: the same
    parameters, optimizer state and step on every seed, seed `s` with key `keys[s]`.

    Args:
      runner: a single-seed `RunnerState` (`key` of shape []), e.g. an IL-phase checkpoint.
      keys: `[S]` typed PRNG keys (`branch_keys`).

    Returns:
      The `[S]`-seed runner `run_seeds_chunk` trains (the layout of `init_runners`).
    """
    if jnp.shape(runner.key) != ():
        raise ValueError(
            f"runner.key: branch_seeds takes a single-seed runner (key of shape ()), got shape "
            f"{jnp.shape(runner.key)}; use rekey for a runner that already has a seed axis"
        )
    seeds = _seed_count(keys)
    repeat = lambda x: jnp.broadcast_to(x, (seeds, *jnp.shape(x)))  # noqa: E731
    shared = jax.tree.map(repeat, (runner.params, runner.opt_state, runner.step))
    params, opt_state, step = shared
    return RunnerState(params=params, opt_state=opt_state, key=keys, step=step)


def rekey(runners: RunnerState, keys: jax.Array) -> RunnerState:
    """An `[S]`-seed runner with new keys `keys` ([S]) and everything else kept: to branch
    fresh runs from a multi-seed checkpoint (e.g. `branch_keys` of each seed's key)."""
    seeds = _seed_count(keys)
    if jnp.shape(runners.key) != (seeds,):
        raise ValueError(
            f"runner.key: rekey needs a runner of {seeds} seeds (key of shape ({seeds},)) for "
            f"{seeds} keys, got shape {jnp.shape(runners.key)}"
        )
    return runners.replace(key=keys)


def _seed_count(keys: jax.Array) -> int:
    if not jnp.issubdtype(keys.dtype, jax.dtypes.prng_key) or keys.ndim != 1:
        raise ValueError(
            f"keys: expected [S] typed PRNG keys (jax.random.key), got {keys.dtype} of shape "
            f"{keys.shape}"
        )
    return keys.shape[0]
