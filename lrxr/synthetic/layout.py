"""Procedural house plans: rooms, doors, viewpoints, navigable edges and stairs (host side).

A house is one or two floors laid out side by side on one 2-D plan (no two rooms overlap from
above, which keeps top-down plots readable and makes every geometric query two-dimensional). A
floor is a *hub* (a hallway, sometimes a living room) running along +x with a row of rooms above
it and a row below it; every side room opens onto the hub or onto its left neighbour through a
door, and some neighbours share an extra door. With a second floor, a staircase continues the
ground hub along +x, rising 3 m, and the upper hub continues beyond it.

Viewpoints sit on a jittered grid inside each room, about `spacing` metres apart; navigable
edges join grid neighbours of a room (8-neighbourhood) and, through each door, the two
viewpoints nearest the door. Stairs are a chain of viewpoints whose height rises with x.
Camera positions are `floor height + camera height` (about 1.5 m), as in Matterport3D poses.

The line-of-sight questions the synthetic features ask of a plan (which rooms a ray passes
through, where it meets a wall, which doors it crosses) are answered by `lrxr.synthetic.sight`.
"""

from __future__ import annotations

import dataclasses
import string

import numpy as np
import scipy.sparse
import scipy.sparse.csgraph

__all__ = [
    "CAMERA_HEIGHT",
    "FLOOR_HEIGHT",
    "ROOM_TYPES",
    "STAIR_LENGTH",
    "Door",
    "Layout",
    "Room",
    "check_layout",
    "generate_layout",
    "random_scan_id",
    "random_viewpoint_id",
]


ROOM_TYPES = (
    "hallway",
    "living room",
    "kitchen",
    "dining room",
    "bedroom",
    "bathroom",
    "office",
    "laundry room",
    "staircase",
)
"""Every room type a house can contain (its order fixes the room feature channels)."""

FLOOR_HEIGHT = 3.0
"""Height difference between the two floors, metres."""

CAMERA_HEIGHT = 1.5
"""Nominal camera height above the floor, metres (Matterport3D's `height` is about this)."""

STAIR_LENGTH = 3.2
"""Horizontal run of the staircase, metres."""

_SCAN_ALPHABET = string.ascii_letters + string.digits


@dataclasses.dataclass(frozen=True)
class Room:
    """An axis-aligned rectangular room. `bounds = (x0, y0, x1, y1)` in metres."""

    index: int
    type: str
    floor: int  # 0 or 1; the staircase belongs to floor 0 and opens onto both
    bounds: tuple[float, float, float, float]

    @property
    def center(self) -> tuple[float, float]:
        x0, y0, x1, y1 = self.bounds
        return (x0 + x1) / 2, (y0 + y1) / 2

    def contains(self, xy: np.ndarray, margin: float = 0.0) -> np.ndarray:
        x0, y0, x1, y1 = self.bounds
        return (
            (xy[..., 0] >= x0 + margin)
            & (xy[..., 0] < x1 - margin)
            & (xy[..., 1] >= y0 + margin)
            & (xy[..., 1] < y1 - margin)
        )


@dataclasses.dataclass(frozen=True)
class Door:
    """An opening of `width` metres centred at `center` in the wall between two rooms.

    The opening between a hub and the staircase spans the whole shared wall.
    """

    rooms: tuple[int, int]
    center: tuple[float, float]
    width: float


