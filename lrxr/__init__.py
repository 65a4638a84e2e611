"""lrxr: Vision-and-Language Navigation with fine-grained landmark supervision, in JAX/Flax.

The submodules, each one concept (see docs/architecture.md):

- `lrxr.graphs`: Matterport3D connectivity graphs as padded tensors, shortest paths, next hops.
- `lrxr.data`: the `Episode` record, loaders (R2R, RxR, Landmark-RxR, FG-R2R), validation,
  sub / synthesized / complete pairs, vocabulary, batching, dataset statistics.
- `lrxr.alignment`: fine-grained pairs for any instruction dataset: `split_instruction` into
  sub-instructions, `align_sub_paths` (a monotone DP cut of the path), agreement with FG-R2R.
- `lrxr.features`: panoramic feature tables (TSV, HDF5, geometric), angle features.
- `lrxr.env`: the pure functional environment (reset / step / observe / teacher).
- `lrxr.metrics`, `lrxr.rewards`: jitted DTW family, SR, SPL, CLS; goal, fidelity and focal
  rewards.
- `lrxr.rollout`, `lrxr.reinit`, `lrxr.evaluation`, `lrxr.baselines`: the one batched rollout
  (and the `Policy` interface), the re-initialization transition, standard and
  re-initialization evaluation, reference agents.
- `lrxr.policy`, `lrxr.training`: the NNX follower, IL-then-REINFORCE updates
  (`training.updates`) and the host training loop (`training.loop`).
- `lrxr.evaluate`: scoring anyone's predictions (`python -m lrxr.evaluate`, `lrxr-eval`) and
  writing R2R test-server submissions.
- `lrxr.checkpoint`, `lrxr.metrics_log`, `lrxr.faults`, `lrxr.tables`, `lrxr.config`,
  `lrxr.plots`: infrastructure (`faults`: failed writes as one line, SIGTERM / SIGINT stops).
- `lrxr.synthetic`: the generated Landmark world used by the quickstart and the tests.
- `lrxr.paper`, `lrxr.stats`: the published numbers and the table runner; paired bootstrap
  comparisons of models scored on the same episodes (the paper's claims, `experiments.claims`).

Submodules are imported on first use (`lrxr.metrics` works after `import lrxr`).
"""

import importlib

__version__ = "0.1.0"

__all__ = [
    "alignment",
    "baselines",
    "checkpoint",
    "config",
    "data",
    "env",
    "evaluate",
    "evaluation",
    "faults",
    "features",
    "graphs",
    "metrics",
    "metrics_log",
    "plots",
    "policy",
    "reinit",
    "rewards",
    "rollout",
    "stats",
    "synthetic",
    "tables",
    "training",
]


def __getattr__(name: str):
    if name in __all__:
        return importlib.import_module(f"lrxr.{name}")
    raise AttributeError(f"module 'lrxr' has no attribute {name!r}")
