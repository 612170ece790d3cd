"""Your own object: a real capture (COLMAP, NeRF ``transforms.json``, LLFF
``poses_bounds.npy``) imported as a reference set by the Rust crate's import
(undistortion, the object's box from masks, sparse points or a given box,
the box figure, optionally a BOP folder for ``evaluate``).

    summary = mfos.capture.import_("captures/beer_can", "out/beer/refset.json", every=4, bop="out/beer/bop")
    print(summary["box"]["size"], summary["mask_iou"])
    refs = est.encode_references("out/beer/refset.json")
"""

from __future__ import annotations

import json
import os
from typing import Any, Dict, Optional, Sequence, Union

from . import _native

PathLike = Union[str, "os.PathLike[str]"]


def import_(folder: PathLike, out: PathLike, *, format: Optional[str] = None, masks: Optional[PathLike] = None,
            no_masks: bool = False, box: Optional[Sequence[float]] = None, max_side: Optional[int] = None,
            every: Optional[int] = None, offset: Optional[int] = None, bop: Optional[PathLike] = None,
            copy_task: Optional[int] = None, scale: float = 1.0, figure: bool = True) -> Dict[str, Any]:
    """Import the capture in ``folder`` into the reference-set JSON ``out`` (the options of
    ``cargo run --example capture -- import``; ``box`` = cx, cy, cz, sx, sy, sz[, rx, ry, rz] in capture
    coordinates, degrees). Returns the summary written to ``<out stem>.capture.json``."""
    folder = os.fspath(folder)
    if not os.path.isdir(folder):
        raise FileNotFoundError(f"capture {folder}: no such folder")
    text = _native.capture_import(
        folder, os.fspath(out), format=format, masks=None if masks is None else os.fspath(masks),
        no_masks=no_masks, object_box=None if box is None else [float(x) for x in box], max_side=max_side,
        every=every, offset=offset, bop=None if bop is None else os.fspath(bop), copy_task=copy_task,
        scale=float(scale), figure=figure)
    return json.loads(text)
