"""Pose-error metrics (SPEC 8), computed by the Rust crate's functions.

Poses are object-to-camera ``R`` (3x3) and ``t`` (3,), in the model's units
(metres for the project's data); ``points`` are the model's vertices (N x 3).
"""

from __future__ import annotations

from typing import Any, Tuple

from . import _native
from ._convert import as_k, as_points, as_pose


def add(points: Any, R_gt: Any, t_gt: Any, R: Any, t: Any) -> float:
    """ADD: mean distance between each model point under the two poses."""
    (rg, tg), (r, tt) = as_pose(R_gt, t_gt, "ground truth"), as_pose(R, t, "estimate")
    return _native.metric_add(as_points(points, "points"), rg, tg, r, tt)


def add_s(points: Any, R_gt: Any, t_gt: Any, R: Any, t: Any) -> float:
    """ADD-S: mean distance from each ground-truth point to the nearest estimated one (symmetric objects)."""
    (rg, tg), (r, tt) = as_pose(R_gt, t_gt, "ground truth"), as_pose(R, t, "estimate")
    return _native.metric_add_s(as_points(points, "points"), rg, tg, r, tt)


def proj2d(points: Any, K: Any, R_gt: Any, t_gt: Any, R: Any, t: Any) -> float:
    """Proj2D: mean distance between the projected model points, pixels."""
    (rg, tg), (r, tt) = as_pose(R_gt, t_gt, "ground truth"), as_pose(R, t, "estimate")
    return _native.metric_proj2d(as_points(points, "points"), as_k(K, "K"), rg, tg, r, tt)


def re_te(R_gt: Any, t_gt: Any, R: Any, t: Any) -> Tuple[float, float]:
    """(rotation error in degrees, translation error |t - t_gt| in the units of t)."""
    (rg, tg), (r, tt) = as_pose(R_gt, t_gt, "ground truth"), as_pose(R, t, "estimate")
    return _native.metric_re_te(rg, tg, r, tt)
