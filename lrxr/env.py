"""A pure functional navigation environment over padded graph tensors (device side).

Panoramic action space (Fried et al. 2018, "Speaker-Follower Models"): at every step the agent
picks one navigable neighbour of its viewpoint or STOP. With `K` the maximum degree of the
`GraphSet`, an action is a slot in `[0, K]`: slot `k < K` moves to `neighbors[node, k]`, slot `K`
is STOP. There is no simulator object and no hidden reset: every function takes the graph tables
as arguments, `step` freezes finished episodes behind `done`, and re-initialization (the paper's
evaluation, `lrxr.reinit`) is the explicit pure function `place_episode`.

Single-episode cores (`*_episode`) are written for one episode; the public `reset`, `step`,
`observe` and `teacher_action` are their batched forms over a leading `[B]` axis.
"""

from __future__ import annotations

import functools
from typing import Literal

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from lrxr import features as features_lib
from lrxr.graphs import PAD

__all__ = [
    "EnvState",
    "Observation",
    "TeacherKind",
    "neighbor_slot",
    "observe",
    "observe_episode",
    "place_episode",
    "reset",
    "reset_episode",
    "step",
    "step_episode",
    "teacher_action",
    "teacher_episode",
    "walked_distance",
    "wrap_angle",
]

TeacherKind = Literal["path", "shortest"]


@struct.dataclass
class EnvState:
    """One episode's state. `P = max_steps + 1` positions, `L` reference length, `M` landmarks."""

    scan_index: jax.Array  # [] int32
    node: jax.Array  # [] int32, current viewpoint
    heading: jax.Array  # [] float32, radians, R2R convention
    steps: jax.Array  # [] int32, moves and stops taken
    done: jax.Array  # [] bool, stopped or out of steps
    invalid_actions: jax.Array  # [] int32, actions refused because they named no neighbour
    trajectory: jax.Array  # [P] int32, visited nodes, PAD padded
    trajectory_length: jax.Array  # [] int32
    reference: jax.Array  # [L] int32, reference path, PAD padded
    reference_length: jax.Array  # [] int32
    landmark_positions: jax.Array  # [M] int32, indices into `reference`, PAD padded
    landmark_count: jax.Array  # [] int32
    progress: jax.Array  # [] int32, furthest reference position reached in order

    @property
    def max_steps(self) -> int:
        return self.trajectory.shape[-1] - 1


@struct.dataclass
class Observation:
    """What the agent sees at one step. `K + 1` candidates (slot `K` is STOP), `V` = 36 views."""

    candidate_nodes: jax.Array  # [K + 1] int32, PAD for STOP and empty slots
    candidate_mask: jax.Array  # [K + 1] bool, STOP always valid
    candidate_heading: jax.Array  # [K + 1] float32, relative to the heading, (-pi, pi]; STOP 0
    candidate_elevation: jax.Array  # [K + 1] float32; STOP 0
    candidate_features: jax.Array  # [K + 1, F + A], view facing the neighbour ++ angles; STOP 0
    panorama: jax.Array  # [V, F + A], the 36 views ++ angles relative to the heading
    teacher_action: jax.Array  # [] int32, the oracle slot (IL targets, the teacher policy)
    walked: jax.Array | None = None  # [] float32, metres walked so far (`walked_distance`)


_PI = np.float32(np.pi)
_TWO_PI = np.float32(2 * np.pi)


def _mod_two_pi(x: jax.Array) -> jax.Array:
    """`jnp.mod(x, 2pi)` without `fmod`, which XLA:CPU evaluates one element at a time.

    For `|x| < 4 * 2pi` the truncated remainder is one or two subtractions of `4pi` and `2pi`, each
    exact (Sterbenz), so the result is bit-identical to `jnp.mod`; larger `|x|` take
    `x - 2pi * floor(x / 2pi)`, within a few ulp of it.
    """
    size = jnp.abs(x)
    near = jnp.where(size >= 2 * _TWO_PI, size - 2 * _TWO_PI, size)
    near = jnp.where(near >= _TWO_PI, near - _TWO_PI, near)
    far = size - _TWO_PI * jnp.floor(size / _TWO_PI)
    far = jnp.clip(jnp.where(far >= _TWO_PI, far - _TWO_PI, far), 0, None)
    truncated = jnp.copysign(jnp.where(size < 4 * _TWO_PI, near, far), x)  # fmod(x, 2pi)
    return jnp.where(truncated < 0, truncated + _TWO_PI, truncated)


def wrap_angle(angle: jax.Array) -> jax.Array:
    """Wraps radians into (-pi, pi]: `pi - mod(pi - angle, 2pi)` (see `_mod_two_pi`)."""
    angle = jnp.asarray(angle, jnp.float32)
    return _PI - _mod_two_pi(_PI - angle)