@dataclasses.dataclass(frozen=True, eq=False)
class Layout:
    """The plan and navigation graph of one house. Shapes: `N` viewpoints, `E` edges."""

    scan: str
    rooms: tuple[Room, ...]
    doors: tuple[Door, ...]
    viewpoint_ids: tuple[str, ...]
    positions: np.ndarray  # [N, 3] float64, camera positions, metres, z up
    heights: np.ndarray  # [N] float64, camera height above the floor
    room_of: np.ndarray  # [N] int64, index into `rooms`
    edges: np.ndarray  # [E, 2] int64, undirected navigable edges, i < j, sorted

    @property
    def num_viewpoints(self) -> int:
        return len(self.viewpoint_ids)

    @property
    def num_floors(self) -> int:
        return 1 + max(r.floor for r in self.rooms)

    def room_type_of(self) -> tuple[str, ...]:
        """The room type of every viewpoint, `[N]`."""
        return tuple(self.rooms[r].type for r in self.room_of)

    def adjacency(self) -> np.ndarray:
        """Symmetric boolean adjacency `[N, N]`."""
        n = self.num_viewpoints
        a = np.zeros((n, n), bool)
        a[self.edges[:, 0], self.edges[:, 1]] = True
        a[self.edges[:, 1], self.edges[:, 0]] = True
        return a

    def edge_lengths(self) -> np.ndarray:
        """Euclidean length of every edge, `[E]`."""
        return np.linalg.norm(
            self.positions[self.edges[:, 1]] - self.positions[self.edges[:, 0]], axis=-1
        )

    def shortest_paths(self) -> tuple[np.ndarray, np.ndarray]:
        """Geodesic distances `[N, N]` and scipy predecessors `[N, N]` (-9999 for none)."""
        n = self.num_viewpoints
        w = self.edge_lengths()
        sparse = scipy.sparse.csr_matrix((w, (self.edges[:, 0], self.edges[:, 1])), shape=(n, n))
        dist, pred = scipy.sparse.csgraph.dijkstra(sparse, directed=False, return_predecessors=True)
        return dist, pred


def random_scan_id(rng: np.random.Generator) -> str:
    """An 11-character alphanumeric scan id, like Matterport3D's (never contains `_`)."""
    return "".join(_SCAN_ALPHABET[i] for i in rng.integers(0, len(_SCAN_ALPHABET), 11))


def random_viewpoint_id(rng: np.random.Generator) -> str:
    """A 32-hex-character viewpoint id, like Matterport3D's skybox prefixes."""
    return rng.bytes(16).hex()


def _side_room_types(rng: np.random.Generator, count: int, hub_type: str) -> list[str]:
    required = ["kitchen", "bedroom", "bathroom"]
    if hub_type != "living room":
        required.append("living room")
    extra = ["bedroom", "bathroom", "dining room", "office", "laundry room", "bedroom", "office"]
    more = rng.choice(
        len(extra), size=min(len(extra), max(0, count - len(required))), replace=False
    )
    types = required[:count] + [extra[int(i)] for i in more]
    types += [extra[int(i)] for i in rng.integers(0, len(extra), count - len(types))]
    rng.shuffle(types)
    return types


def _plan_floor(
    rng: np.random.Generator,
    *,
    floor: int,
    x0: float,
    n_side: int,
    hub_type: str,
    side_types: list[str],
    room_size: tuple[float, float],
    hall_width: tuple[float, float],
    door_width: float,
    extra_door_prob: float,
    rooms: list[Room],
    doors: list[Door],
) -> int:
    """Adds one floor's hub and side rooms to `rooms` / `doors`; returns the hub's index."""
    depth = (
        rng.uniform(*hall_width)
        if hub_type == "hallway"
        else rng.uniform(room_size[0], room_size[0] + 1.0)
    )
    n_top = (n_side + 1) // 2
    rows = [("top", n_top), ("bottom", n_side - n_top)]
    widths = {side: rng.uniform(*room_size, size=k) for side, k in rows}
    depths = {side: rng.uniform(*room_size) for side, _ in rows}
    length = max(max(float(w.sum()) for w in widths.values()), 2 * room_size[0])
    hub = len(rooms)
    rooms.append(Room(hub, hub_type, floor, (x0, 0.0, x0 + length, depth)))
    types = iter(side_types)
    for side, k in rows:
        xs = x0 + np.concatenate([[0.0], np.cumsum(widths[side])])
        y0, y1 = (depth, depth + depths[side]) if side == "top" else (-depths[side], 0.0)
        wall_y = depth if side == "top" else 0.0
        for j in range(k):
            index = len(rooms)
            rooms.append(
                Room(
                    index,
                    next(types),
                    floor,
                    (float(xs[j]), float(y0), float(xs[j + 1]), float(y1)),
                )
            )
            lo, hi = xs[j] + 0.8, xs[j + 1] - 0.8
            to_hub = j == 0 or rng.random() > 0.25
            if to_hub:
                doors.append(Door((hub, index), (float(rng.uniform(lo, hi)), wall_y), door_width))
            if j > 0 and (not to_hub or rng.random() < extra_door_prob):
                doors.append(
                    Door(
                        (index - 1, index),
                        (float(xs[j]), float(rng.uniform(y0 + 0.8, y1 - 0.8))),
                        door_width,
                    )
                )
    return hub


