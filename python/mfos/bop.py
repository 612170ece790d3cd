"""BOP datasets (camera.json, models_info.json, models/*.ply, scene_*.json)
read by the Rust crate's reader, the one the evaluation uses.

    ds = mfos.bop.load("demo")
    for v in ds.views("test", ds.object_ids()[0]):
        image = cv2.imread(v["rgb_path"])   # BGR
        ... v["K"], v["R"], v["t"], v["bbox_obj"]
"""

from __future__ import annotations

import os
from typing import Any, Dict, List, Optional, Union

import numpy as np

from . import _native


class Dataset:
    """An opened BOP dataset root."""

    def __init__(self, root: Union[str, "os.PathLike[str]"]):
        path = os.fspath(root)
        if not os.path.isdir(path):
            raise FileNotFoundError(f"BOP dataset {path}: no such folder")
        self._native = _native.BopReader(path)

    @property
    def root(self) -> str:
        return os.fspath(self._native.root)

    def object_ids(self) -> List[int]:
        """Object ids listed in models/models_info.json."""
        return list(self._native.object_ids())

    def camera(self) -> Optional[Dict[str, Any]]:
        """camera.json (K 3x3, width, height, depth_scale), or None when the dataset has none."""
        return self._native.camera()

    def model_info(self, obj_id: int) -> Dict[str, Any]:
        """diameter, min, size, symmetric and the proxy box (proxy_centre, proxy_size) of an object."""
        return self._native.model_info(int(obj_id))

    def model_vertices(self, obj_id: int) -> np.ndarray:
        """The model's vertices (N x 3 float64, metres)."""
        return self._native.model_vertices(int(obj_id))

    def proxy(self, obj_id: int) -> Dict[str, Any]:
        """The object's proxy box for ``encode_references`` / ``estimate_oracle``."""
        m = self.model_info(obj_id)
        return {"centre": m["proxy_centre"], "size": m["proxy_size"], "kind": "cuboid"}

    def views(self, split: str, obj_id: int) -> List[Dict[str, Any]]:
        """Every annotated instance of ``obj_id`` in ``split``: split, scene_id, im_id, gt_id,
        K (3x3), R (3x3), t (3,), bbox_obj, bbox_visib (x, y, w, h in edge coordinates, the
        estimator's convention: the file's bop_toolkit w and h plus one; or None), rgb_path."""
        return self._native.views(str(split), int(obj_id))

    def __repr__(self) -> str:
        return f"mfos.bop.Dataset({self.root!r}, objects={self.object_ids()})"


def load(root: Union[str, "os.PathLike[str]"]) -> Dataset:
    """Open a BOP dataset root."""
    return Dataset(root)
