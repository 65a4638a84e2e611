"""Synthetic panoramic features `[36, F]`: what each view direction of a viewpoint sees.

Views follow the R2R discretisation: view `v = 12 * e + h` looks at absolute heading `h * 30`
degrees (heading 0 faces +y and grows turning right, `atan2(dx, dy)`) and elevation
`(e - 1) * 30` degrees. Each view first gets a vector of named *concept* activations:

- `object:<name>` (one per name in `OBJECT_NAMES`): for every object in line of sight (through
  doors, not through walls), `exp(-d / object_decay)` times a heading kernel
  `exp((cos(view heading - object heading) - 1) / heading_width**2)` times an elevation kernel
  `exp(-(view elevation - object elevation)**2 / (2 elevation_width**2))`: nearer objects are
  stronger and an object lights up the views facing it.
- `room:<type>` (one per type in `ROOM_TYPES`): a ray cast along the view heading sees the room it
  starts in (1) and every room it enters through a door at distance `d` (`exp(-d / room_decay)`);
  three rays per view (at the view heading and 10 degrees either side) are averaged; views looking
  up or down are weighted 0.6.
- `depth`: distance along the ray to the first wall, over `max_range` (looking down it meets the
  floor after 3 m, looking up the ceiling after 2.2 m).
- `door`: `exp(-d / 2)` summed over the doors the ray passes through.

The concepts are mapped to `F` feature channels by a fixed basis shared by all houses of a world:
`"channels"` puts concept `c` in channel `c` (the rest carry noise only), `"random"` gives each
concept a fixed random unit direction. Gaussian noise of standard deviation `noise` is added to
every entry, so grounding a word in a view needs learning, and is possible: the name of an object
in an instruction corresponds to one direction of feature space.
"""

from __future__ import annotations

import numpy as np

from lrxr.synthetic.layout import ROOM_TYPES, Layout
from lrxr.synthetic.objects import OBJECT_NAMES, PlacedObject
from lrxr.synthetic.sight import line_of_sight, march

__all__ = [
    "CONCEPTS",
    "FEATURE_BASES",
    "GEOMETRY_CHANNELS",
    "NUM_ELEVATIONS",
    "NUM_HEADINGS",
    "NUM_VIEWS",
    "concept_activations",
    "concept_index",
    "feature_basis",
    "panorama_features",
    "view_angles",
]


NUM_HEADINGS = 12
NUM_ELEVATIONS = 3
NUM_VIEWS = NUM_HEADINGS * NUM_ELEVATIONS
GEOMETRY_CHANNELS = ("depth", "door")
FEATURE_BASES = ("channels", "random")

CONCEPTS: tuple[str, ...] = (
    tuple(f"object:{n}" for n in OBJECT_NAMES)
    + tuple(f"room:{t}" for t in ROOM_TYPES)
    + GEOMETRY_CHANNELS
)
"""Names of the concept activations, in channel order for the `"channels"` basis."""

_LOOK_CAP = (3.0, np.inf, 2.2)  # distance at which a view looking down / level / up meets a surface
_ROOM_ELEVATION_WEIGHT = np.array([0.6, 1.0, 0.6])
_DOOR_ELEVATION_WEIGHT = np.array([0.5, 1.0, 0.5])
_SUB_RAYS = (-10.0, 0.0, 10.0)  # degrees: each view's rays, averaged


def concept_index(name: str) -> int:
    """Index of a concept (`"object:sofa"`, `"room:kitchen"`, `"depth"`, ...) in `CONCEPTS`."""
    try:
        return CONCEPTS.index(name)
    except ValueError:
        raise KeyError(f"unknown concept {name!r}; known: {', '.join(CONCEPTS)}") from None


