"""Phone-capture augmentation (augment.py): each op does what it says, the
geometric ones keep image, target pointmap and mask together, and off means
exactly the estimator's inputs."""

from pathlib import Path

import numpy as np
import pytest

import augment as A
import train
import train_data as td

DEMO = Path(__file__).resolve().parents[2] / "demo"
cv2 = pytest.importorskip("cv2")


def demo_crop(n=64):
    ov = td.load_bop(DEMO, splits=("train",))[0]
    crop = td.CropBox.from_bbox(ov.bbox[0])
    kc = crop.intrinsics(ov.K[0], n)
    pm, mask = td.cuboid_pointmap(kc, ov.R[0], ov.t[0], ov.centre, ov.size, n)
    return td.crop_image(ov.images[0], crop, n), pm, mask


def only(**kw):
    c = A.AugmentConfig.off()
    for k, v in kw.items():
        setattr(c, k, v)
    return c


def psnr(a, b):
    mse = float(np.mean((a.astype(np.float64) - b.astype(np.float64)) ** 2))
    return 10 * np.log10(255.0 ** 2 / max(mse, 1e-12))


def test_off_is_identity_and_sampler_off_equals_estimator_inputs():
    img, pm, mask = demo_crop()
    i2, p2, m2 = A.augment(img, pm, mask, np.random.default_rng(0), A.AugmentConfig.off())
    assert i2 is img and p2 is pm and m2 is mask
    assert A.AugmentConfig.scaled(0.0) == A.AugmentConfig.off()


def test_each_photometric_op_changes_pixels_but_not_geometry():
    img, pm, mask = demo_crop()
    rng = np.random.default_rng(1)
    for field in ("p_color", "p_blur", "p_noise", "p_jpeg"):
        i2, p2, m2 = A.augment(img, pm, mask, rng, only(**{field: 1.0}))
        assert i2.dtype == np.uint8 and i2.shape == img.shape
        assert p2 is pm and m2 is mask, field
        d = psnr(img, i2)
        print(f"{field}: PSNR {d:.1f} dB")
        # Changed, yet still the same picture (the object stays recognisable).
        assert 12.0 < d < 60.0, (field, d)


def test_blur_kernels_are_normalised_and_sized():
    rng = np.random.default_rng(2)
    c = A.AugmentConfig()
    for _ in range(50):
        k = A.blur_kernel(rng, c)
        assert abs(float(k.sum()) - 1.0) < 1e-5 and (k >= 0).all()
        assert k.shape[0] == k.shape[1] and k.shape[0] <= 2 * int(np.ceil(c.blur_px[1] / 2)) + 1


def test_noise_is_signal_dependent():
    rng = np.random.default_rng(3)
    c = only(p_noise=1.0, read_sigma=(2.0, 2.0), shot=(0.5, 0.5))
    dark = np.full((64, 64, 3), 10, np.uint8)
    bright = np.full((64, 64, 3), 200, np.uint8)
    sd = [float(A.noise(x, rng, c).astype(np.float32).std()) for x in (dark, bright)]
    # sigma = sqrt(2^2 + 0.25 x): 2.5 at 10, 7.3 at 200.
    assert 2.0 < sd[0] < 3.0 and 6.5 < sd[1] < 8.0, sd


def test_distortion_moves_image_pointmap_and_mask_together():
    img, pm, mask = demo_crop()
    mx, my = A.distortion_maps(64, 0.0)
    ii = np.arange(64, dtype=np.float32)
    assert np.abs(mx - ii[None, :]).max() < 1e-4 and np.abs(my - ii[:, None]).max() < 1e-4
    for k1 in (-0.08, 0.08):
        i2, p2, m2 = A.distort(img, pm, mask, k1)
        # The warped mask is the warped image's object: pixels on the proxy in the
        # new mask came from on-proxy pixels, and their target is that pixel's target.
        mx, my = A.distortion_maps(64, k1)
        ys, xs = np.nonzero(m2)
        sx = np.floor(mx[ys, xs] + 0.5).astype(int)
        sy = np.floor(my[ys, xs] + 0.5).astype(int)
        assert mask[sy, sx].all()
        assert np.array_equal(p2[:, ys, xs], pm[:, sy, sx])
        # Barrel (k1 > 0 samples outward) shrinks the object, pincushion grows it.
        assert (m2.sum() < mask.sum()) == (k1 > 0), (k1, m2.sum(), mask.sum())


def test_truncation_cuts_one_side_and_unsupervises_it():
    img, pm, mask = demo_crop()
    rng = np.random.default_rng(4)
    c = only(p_trunc=1.0)
    for _ in range(8):
        i2, p2, m2 = A.augment(img, pm, mask, rng, c)
        assert not (m2 & ~mask).any()
        lost = mask.sum() - m2.sum()
        assert 0.03 * mask.sum() < lost < 0.6 * mask.sum(), lost
        off = ~m2 & mask
        assert (i2[off] == 0).all() and (p2[:, off] == 0).all()


def test_sampler_with_augmentation_and_loose_boxes():
    objs = td.load_bop(DEMO, splits=("train",))
    plain = train.Sampler(objs, 32, seed=0).batch(2, 3, 2, p_copy=1.0, p_near=0.0)
    sm = train.Sampler(objs, 32, seed=0, aug=A.AugmentConfig.scaled(1.0), p_loose=1.0)
    bt = sm.batch(2, 3, 2, p_copy=1.0, p_near=0.0)
    assert all(bt[k].shape == plain[k].shape and bt[k].dtype == plain[k].dtype for k in plain)
    # References keep the estimator's pointmaps (only photometric ops on them).
    ov = objs[0]
    pms = {td.reference_input(ov, v, 32)[1].tobytes() for v in range(len(ov.images))}
    assert bt["r_pm"][0, 0].tobytes() in pms
    assert not np.array_equal(bt["q_img"], plain["q_img"])
