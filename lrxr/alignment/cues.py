"""What a sub-instruction says and what a path does, in the terms the aligner compares.

Text cues are word classes (`CUES`): a sub-instruction's cue vector says which classes it
names ("left", "stairs", "stop", a motion verb...). The word lists accept FG-R2R's lemmatised
tokens ("stair") and R2R's raw words ("stairs") alike.

Path geometry is per viewpoint of the path: the turn taken there (the heading of the edge that
leaves it minus the heading the agent arrived with; at the start, minus the episode's initial
heading; R2R convention, positive is to the right), and per edge the length and height change.
"""

from __future__ import annotations

import re
from typing import NamedTuple

import numpy as np

__all__ = [
    "CUES",
    "STAIR_RISE",
    "TURN_THRESHOLDS",
    "PathGeometry",
    "cue_vector",
    "path_geometry",
    "sentence_words",
    "word_set",
]

_WORD = re.compile(r"[a-z0-9]+(?:'[a-z]+)?")


def word_set(text: str) -> frozenset[str]:
    """The whitespace-separated words of `text` (keeps long word lists short to read)."""
    return frozenset(text.split())


CUES: dict[str, frozenset[str]] = {
    "left": word_set("left leftmost lefthand"),
    "right": word_set("right rightmost righthand"),
    "around": word_set("around 180 u backwards behind"),
    "straight": word_set("straight forward ahead forwards"),
    "turn": word_set("turn turning turned veer bear make take hang"),
    "stairs": word_set("stair stairs staircase stairway step steps flight landing"),
    "up": word_set("up upstairs ascend climb top"),
    "down": word_set("down downstairs descend bottom"),
    "stop": word_set("stop wait stand halt remain stay done finish destination"),
    "far": word_set("until end way hall hallway corridor across"),
    "motion": word_set(
        "walk go head continue proceed move exit enter pass follow cross leave keep travel "
        "through into past out walking going heading continuing across along toward towards "
        "until till get reach approach come step"
    ),
}
"""Word classes of the cue vector, in its order."""

TURN_THRESHOLDS = (np.deg2rad(40.0), np.deg2rad(140.0))
"""A turn of more than the first (radians) is to the left or right; of more than the second,
around."""

STAIR_RISE = 0.4
"""An edge that rises or falls by more than this (metres) is on stairs."""


def sentence_words(text: str) -> list[str]:
    """Lower-case words of `text` (letters and digits, an apostrophe inside one): the word
    positions that sub-instruction boundaries are counted in."""
    return _WORD.findall(text.lower().replace("\u2019", "'"))


def cue_vector(text: str) -> np.ndarray:
    """`[len(CUES)]` float32: 1 where `text` names a word of that class."""
    found = set(sentence_words(text))
    return np.array([bool(found & words) for words in CUES.values()], np.float32)


class PathGeometry(NamedTuple):
    """A path's turns and edges (n viewpoints)."""

    turn: np.ndarray  # [n] float32, radians in (-pi, pi]; 0 at the last viewpoint
    length: np.ndarray  # [n - 1] float32, metres
    rise: np.ndarray  # [n - 1] float32, metres (z of the edge's end minus its start)


def path_geometry(positions, heading: float) -> PathGeometry:
    """The turns and edges of a path.

    Args:
      positions: `[n, 3]` positions of the path's viewpoints (metres, z up), n >= 2.
      heading: the initial heading (radians, R2R convention).
    """
    positions = np.asarray(positions, np.float64)
    delta = np.diff(positions, axis=0)
    edge_heading = np.arctan2(delta[:, 0], delta[:, 1])
    arrived = np.concatenate([[heading], edge_heading[:-1]])
    turn = np.angle(np.exp(1j * (edge_heading - arrived)))
    return PathGeometry(
        turn=np.concatenate([turn, [0.0]]).astype(np.float32),
        length=np.linalg.norm(delta, axis=1).astype(np.float32),
        rise=delta[:, 2].astype(np.float32),
    )