# ----------------------------------------------------------------------------- reset / step


def reset_episode(
    graphs,
    scan_index,
    path,
    path_length,
    heading,
    landmark_positions,
    landmark_count,
    *,
    max_steps: int,
) -> EnvState:
    """Places one agent at the start of its reference path."""
    start = path[0]
    trajectory = jnp.full((max_steps + 1,), PAD, jnp.int32).at[0].set(start)
    del graphs  # the start needs no table; kept for a uniform signature
    return EnvState(
        scan_index=jnp.asarray(scan_index, jnp.int32),
        node=jnp.asarray(start, jnp.int32),
        heading=jnp.asarray(heading, jnp.float32),
        steps=jnp.zeros((), jnp.int32),
        done=jnp.zeros((), bool),
        invalid_actions=jnp.zeros((), jnp.int32),
        trajectory=trajectory,
        trajectory_length=jnp.ones((), jnp.int32),
        reference=jnp.asarray(path, jnp.int32),
        reference_length=jnp.asarray(path_length, jnp.int32),
        landmark_positions=jnp.asarray(landmark_positions, jnp.int32),
        landmark_count=jnp.asarray(landmark_count, jnp.int32),
        progress=jnp.zeros((), jnp.int32),
    )


@functools.partial(jax.jit, static_argnames=("max_steps",))
def reset(graphs, batch, *, max_steps: int = 20) -> EnvState:
    """Batched reset from an `EpisodeBatch`: each row starts at its path's start. -> [B]."""
    return jax.vmap(functools.partial(reset_episode, graphs, max_steps=max_steps))(
        batch.scan_index,
        batch.path,
        batch.path_length,
        batch.heading,
        batch.landmark_positions,
        batch.landmark_count,
    )


def _advance_progress(state: EnvState, node: jax.Array) -> jax.Array:
    """First reference position after `progress` that holds `node`, else `progress`."""
    size = state.reference.shape[0]
    positions = jnp.arange(size, dtype=jnp.int32)
    ahead = (positions > state.progress) & (positions < state.reference_length)
    hit = ahead & (state.reference == node)
    first = jnp.min(jnp.where(hit, positions, size))  # a min-reduce is cheaper than argmax
    return jnp.where(first < size, first, state.progress).astype(jnp.int32)


def step_episode(graphs, state: EnvState, action: jax.Array) -> EnvState:
    """Applies one action to one episode.

    A move sets the heading to the direction of the move. STOP, or running out of steps, sets
    `done`; a done episode stays put and ignores its actions. An action naming no neighbour (an
    empty slot, a negative or too-large index) is refused: the agent stays where it is, the step
    still counts, and `invalid_actions` grows, so the mistake is visible rather than silent.
    """
    s, node = state.scan_index, state.node
    max_degree = graphs.neighbors.shape[-1]
    count = graphs.neighbor_count[s, node]
    slot = jnp.clip(action, 0, max_degree - 1)
    is_stop = action == max_degree
    is_move = (action >= 0) & (action < count)
    live = ~state.done
    move = live & is_move & ~is_stop
    invalid = live & ~is_move & ~is_stop

    new_node = jnp.where(move, graphs.neighbors[s, node, slot], node)
    new_heading = jnp.where(move, graphs.neighbor_heading[s, node, slot], state.heading)
    steps = state.steps + live.astype(jnp.int32)
    trajectory = jnp.where(
        move, state.trajectory.at[state.trajectory_length].set(new_node), state.trajectory
    )
    trajectory_length = state.trajectory_length + move.astype(jnp.int32)
    done = state.done | (live & is_stop) | (steps >= state.max_steps)
    progress = jnp.where(move, _advance_progress(state, new_node), state.progress)
    return state.replace(
        node=new_node,
        heading=new_heading,
        steps=steps,
        done=done,
        invalid_actions=state.invalid_actions + invalid.astype(jnp.int32),
        trajectory=trajectory,
        trajectory_length=trajectory_length,
        progress=progress,
    )


@jax.jit
def step(graphs, state: EnvState, action: jax.Array) -> EnvState:
    """Batched `step_episode`: `state` [B], `action` [B] int32 slots."""
    return jax.vmap(step_episode, in_axes=(None, 0, 0))(graphs, state, action)


def place_episode(
    graphs, state: EnvState, node: jax.Array, heading: jax.Array, progress: jax.Array
) -> EnvState:
    """Puts a live agent at `node` facing `heading` (the re-initialization move, not a step).

    The node is appended to the trajectory, as the agent's new start; `progress` says which
    reference position it stands on, so the path teacher continues from there.
    """
    del graphs
    room = state.trajectory_length < state.trajectory.shape[0]
    trajectory = jnp.where(
        room, state.trajectory.at[state.trajectory_length].set(node), state.trajectory
    )
    return state.replace(
        node=jnp.asarray(node, jnp.int32),
        heading=jnp.asarray(heading, jnp.float32),
        trajectory=trajectory,
        trajectory_length=state.trajectory_length + room.astype(jnp.int32),
        progress=jnp.asarray(progress, jnp.int32),
    )