def view_angles() -> tuple[np.ndarray, np.ndarray]:
    """Absolute heading and elevation (radians) of the 36 views, `[V]` each, `v = 12 * e + h`."""
    v = np.arange(NUM_VIEWS)
    return (v % NUM_HEADINGS) * (2 * np.pi / NUM_HEADINGS), (v // NUM_HEADINGS - 1) * (np.pi / 6)


def concept_activations(
    layout: Layout,
    objects: tuple[PlacedObject, ...],
    *,
    object_decay: float = 2.5,
    room_decay: float = 3.0,
    heading_width: float = 0.35,
    elevation_width: float = 0.5,
    max_range: float = 10.0,
) -> np.ndarray:
    """Noise-free concept activations of every view of every viewpoint, `[N, V, C]` float64.

    See the module docstring for the definition of each concept.
    """
    n = layout.num_viewpoints
    out = np.zeros((n, NUM_HEADINGS * NUM_ELEVATIONS, len(CONCEPTS)))
    view_heading, view_elevation = view_angles()
    xy = layout.positions[:, :2]

    if objects:
        obj_pos = np.array([o.position for o in objects])  # [O, 3]
        obj_channel = np.array([concept_index(f"object:{o.name}") for o in objects])
        delta = obj_pos[None, :, :] - layout.positions[:, None, :]  # [N, O, 3]
        horizontal = np.hypot(delta[..., 0], delta[..., 1])
        distance = np.linalg.norm(delta, axis=-1)
        heading = np.arctan2(delta[..., 0], delta[..., 1])
        elevation = np.arctan2(delta[..., 2], horizontal)
        ii, oo = np.meshgrid(np.arange(n), np.arange(len(objects)), indexing="ij")
        visible = (distance <= max_range).ravel()
        visible[visible] = line_of_sight(
            layout, xy[ii.ravel()[visible]], obj_pos[oo.ravel()[visible], :2]
        )
        visible = visible.reshape(n, len(objects))
        weight = np.exp(-distance / object_decay) * visible  # [N, O]
        k_heading = np.exp(
            (np.cos(view_heading[None, None, :] - heading[..., None]) - 1) / heading_width**2
        )
        k_elevation = np.exp(
            -((view_elevation[None, None, :] - elevation[..., None]) ** 2)
            / (2 * elevation_width**2)
        )
        contribution = weight[..., None] * k_heading * k_elevation  # [N, O, V]
        for k in range(len(objects)):
            out[:, :, obj_channel[k]] += contribution[:, k, :]

    # Rays at the view heading and +-10 degrees (averaged), shared by the three elevations.
    sub = len(_SUB_RAYS)
    angles = (
        np.arange(NUM_HEADINGS)[:, None] * (2 * np.pi / NUM_HEADINGS)
        + np.radians(_SUB_RAYS)[None, :]
    ).ravel()  # [H * sub]
    directions = np.stack([np.sin(angles), np.cos(angles)], -1)
    count = n * NUM_HEADINGS * sub
    rays = march(
        layout,
        np.repeat(xy, NUM_HEADINGS * sub, axis=0),
        np.tile(directions, (n, 1)),
        np.full(count, max_range),
        step=0.1,
    )
    room_type_index = np.array([ROOM_TYPES.index(r.type) for r in layout.rooms])
    room_base = concept_index(f"room:{ROOM_TYPES[0]}")
    rooms_seen = np.zeros((count, len(ROOM_TYPES)))
    rooms_seen[np.arange(count), room_type_index[rays.start_room]] += 1.0
    np.add.at(
        rooms_seen,
        (rays.crossing_ray, room_type_index[rays.crossing_room]),
        np.exp(-rays.crossing_distance / room_decay),
    )
    doors_seen = np.zeros(count)
    np.add.at(doors_seen, rays.crossing_ray, np.exp(-rays.crossing_distance / 2.0))
    rooms_seen = rooms_seen.reshape(n, 1, NUM_HEADINGS, sub, len(ROOM_TYPES)).mean(3)
    doors_seen = doors_seen.reshape(n, NUM_HEADINGS, sub).mean(-1)
    out[:, :, room_base : room_base + len(ROOM_TYPES)] = (
        rooms_seen * _ROOM_ELEVATION_WEIGHT[None, :, None, None]
    ).reshape(n, NUM_VIEWS, -1)
    reach = rays.reach.reshape(n, 1, NUM_HEADINGS, sub).mean(-1)
    depth = np.minimum(reach, np.array(_LOOK_CAP)[None, :, None]) / max_range
    out[:, :, concept_index("depth")] = depth.reshape(n, NUM_VIEWS)
    door = doors_seen.reshape(n, 1, NUM_HEADINGS) * _DOOR_ELEVATION_WEIGHT[None, :, None]
    out[:, :, concept_index("door")] = door.reshape(n, NUM_VIEWS)
    return out


def feature_basis(
    rng: np.random.Generator, *, feature_size: int, kind: str = "channels"
) -> np.ndarray:
    """The fixed map from concepts to feature channels, `[C, F]` float64 (see module docstring)."""
    c = len(CONCEPTS)
    if kind == "channels":
        if feature_size < c:
            raise ValueError(
                f"feature basis 'channels' needs feature_size >= {c} concepts, got "
                f"{feature_size}; use 'random' for smaller features"
            )
        return np.eye(c, feature_size)
    if kind == "random":
        if feature_size < 1:
            raise ValueError(f"feature_size must be >= 1, got {feature_size}")
        basis = rng.normal(size=(c, feature_size))
        return basis / np.linalg.norm(basis, axis=-1, keepdims=True)
    raise ValueError(f"unknown feature basis {kind!r}; choose one of {FEATURE_BASES}")


def panorama_features(
    rng: np.random.Generator, activations: np.ndarray, basis: np.ndarray, *, noise: float = 0.08
) -> np.ndarray:
    """Features `[N, V, F]` float32: activations `[N, V, C]` through `basis [C, F]`, plus noise."""
    if noise < 0:
        raise ValueError(f"noise must be >= 0, got {noise}")
    clean = activations @ basis
    return (clean + noise * rng.standard_normal(clean.shape)).astype(np.float32)
