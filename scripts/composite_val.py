"""Small objects in clutter: a BOP set's query photos scaled down and pasted on photo mosaics.

Each query image (the whole photo) is scaled by a factor in [--min-scale,
--max-scale] and pasted at a random place on a 2 x 2 mosaic of background
photos (962 x 642 by default); the intrinsics and `bbox_obj` / `bbox_visib`
follow the scale and offset (boxes clipped to the canvas), the poses stay.
The reference split is linked, not copied. A validation stress set for
detection and keypoint localization of small objects (MODEL.md, "Detection
by keypoints"); the backgrounds are BSDS500 (research use only), so the set
is for validation, never for training or for shipping.

    python scripts/composite_val.py SRC_BOP OUT_BOP --backgrounds ../shared/data/backgrounds/bsds500/train
"""

import argparse
import json
import os
import random
import shutil

from PIL import Image


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("src", help="BOP dataset root (its test split is composited)")
    ap.add_argument("out", help="output BOP root")
    ap.add_argument("--backgrounds", required=True, help="folder of background photos")
    ap.add_argument("--split", default="test")
    ap.add_argument("--ref-split", default="train")
    ap.add_argument("--min-scale", type=float, default=0.35)
    ap.add_argument("--max-scale", type=float, default=0.6)
    ap.add_argument("--tile", default="481x321", help="mosaic tile size WxH (the canvas is 2 x 2 tiles)")
    ap.add_argument("--seed", type=int, default=21)
    a = ap.parse_args()

    rng = random.Random(a.seed)
    tw, th = (int(v) for v in a.tile.split("x"))
    cw, ch = 2 * tw, 2 * th
    bgs = sorted(f for f in os.listdir(a.backgrounds) if f.lower().endswith((".jpg", ".png")))
    if len(bgs) < 4:
        raise SystemExit(f"{a.backgrounds}: need at least 4 background photos, found {len(bgs)}")

    if os.path.exists(a.out):
        shutil.rmtree(a.out)
    os.makedirs(a.out)
    for name in ("models", "camera.json"):
        if os.path.exists(os.path.join(a.src, name)):
            os.symlink(os.path.abspath(os.path.join(a.src, name)), os.path.join(a.out, name))
    os.symlink(os.path.abspath(os.path.join(a.src, a.ref_split)), os.path.join(a.out, a.ref_split))

    src_split = os.path.join(a.src, a.split)
    n = 0
    for scene in sorted(os.listdir(src_split)):
        sd, od = os.path.join(src_split, scene), os.path.join(a.out, a.split, scene)
        os.makedirs(os.path.join(od, "rgb"))
        cams = json.load(open(os.path.join(sd, "scene_camera.json")))
        gts = json.load(open(os.path.join(sd, "scene_gt.json")))
        infos = json.load(open(os.path.join(sd, "scene_gt_info.json")))
        rgb = {int(os.path.splitext(f)[0]): f for f in os.listdir(os.path.join(sd, "rgb"))}
        out_cams, out_infos = {}, {}
        for key in sorted(cams, key=int):
            canvas = Image.new("RGB", (cw, ch))
            for j, bg in enumerate(rng.sample(bgs, 4)):
                im = Image.open(os.path.join(a.backgrounds, bg)).convert("RGB")
                if (im.width < im.height) != (tw < th):
                    im = im.rotate(90, expand=True)
                canvas.paste(im.resize((tw, th), Image.BILINEAR), ((j % 2) * tw, (j // 2) * th))
            photo = Image.open(os.path.join(sd, "rgb", rgb[int(key)])).convert("RGB")
            s = rng.uniform(a.min_scale, a.max_scale)
            pw, ph = max(1, round(photo.width * s)), max(1, round(photo.height * s))
            # The scale actually applied per axis, so the intrinsics match the pixels.
            sx, sy = pw / photo.width, ph / photo.height
            ox, oy = rng.randint(0, max(0, cw - pw)), rng.randint(0, max(0, ch - ph))
            canvas.paste(photo.resize((pw, ph), Image.LANCZOS), (ox, oy))
            canvas.save(os.path.join(od, "rgb", f"{int(key):06d}.png"))
            k = cams[key]["cam_K"]
            # Pixel centres: u' + 0.5 = sx (u + 0.5) + ox.
            cams[key]["cam_K"] = [
                k[0] * sx, k[1] * sx, sx * (k[2] + 0.5) - 0.5 + ox,
                k[3] * sy, k[4] * sy, sy * (k[5] + 0.5) - 0.5 + oy,
                k[6], k[7], k[8],
            ]
            out_cams[key] = cams[key]

            def moved(b):
                x0, y0 = b[0] * sx + ox, b[1] * sy + oy
                x1, y1 = x0 + b[2] * sx, y0 + b[3] * sy
                x0, y0, x1, y1 = max(0, x0), max(0, y0), min(cw, x1), min(ch, y1)
                return [round(x0), round(y0), max(0, round(x1 - x0)), max(0, round(y1 - y0))]

            out_infos[key] = [{**i, "bbox_obj": moved(i["bbox_obj"]), "bbox_visib": moved(i["bbox_visib"])} for i in infos[key]]
            n += 1
        json.dump(out_cams, open(os.path.join(od, "scene_camera.json"), "w"), indent=1)
        json.dump({k: gts[k] for k in out_cams}, open(os.path.join(od, "scene_gt.json"), "w"), indent=1)
        json.dump(out_infos, open(os.path.join(od, "scene_gt_info.json"), "w"), indent=1)
    print(f"{n} composites ({cw} x {ch}, scale {a.min_scale}-{a.max_scale}, seed {a.seed}) -> {a.out}")


if __name__ == "__main__":
    main()