def _room_grid(rng: np.random.Generator, room: Room, spacing: float, jitter: float):
    """Jittered grid of viewpoints in a room: xy `[n, 2]` and grid coordinates `[n, 2]`."""
    x0, y0, x1, y1 = room.bounds
    nx = max(1, round((x1 - x0) / spacing))
    ny = max(1, round((y1 - y0) / spacing))
    gx, gy = np.meshgrid(np.arange(nx), np.arange(ny), indexing="ij")
    grid = np.stack([gx.ravel(), gy.ravel()], -1)
    xy = np.stack(
        [x0 + (grid[:, 0] + 0.5) * (x1 - x0) / nx, y0 + (grid[:, 1] + 0.5) * (y1 - y0) / ny], -1
    )
    xy = xy + rng.uniform(-jitter, jitter, xy.shape)
    return xy, grid


def _door_on_edge(door: Door, rooms: list[Room], a: np.ndarray, b: np.ndarray) -> Door:
    """Moves a door along its wall to where the edge `a -> b` crosses it (within the wall)."""
    ra, rb = rooms[door.rooms[0]].bounds, rooms[door.rooms[1]].bounds
    cx, cy = door.center
    horizontal = abs(cy - ra[1]) < 1e-9 or abs(cy - ra[3]) < 1e-9  # the wall is y = cy
    axis, wall = (0, cy) if horizontal else (1, cx)
    other = 1 - axis
    if abs(b[other] - a[other]) < 1e-9:
        return door
    t = (wall - a[other]) / (b[other] - a[other])
    cross = a[axis] + t * (b[axis] - a[axis])
    lo = max(ra[axis], rb[axis]) + door.width / 2 + 0.05
    hi = min(ra[axis + 2], rb[axis + 2]) - door.width / 2 - 0.05
    if lo > hi:  # an opening as wide as the wall (the staircase) stays where it is
        return door
    cross = float(np.clip(cross, lo, hi))
    return Door(door.rooms, (cross, cy) if horizontal else (cx, cross), door.width)


