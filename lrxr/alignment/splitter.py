"""Sub-instructions from an instruction: a rule-based splitter in the style of FG-R2R's.

FG-R2R (Hong et al., EMNLP 2020) cuts an R2R instruction into sub-instructions of one action
or landmark phrase each: at the ends of sentences, and before "and", "then" or a comma that
start a new action ("walk down the hall || and wait inside the bedroom"). `split_instruction`
cuts at the same places, by rules over the words: a sentence end (`.`, `!`, `?`, `;`) always
ends a sub-instruction; a comma, "and" or "then" does when the words after it start with an
action verb (`ACTION_VERBS`, possibly after "then", "and", "you", "once"...), except that a bare
turn ("turn left", "turn around") stays with the action it introduces ("turn left and walk to the
end of the bar" is one sub-instruction in FG-R2R). The rules were written by reading FG-R2R
val_seen's sub-instructions (never val_unseen's).
"""

from __future__ import annotations

import re

from lrxr.alignment.cues import word_set

__all__ = ["ACTION_VERBS", "split_instruction"]


ACTION_VERBS = word_set(
    "walk go turn stop wait take make enter exit head continue proceed climb ascend "
    "descend pass follow cross leave keep move veer bear stand stay travel step hang "
    "walking going turning stopping waiting exiting entering heading continuing "
    "proceeding climbing descending passing following come face circle remain pause halt "
    "navigate"
)
"""Words that start a new action (lower case)."""

_SENTENCE_END = re.compile(r"[.!?;]+")
_PIECE = re.compile(r",|\b(?:and|then)\b", re.IGNORECASE)
_WORD = re.compile(r"[A-Za-z0-9']+")
_LEAD_INS = word_set("then and you once now will should finally again")
_BARE_TURN = re.compile(
    r"^(?:turn|make a|take a|veer|bear)\s+(?:to the\s+|your\s+)?(?:left|right|around)$"
)


def _starts_action(text: str) -> bool:
    """Whether `text` starts with an action verb, after lead-in words ("then you walk")."""
    for word in _WORD.findall(text.lower()):
        if word in ACTION_VERBS:
            return True
        if word not in _LEAD_INS:
            return False
    return False


def _split_sentence(sentence: str) -> list[str]:
    """One sentence cut before each comma / "and" / "then" that starts an action."""
    pieces, start = [], 0
    for match in _PIECE.finditer(sentence):
        before = sentence[start : match.start()].strip(" ,")
        after = sentence[match.start() :].lstrip(",").strip()
        if not set(_WORD.findall(before.lower())) - _LEAD_INS or not _starts_action(after):
            continue
        if _BARE_TURN.match(" ".join(_WORD.findall(before.lower()))):
            continue
        pieces.append(before)
        start = match.start() + (1 if match.group() == "," else 0)
    pieces.append(sentence[start:].strip(" ,"))
    return [p for p in pieces if _WORD.search(p)]


def split_instruction(text: str) -> list[str]:
    """The sub-instructions of an instruction, in order.

    Args:
      text: an instruction (R2R's raw text, any case and punctuation).

    Returns:
      Substrings of `text` (stripped of the punctuation that cut them; "and" / "then" stay at
      the start of the sub-instruction they introduce, as in FG-R2R), each holding at least one
      word, that together hold every word of `text` in order.

    Raises:
      ValueError: `text` is not a string or holds no word.
    """
    if not isinstance(text, str):
        raise ValueError(f"instruction must be a str, got {type(text).__name__}")
    if not _WORD.search(text):
        raise ValueError(f"instruction holds no word: {text!r}")
    subs = []
    for sentence in _SENTENCE_END.split(text):
        if _WORD.search(sentence):
            subs.extend(_split_sentence(sentence.strip()))
    return subs
