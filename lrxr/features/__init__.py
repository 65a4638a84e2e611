"""Panoramic features: tables aligned with a `GraphSet`, loaders, geometric features, angles.

See docs/architecture.md (`lrxr.features`). A `FeatureTable` holds `[R + 1, V, F]` features of all
viewpoints with a zero padding row and a `[S, N]` row index; `gather_panorama` reads one panorama
inside jit. Views follow the R2R discretisation `v = 12 * e + h` (`lrxr.features.views`).
"""

from lrxr.features.geometric import (
    DEFAULT_MAX_RANGE,
    GEOMETRIC_CHANNELS,
    GRAPH_CHANNELS,
    geometric_features,
    load_visibility,
)
from lrxr.features.loaders import (
    RESNET_FEATURE_SIZE,
    TSV_FIELDS,
    MissingFeaturesWarning,
    load_hdf5,
    load_tsv,
)
from lrxr.features.table import (
    FeatureError,
    FeatureTable,
    allocate_table,
    check_table,
    concatenate_tables,
    gather_panorama,
    gather_view,
    stack_rows,
    table_rows,
)
from lrxr.features.views import (
    NUM_ELEVATIONS,
    NUM_HEADINGS,
    NUM_VIEWS,
    SINCOS_ACCURATE_RANGE,
    VIEW_ANGLE,
    angle_features,
    panorama_angles,
    sincos,
    tile_angles,
    view_index,
)

__all__ = [
    "DEFAULT_MAX_RANGE",
    "GEOMETRIC_CHANNELS",
    "GRAPH_CHANNELS",
    "NUM_ELEVATIONS",
    "NUM_HEADINGS",
    "NUM_VIEWS",
    "RESNET_FEATURE_SIZE",
    "SINCOS_ACCURATE_RANGE",
    "TSV_FIELDS",
    "VIEW_ANGLE",
    "FeatureError",
    "FeatureTable",
    "MissingFeaturesWarning",
    "allocate_table",
    "angle_features",
    "check_table",
    "concatenate_tables",
    "gather_panorama",
    "gather_view",
    "geometric_features",
    "load_hdf5",
    "load_tsv",
    "load_visibility",
    "panorama_angles",
    "sincos",
    "stack_rows",
    "table_rows",
    "tile_angles",
    "view_index",
]
