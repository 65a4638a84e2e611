"""How good a speaker is: corpus BLEU-4 against every human instruction of a path (sacrebleu,
Post, WMT 2018) and the perplexity of those instructions (`lrxr.speaker.training.evaluate_nll`).

Hypotheses and references are compared in the follower's token space: both are
`lrxr.data.tokenize`d (lowercase, punctuation split off) and joined with single spaces, and
sacrebleu is told not to tokenize again (`tokenize="none"`), so BLEU scores exactly the words
the speaker can write. One hypothesis per path (greedy decoding), scored against all of its
references (3 in R2R; a path with fewer has `None` in the missing reference streams, which
sacrebleu skips).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import jax
import numpy as np
import sacrebleu

from lrxr.data import Episode, Vocab, tokenize
from lrxr.speaker.functional import DecodeMode, decode

__all__ = ["corpus_bleu", "group_by_path", "reference_text", "speak"]


def reference_text(instruction: str) -> str:
    """A human instruction as BLEU compares it: its tokens joined by single spaces."""
    return " ".join(tokenize(instruction))


def corpus_bleu(hypotheses: Sequence[str], references: Sequence[Sequence[str]]) -> float:
    """Corpus BLEU-4 (0-100) of `hypotheses[i]` against its references `references[i]`.

    Each hypothesis may have its own number of references (at least one); they are transposed
    into sacrebleu's reference streams, padded with `None`.
    """
    if len(hypotheses) != len(references):
        raise ValueError(f"{len(hypotheses)} hypotheses but {len(references)} reference lists")
    if any(len(r) == 0 for r in references):
        raise ValueError("every hypothesis needs at least one reference")
    streams = max(len(r) for r in references)
    columns = [[r[k] if k < len(r) else None for r in references] for k in range(streams)]
    return float(sacrebleu.corpus_bleu(list(hypotheses), columns, tokenize="none").score)


def group_by_path(episodes: Sequence[Episode]) -> tuple[list[Episode], list[list[str]]]:
    """One episode per path (its first instruction's, in file order) and the reference texts
    of all of its instructions."""
    first: dict[tuple[str, int], Episode] = {}
    references: dict[tuple[str, int], list[str]] = {}
    for episode in episodes:
        key = (episode.scan, episode.path_id)
        first.setdefault(key, episode)
        references.setdefault(key, []).append(reference_text(episode.instruction))
    return list(first.values()), [references[k] for k in first]


def speak(
    key,
    graphdef,
    params,
    features,
    feature_mask,
    vocab: Vocab,
    *,
    mode: DecodeMode,
    max_len: int,
    batch_size: int = 256,
    log: Callable[[str], None] | None = None,
) -> list[str]:
    """Instructions for paths given as action features `[P, S, F + A]` and masks `[P, S]`,
    decoded `batch_size` paths per call of one compiled program. Call `i` samples with
    `fold_in(key, i)` (`decode` then folds in the row), so a sampled text depends on the key,
    the batch size and the path's position, never on the other paths. `log` hears of the
    progress every 100 calls."""
    count = features.shape[0]
    texts: list[str] = []
    for start in range(0, count, batch_size):
        index = np.minimum(np.arange(start, start + batch_size), count - 1)
        keys = jax.random.fold_in(key, start // batch_size)
        found = decode(
            graphdef, params, features[index], feature_mask[index], keys, mode=mode, max_len=max_len
        )
        tokens = np.asarray(found.tokens)
        lengths = np.asarray(found.length)
        kept = min(batch_size, count - start)
        texts.extend(vocab.decode(tokens[i], int(lengths[i])) for i in range(kept))
        if log is not None and (start // batch_size + 1) % 100 == 0:
            log(f"decoded {len(texts):,} of {count:,} paths")
    return texts