# ----------------------------------------------------------------------------- teacher


def neighbor_slot(graphs, scan_index, node, target_node) -> jax.Array:
    """The neighbour slot of `node` that leads to `target_node`, or -1 when none does."""
    neighbors = graphs.neighbors[scan_index, node]
    max_degree = neighbors.shape[-1]
    hit = (neighbors == target_node) & (target_node != PAD)
    first = jnp.min(jnp.where(hit, jnp.arange(max_degree, dtype=jnp.int32), max_degree))
    return jnp.where(first < max_degree, first, -1).astype(jnp.int32)


def teacher_episode(graphs, state: EnvState, *, kind: TeacherKind = "path") -> jax.Array:
    """The oracle action of one episode.

    `"path"` (Landmark-RxR / RxR, whose paths are not shortest paths): follow the reference path
    while on it; off it, take the next hop of the shortest path to the next reference node not
    yet reached; STOP at the end of the path. `"shortest"` (R2R's teacher): the next hop of the
    shortest path to the goal, STOP on it. Done episodes, and targets that cannot be reached,
    get STOP.
    """
    s, node = state.scan_index, state.node
    stop = graphs.neighbors.shape[-1]
    last = jnp.maximum(state.reference_length - 1, 0)
    goal = state.reference[last]
    if kind == "shortest":
        target = goal
        at_end = node == goal
    elif kind == "path":
        on_path = state.reference[state.progress] == node
        next_position = jnp.minimum(state.progress + 1, last)
        target = state.reference[next_position]
        at_end = (state.progress >= last) & on_path
    else:
        raise ValueError(f"teacher kind must be 'path' or 'shortest', got {kind!r}")
    slot = graphs.next_slot[s, node, target].astype(jnp.int32)  # -1: no hop (here or none)
    return jnp.where(at_end | state.done | (slot < 0), stop, slot).astype(jnp.int32)


@functools.partial(jax.jit, static_argnames=("kind",))
def teacher_action(graphs, state: EnvState, *, kind: TeacherKind = "path") -> jax.Array:
    """Batched `teacher_episode` -> [B] int32 slots."""
    return jax.vmap(functools.partial(teacher_episode, kind=kind), in_axes=(None, 0))(graphs, state)


# ----------------------------------------------------------------------------- observe


def walked_distance(graphs, state: EnvState) -> jax.Array:
    """Metres walked so far by one episode: the Euclidean lengths of the steps between
    consecutive viewpoints of its trajectory (after a re-initialization, the jump to the
    placed viewpoint counts as one step). `[]` float32."""
    positions = graphs.positions[state.scan_index]  # [N, 3]
    nodes = jnp.maximum(state.trajectory, 0)  # PAD rows are masked below
    step = jnp.linalg.norm(positions[nodes[1:]] - positions[nodes[:-1]], axis=-1)  # [P - 1]
    taken = jnp.arange(step.shape[0]) < state.trajectory_length - 1
    return jnp.sum(jnp.where(taken, step, 0.0)).astype(jnp.float32)


