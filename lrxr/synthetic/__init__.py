"""The synthetic Landmark world: procedurally generated houses, features and landmark episodes.

A new user without Matterport3D data can run the whole lrxr pipeline on it, and every test can
use realistic data the project makes itself. `generate_world()` writes (or reuses from the cache)
a world in the real file formats, so the same loaders read it as read real data::

    from lrxr.synthetic import WorldConfig, WorldFiles, generate_world
    files = WorldFiles(generate_world(config=WorldConfig()))
    files.connectivity_dir, files.landmark_rxr("train"), files.r2r("val_unseen"), files.features

Two instruction families share the houses and their nouns, as RxR and R2R do (the paper's
Table 2): the Landmark / RxR-style one (`LandmarkRxR_<split>.json`: long paths, one
sub-instruction per landmark) and the R2R-style one (`R2R_<split>.json`: short paths of their
own, 3 terse whole-path wordings each); `lrxr.synthetic.domain.domain_statistics(world_dir)`
measures the gap. `domain` is imported by its own name, not re-exported here: it reads through
`lrxr.data` and `lrxr.graphs`, which import JAX, and `import lrxr.synthetic` stays NumPy-only.

Modules: `layout` (rooms, doors, viewpoints, edges, stairs), `sight` (rays and line of sight on
a plan), `objects` (named objects), `features` (synthetic panoramic features), `instructions`
(templated Landmark-style sub-instructions), `episodes` (reference paths, landmark
segmentation), `r2r_style` (the R2R-style paths and templates), `world` (config, houses,
episodes: the world in memory), `files` (the real file formats, the manifest, the cache),
`domain` (the two families' statistics and overlap).
"""

from lrxr.synthetic.episodes import SyntheticEpisode
from lrxr.synthetic.features import CONCEPTS, NUM_VIEWS, concept_index, view_angles
from lrxr.synthetic.files import (
    MANIFEST,
    WorldFiles,
    default_world_dir,
    generate_world,
    load_manifest,
    manifest,
    summary,
    write_world,
)
from lrxr.synthetic.layout import ROOM_TYPES, Door, Layout, Room
from lrxr.synthetic.objects import OBJECT_NAMES, OBJECTS_BY_ROOM, PlacedObject
from lrxr.synthetic.r2r_style import R2R_TURN_PHRASES
from lrxr.synthetic.world import (
    LANDMARK_WORDINGS,
    SPLITS,
    VERSION,
    House,
    World,
    WorldConfig,
    build_world,
)

__all__ = [
    "CONCEPTS",
    "LANDMARK_WORDINGS",
    "MANIFEST",
    "NUM_VIEWS",
    "OBJECTS_BY_ROOM",
    "OBJECT_NAMES",
    "R2R_TURN_PHRASES",
    "ROOM_TYPES",
    "SPLITS",
    "VERSION",
    "Door",
    "House",
    "Layout",
    "PlacedObject",
    "Room",
    "SyntheticEpisode",
    "World",
    "WorldConfig",
    "WorldFiles",
    "build_world",
    "concept_index",
    "default_world_dir",
    "generate_world",
    "load_manifest",
    "manifest",
    "summary",
    "view_angles",
    "write_world",
]