def generate_layout(
    rng: np.random.Generator,
    *,
    scan: str,
    rooms_per_house: tuple[int, int] = (4, 8),
    stairs_prob: float = 0.3,
    spacing: float = 2.0,
    jitter: float = 0.2,
    room_size: tuple[float, float] = (4.0, 6.5),
    hall_width: tuple[float, float] = (2.0, 2.6),
    door_width: float = 0.9,
    extra_door_prob: float = 0.35,
    max_edge_length: float = 3.5,
) -> Layout:
    """Generates one house (see the module docstring).

    Args:
      rng: the house's random generator (consumed).
      scan: the scan id to give the house.
      rooms_per_house: inclusive range of rooms, hubs included, the staircase not.
      stairs_prob: probability of a second floor joined by stairs (needs at least 5 rooms).
      spacing: target distance between neighbouring viewpoints of a room, metres.
      jitter: uniform jitter of each viewpoint coordinate, metres.
      room_size: range of side-room widths and depths, metres.
      hall_width: range of hallway widths, metres.
      door_width: width of a door opening, metres.
      extra_door_prob: probability of a door between two neighbouring side rooms.
      max_edge_length: in-room edges longer than this (jittered diagonals) are dropped.
    """
    lo, hi = rooms_per_house
    if not 3 <= lo <= hi:
        raise ValueError(f"rooms_per_house must satisfy 3 <= lo <= hi, got {rooms_per_house}")
    rooms, doors = _plan_house(
        rng,
        rooms_per_house=rooms_per_house,
        stairs_prob=stairs_prob,
        room_size=room_size,
        hall_width=hall_width,
        door_width=door_width,
        extra_door_prob=extra_door_prob,
    )
    xy_parts, z_parts, room_parts, edge_parts = [], [], [], []
    offset = 0
    for room in rooms:
        xy, floor_z, local = _room_viewpoints(rng, room, spacing, jitter, max_edge_length)
        xy_parts.append(xy)
        z_parts.append(floor_z)
        room_parts.append(np.full(len(xy), room.index))
        edge_parts += [(offset + a, offset + b) for a, b in local]
        offset += len(xy)
    xy = np.concatenate(xy_parts)
    room_of = np.concatenate(room_parts)
    heights = CAMERA_HEIGHT + rng.normal(0.0, 0.02, len(xy))
    # Rounded to 0.1 mm so the positions written to the connectivity files are these exactly.
    xy = np.round(xy, 4)
    heights = np.round(heights, 4)
    positions = np.round(np.concatenate([xy, (np.concatenate(z_parts) + heights)[:, None]], -1), 4)
    door_edges, doors = _place_doors(doors, rooms, xy, room_of)
    edges = np.array(sorted(set(edge_parts + door_edges)), dtype=np.int64).reshape(-1, 2)
    layout = Layout(
        scan=scan,
        rooms=tuple(rooms),
        doors=tuple(doors),
        viewpoint_ids=_viewpoint_ids(rng, len(xy)),
        positions=positions,
        heights=heights,
        room_of=room_of,
        edges=edges,
    )
    check_layout(layout)
    return layout


def _plan_house(
    rng: np.random.Generator,
    *,
    rooms_per_house: tuple[int, int],
    stairs_prob: float,
    room_size: tuple[float, float],
    hall_width: tuple[float, float],
    door_width: float,
    extra_door_prob: float,
) -> tuple[list[Room], list[Door]]:
    """The rooms and doors of a house: a ground floor around a hub and, with probability
    `stairs_prob` (at least 5 rooms), a staircase up to a second floor around a hallway."""
    lo, hi = rooms_per_house
    n_rooms = int(rng.integers(lo, hi + 1))
    two_floors = n_rooms >= 5 and rng.random() < stairs_prob
    n_upper = int(rng.integers(2, min(4, n_rooms - 3) + 1)) if two_floors else 0
    n_ground = n_rooms - n_upper
    hub_type = "hallway" if rng.random() < 0.75 else "living room"
    rooms: list[Room] = []
    doors: list[Door] = []
    # What both floors share; `_plan_floor` appends to `rooms` and `doors`.
    shared = dict(room_size=room_size, door_width=door_width, extra_door_prob=extra_door_prob)
    shared.update(rooms=rooms, doors=doors)
    hub0 = _plan_floor(
        rng,
        floor=0,
        x0=0.0,
        n_side=n_ground - 1,
        hub_type=hub_type,
        side_types=_side_room_types(rng, n_ground - 1, hub_type),
        hall_width=hall_width,
        **shared,
    )
    if not two_floors:
        return rooms, doors
    hx0, hy0, hx1, hy1 = rooms[hub0].bounds
    width = min(hy1 - hy0, 2.4)
    stair = len(rooms)
    rooms.append(Room(stair, "staircase", 0, (hx1, hy0, hx1 + STAIR_LENGTH, hy0 + width)))
    doors.append(Door((hub0, stair), (hx1, hy0 + width / 2), width))
    upper_types = [
        str(t)
        for t in rng.choice(
            ["bedroom", "bathroom", "office", "bedroom"], size=n_upper - 1, replace=False
        )
    ]
    hub1 = _plan_floor(
        rng,
        floor=1,
        x0=hx1 + STAIR_LENGTH,
        n_side=n_upper - 1,
        hub_type="hallway",
        side_types=upper_types,
        hall_width=(width + 0.01, max(width + 0.01, hall_width[1])),
        **shared,
    )
    doors.append(Door((stair, hub1), (hx1 + STAIR_LENGTH, hy0 + width / 2), width))
    return rooms, doors


