"""calibrate_silhouette.py recovers a known box / cuboid ratio from BOP annotations."""

import json

import numpy as np
import pytest

import calibrate_silhouette as cs


def _write_dataset(root, scale_w, scale_h, border_view=False):
    (root / "models").mkdir(parents=True)
    info = {"1": {"min_x": -40.0, "min_y": -30.0, "min_z": -20.0, "size_x": 80.0, "size_y": 60.0,
                  "size_z": 40.0, "diameter": 108.0}}
    (root / "models" / "models_info.json").write_text(json.dumps(info))
    (root / "camera.json").write_text(json.dumps({"fx": 300.0, "fy": 300.0, "cx": 99.5, "cy": 99.5,
                                                  "width": 200, "height": 200}))
    sd = root / "train" / "000001"
    sd.mkdir(parents=True)
    cams, gts, gt_infos = {}, {}, {}
    k = (300.0, 300.0, 99.5, 99.5)
    mn, size = np.array([-0.04, -0.03, -0.02]), np.array([0.08, 0.06, 0.04])
    for i, (ax, ang, z) in enumerate([(0, 0.3, 0.6), (1, -0.5, 0.5), (2, 1.0, 0.7), (0, 2.0, 0.55)]):
        c, s = np.cos(ang), np.sin(ang)
        R = np.eye(3)
        a, b = [(1, 2), (0, 2), (0, 1)][ax]
        R[a, a], R[a, b], R[b, a], R[b, b] = c, -s, s, c
        t = np.array([0.0, 0.0, z])
        if border_view and i == 3:
            t = np.array([0.25, 0.0, z])  # pushed to the right edge: clipped box, skipped
        x0, y0, x1, y1 = cs.projected_cuboid(k, R, t, mn, size)
        w, h = scale_w * (x1 - x0), scale_h * (y1 - y0)
        cx, cy = 0.5 * (x0 + x1), 0.5 * (y0 + y1)
        bx, by = cx - 0.5 * w, cy - 0.5 * h
        bw, bh = w - 1, h - 1  # bop_toolkit convention: xmax - xmin of pixel indices
        if border_view and i == 3:
            bw = 200 - bx  # reaches the border
        cams[str(i)] = {"cam_K": [300.0, 0, 99.5, 0, 300.0, 99.5, 0, 0, 1]}
        gts[str(i)] = [{"obj_id": 1, "cam_R_m2c": R.ravel().tolist(), "cam_t_m2c": (t * 1000).tolist()}]
        gt_infos[str(i)] = [{"bbox_obj": [bx, by, bw, bh], "visib_fract": 1.0}]
    for name, d in [("scene_camera", cams), ("scene_gt", gts), ("scene_gt_info", gt_infos)]:
        (sd / f"{name}.json").write_text(json.dumps(d))


def test_recovers_the_ratio_of_the_boxes(tmp_path):
    _write_dataset(tmp_path, 0.8, 0.9)
    res = cs.calibrate(tmp_path, "train")
    assert res["views"] == 4
    assert res["median_width"] == pytest.approx(0.8, abs=1e-9)
    assert res["median_height"] == pytest.approx(0.9, abs=1e-9)
    assert res["silhouette_scale"] == pytest.approx(0.85, abs=1e-9)


def test_skips_boxes_clipped_by_the_image_border(tmp_path):
    _write_dataset(tmp_path, 0.7, 0.7, border_view=True)
    res = cs.calibrate(tmp_path, "train")
    assert res["views"] == 3
    assert res["silhouette_scale"] == pytest.approx(0.7, abs=1e-9)


def test_missing_split_names_the_folder(tmp_path):
    _write_dataset(tmp_path, 0.8, 0.8)
    with pytest.raises(SystemExit, match="val"):
        cs.calibrate(tmp_path, "val")