def _panorama_angle_tables() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Constant `[V * 4]` tables with `angle_features(view - h) = cos h * A + sin h * B + C`."""
    view_heading, view_elevation = features_lib.panorama_angles()
    sin_v, cos_v = np.sin(view_heading), np.cos(view_heading)
    zeros = np.zeros_like(sin_v)
    a = np.stack([sin_v, cos_v, zeros, zeros], axis=-1)
    b = np.stack([-cos_v, sin_v, zeros, zeros], axis=-1)
    c = np.stack([zeros, zeros, np.sin(view_elevation), np.cos(view_elevation)], axis=-1)
    return tuple(t.reshape(-1).astype(np.float32) for t in (a, b, c))


def _panorama_angle_features(sin_h: jax.Array, cos_h: jax.Array, repeat: int) -> jax.Array:
    """`angle_features` of the 36 views relative to a heading `h`, `[V, 4 * repeat]`.

    `sin(v - h) = sin v cos h - cos v sin h` and its cosine twin with the views' constant sines
    and cosines, so a step needs the heading's sine and cosine only. The products are formed on
    the flat `[V * 4]` layout, which XLA:CPU vectorises (on `[V, 4]` it does not).
    """
    a, b, c = _panorama_angle_tables()
    flat = cos_h * a + sin_h * b + c
    return features_lib.tile_angles(flat.reshape(features_lib.NUM_VIEWS, 4), repeat)


def _interleave(*planes: jax.Array) -> jax.Array:
    """`jnp.stack(planes, axis=-1)` as one-hot sums, `[..., len(planes)]`, bit for bit equal.

    XLA:CPU fuses the planes' producers into a concatenation along the last axis and evaluates
    each output element through a branch, one scalar at a time (4x the sine / cosine work, no
    vectorisation); `sum_p plane_p * onehot_p` is elementwise, so each plane is computed once per
    row and the short last axis vectorises. Exact for finite planes (`x * 1 + 0 == x`).
    """
    eye = np.eye(len(planes), dtype=np.float32)
    out = planes[0][..., None] * eye[0]
    for plane, onehot in zip(planes[1:], eye[1:], strict=True):
        out = out + plane[..., None] * onehot
    return out


def observe_episode(
    graphs,
    features,
    state: EnvState,
    *,
    angle_repeat: int = 32,
    teacher: TeacherKind = "path",
    dtype=None,
) -> Observation:
    """One episode's observation.

    Visual features are absolute-heading panoramas (R2R); a candidate's visual feature is the
    view facing it, and every feature row gets `angle_features` of its direction relative to the
    current heading appended. `features=None` gives angle features alone (F = 0). `dtype` is the
    dtype of `candidate_features` and `panorama` (default float32); a 16-bit one halves the
    memory a 2048-d observation takes, with the angle features rounded to it as well.
    """
    dtype = jnp.dtype(jnp.float32 if dtype is None else dtype)
    s, node = state.scan_index, state.node
    max_degree = graphs.neighbors.shape[-1]
    neighbors = graphs.neighbors[s, node]
    move_mask = (jnp.arange(max_degree) < graphs.neighbor_count[s, node]) & ~state.done
    absolute_heading = graphs.neighbor_heading[s, node]
    elevation = graphs.neighbor_elevation[s, node]
    relative_heading = jnp.where(move_mask, wrap_angle(absolute_heading - state.heading), 0.0)
    masked_elevation = jnp.where(move_mask, elevation, 0.0)

    sin_h, cos_h = features_lib.sincos(state.heading)
    pano_angles = _panorama_angle_features(sin_h, cos_h, angle_repeat).astype(dtype)
    # The sines and cosines need no wrapping and no mask (masked rows are zeroed here); masking
    # and the STOP row go on the 4 base values, so the tiled rows are written once.
    sin_r, cos_r = features_lib.sincos(absolute_heading - state.heading)
    sin_e, cos_e = features_lib.sincos(elevation)
    cand_base = jnp.where(move_mask[:, None], _interleave(sin_r, cos_r, sin_e, cos_e), 0.0)
    cand_base = jnp.concatenate([cand_base, jnp.zeros((1, 4), cand_base.dtype)])  # STOP row
    cand_angles = features_lib.tile_angles(cand_base.astype(dtype), angle_repeat)
    if features is None:
        panorama = pano_angles
        candidate_features = cand_angles
    else:
        visual = features_lib.gather_panorama(features, s, node).astype(dtype)  # [V, F]
        panorama = jnp.concatenate([visual, pano_angles], axis=-1)
        views = features_lib.view_index(absolute_heading, masked_elevation)
        cand_visual = features_lib.gather_view(features, s, node, views).astype(dtype)  # [K, F]
        cand_visual = jnp.where(move_mask[:, None], cand_visual, 0)
        cand_visual = jnp.concatenate([cand_visual, jnp.zeros((1, visual.shape[-1]), dtype)])
        candidate_features = jnp.concatenate([cand_visual, cand_angles], axis=-1)
    return Observation(
        candidate_nodes=jnp.concatenate(
            [jnp.where(move_mask, neighbors, PAD), jnp.array([PAD], jnp.int32)]
        ),
        candidate_mask=jnp.concatenate([move_mask, jnp.ones((1,), bool)]),
        candidate_heading=jnp.concatenate([relative_heading, jnp.zeros((1,))]),
        candidate_elevation=jnp.concatenate([masked_elevation, jnp.zeros((1,))]),
        candidate_features=candidate_features,
        panorama=panorama,
        teacher_action=teacher_episode(graphs, state, kind=teacher),
        walked=walked_distance(graphs, state),
    )


@functools.partial(jax.jit, static_argnames=("angle_repeat", "teacher", "dtype"))
def observe(graphs, features, state: EnvState, **options) -> Observation:
    """Batched `observe_episode` -> Observation [B]; `options` are its keyword options
    (`angle_repeat`, `teacher`, `dtype`), static under `jit`."""
    core = functools.partial(observe_episode, **options)
    return jax.vmap(core, in_axes=(None, None, 0))(graphs, features, state)