def _room_viewpoints(
    rng: np.random.Generator, room: Room, spacing: float, jitter: float, max_edge_length: float
) -> tuple[np.ndarray, np.ndarray, list[tuple[int, int]]]:
    """A room's viewpoints: `[P, 2]` jittered positions, their `[P]` floor heights and the
    in-room edges `(i, j)` between them (a staircase: two viewpoints on its ramp)."""
    if room.type == "staircase":
        x0, y0, x1, y1 = room.bounds
        xs = x0 + (np.arange(2) + 0.5) * (x1 - x0) / 2
        xy = np.stack([xs, np.full(2, (y0 + y1) / 2)], -1)
        xy = xy + rng.uniform(-jitter, jitter, xy.shape) * np.array([0.5, 1.0])
        floor_z = FLOOR_HEIGHT * (xy[:, 0] - x0) / (x1 - x0)
        return xy, floor_z, [(0, 1)]
    xy, grid = _room_grid(rng, room, spacing, jitter)
    floor_z = np.full(len(xy), FLOOR_HEIGHT * room.floor)
    diff = np.abs(grid[:, None, :] - grid[None, :, :]).max(-1)
    length = np.linalg.norm(xy[:, None] - xy[None, :], axis=-1)
    i, j = np.nonzero(np.triu((diff == 1) & (length <= max_edge_length)))
    return xy, floor_z, list(zip(i.tolist(), j.tolist(), strict=True))


def _place_doors(
    doors: list[Door], rooms: list[Room], xy: np.ndarray, room_of: np.ndarray
) -> tuple[list[tuple[int, int]], list[Door]]:
    """Joins each door's rooms by an edge between their viewpoints nearest the door, and moves
    the door onto that edge; returns the edges and the moved doors."""
    edges, placed = [], []
    for door in doors:
        ends = []
        for r in door.rooms:
            members = np.flatnonzero(room_of == r)
            d = np.linalg.norm(xy[members] - np.asarray(door.center), axis=-1)
            ends.append(int(members[np.argmin(d)]))
        edges.append(tuple(sorted(ends)))
        placed.append(_door_on_edge(door, rooms, xy[ends[0]], xy[ends[1]]))
    return edges, placed


def _viewpoint_ids(rng: np.random.Generator, n: int) -> tuple[str, ...]:
    """`n` distinct random viewpoint ids."""
    ids: list[str] = []
    while len(ids) < n:
        vid = random_viewpoint_id(rng)
        if vid not in ids:
            ids.append(vid)
    return tuple(ids)


def check_layout(layout: Layout) -> None:
    """Raises `ValueError` unless the house's navigation graph is connected and well formed."""
    n = layout.num_viewpoints
    if n == 0 or layout.edges.size == 0:
        raise ValueError(f"house {layout.scan}: no viewpoints or no edges")
    if np.any(layout.edges[:, 0] >= layout.edges[:, 1]):
        raise ValueError(f"house {layout.scan}: edges must be (i, j) with i < j")
    adj = scipy.sparse.csr_matrix(layout.adjacency())
    count, _ = scipy.sparse.csgraph.connected_components(adj, directed=False)
    if count != 1:
        raise ValueError(f"house {layout.scan}: navigation graph has {count} components")
