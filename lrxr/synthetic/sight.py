"""Line-of-sight geometry on a house plan (host side): which room holds a point, where a ray
meets a wall, which doors it passes through, whether two points see each other.

The synthetic features (`lrxr.synthetic.features`) and the visibility lists of the connectivity
files (`lrxr.synthetic.files`) ask these questions; doors are the only openings in a wall.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from lrxr.synthetic.layout import Layout

__all__ = ["Rays", "line_of_sight", "march", "room_at"]


def room_at(layout: Layout, xy: np.ndarray) -> np.ndarray:
    """Index of the room containing each point `[..., 2]`, -1 outside every room."""
    out = np.full(xy.shape[:-1], -1, np.int64)
    for room in layout.rooms:
        out = np.where((out < 0) & room.contains(xy), room.index, out)
    return out


@dataclasses.dataclass(frozen=True)
class Rays:
    """What rays cast on the plan met. `R` rays; `C` crossings of doors, flattened."""

    reach: np.ndarray  # [R] distance to the first wall (or the ray's length if none)
    start_room: np.ndarray  # [R] room index at the ray's origin
    crossing_ray: np.ndarray  # [C] which ray crossed a door before reaching a wall
    crossing_room: np.ndarray  # [C] the room entered
    crossing_distance: np.ndarray  # [C] distance along the ray to the door


def march(
    layout: Layout,
    origins: np.ndarray,
    directions: np.ndarray,
    lengths: np.ndarray,
    step: float = 0.05,
) -> Rays:
    """Casts 2-D rays on the plan, passing through door openings and stopping at walls.

    Args:
      layout: the house.
      origins: `[R, 2]` ray origins (inside rooms).
      directions: `[R, 2]` unit directions.
      lengths: `[R]` maximum distance of each ray.
      step: sampling step along the rays, metres.
    """
    origins = np.asarray(origins, np.float64)
    directions = np.asarray(directions, np.float64)
    lengths = np.asarray(lengths, np.float64)
    r = len(origins)
    if r == 0:
        empty = np.zeros(0)
        return Rays(
            empty, empty.astype(np.int64), empty.astype(np.int64), empty.astype(np.int64), empty
        )
    t = np.arange(0.5, math.ceil(float(lengths.max()) / step) + 0.5) * step  # [T]
    points = origins[:, None, :] + t[None, :, None] * directions[:, None, :]  # [R, T, 2]
    rooms = room_at(layout, points)  # [R, T]
    start_room = room_at(layout, origins)
    ray, k = np.nonzero(rooms[:, 1:] != rooms[:, :-1])
    here, there = rooms[ray, k], rooms[ray, k + 1]
    distance = (t[k] + t[k + 1]) / 2
    crossing = origins[ray] + distance[:, None] * directions[ray]
    ok = there >= 0
    if layout.doors:
        pairs = np.array([d.rooms for d in layout.doors])  # [D, 2]
        centers = np.array([d.center for d in layout.doors])  # [D, 2]
        half = np.array([d.width / 2 for d in layout.doors]) + step
        same = ((pairs[None, :, 0] == here[:, None]) & (pairs[None, :, 1] == there[:, None])) | (
            (pairs[None, :, 1] == here[:, None]) & (pairs[None, :, 0] == there[:, None])
        )
        near = np.linalg.norm(crossing[:, None, :] - centers[None], axis=-1) <= half[None]
        ok &= np.any(same & near, axis=1)
    else:
        ok &= False
    reach = lengths.copy()
    blocked = ~ok
    np.minimum.at(reach, ray[blocked], distance[blocked])
    keep = ok & (distance < reach[ray])
    return Rays(
        reach=reach,
        start_room=start_room,
        crossing_ray=ray[keep],
        crossing_room=there[keep],
        crossing_distance=distance[keep],
    )


def line_of_sight(layout: Layout, a: np.ndarray, b: np.ndarray, step: float = 0.05) -> np.ndarray:
    """Whether the straight segments `a[R, 2] -> b[R, 2]` cross no wall (doors pass), `[R]` bool."""
    a = np.asarray(a, np.float64)
    b = np.asarray(b, np.float64)
    delta = b - a
    length = np.linalg.norm(delta, axis=-1)
    direction = delta / np.maximum(length, 1e-9)[:, None]
    rays = march(layout, a, direction, length, step=step)
    return rays.reach >= length - 1e-9
