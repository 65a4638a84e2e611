"""Landmark-RxR (He et al., "Landmark-RxR: Solving Vision-and-Language Navigation with
Fine-Grained Alignment Supervision", NeurIPS 2021): `LandmarkRxR_<split>.json`.

A JSON list (optionally gzipped) of RxR guide records (see `lrxr.data.rxr`) that also carry
  - `sub_instructions`: the instruction split into sub-instructions (list of strings);
  - `sub_paths`: one viewpoint-id list per sub-instruction, tiling `path`: consecutive
    sub-paths share their end / start viewpoint and the end of each is a landmark.
Each record is one `Episode` with id `str(instruction_id)` and `source="landmark_rxr"`.
"""

from __future__ import annotations

from lrxr.data.files import iter_json_list
from lrxr.data.rxr import guide_loader

__all__ = ["load_landmark_rxr"]


load_landmark_rxr = guide_loader(
    read=iter_json_list,
    position="index",
    source="landmark_rxr",
    sub_fields=True,
    module=__name__,
    doc="""Loads `LandmarkRxR_<split>.json` into episodes with sub-instructions and sub-paths.

    Args: as `lrxr.data.load_rxr`; `path` is a JSON list, plain or gzipped (see the module
    docstring). The schema above is the documented one: no public source confirms the
    released files' field names, so `fields` maps a documented name to the file's
    (`fields={"sub_paths": "landmark_paths"}`), and a record missing a field names the fields
    it has.

    Returns:
      Episodes in file order (`source="landmark_rxr"`, `kind="complete"`).
    """,
)
