"""Trainer: pose math, loss terms against hand computations, augmentation consistency, evaluator, ONNX, smoke."""

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from bop_fixture import make_dataset  # noqa: E402
from scipy.spatial.transform import Rotation  # noqa: E402

from bop.raster import render_depth  # noqa: E402
from trainer.augment import (  # noqa: E402
    AugmentCfg,
    augment_affine,
    augment_pose,
    warp,
)
from trainer.data import PoseDataset, letterbox, list_images, to_input  # noqa: E402
from trainer.evaluate import evaluate, read_predictions_csv, write_predictions_csv  # noqa: E402
from trainer.geometry import align_about_z, matrix_to_rot6d, rot6d_to_matrix, rot_z  # noqa: E402
from trainer.loss import LossWeights, ObjectTensors, PosePrediction, PoseTruth, pose_terms  # noqa: E402
from trainer.model import PoseNet  # noqa: E402
from trainer.postprocess import nms  # noqa: E402


@pytest.fixture(scope="module")
def ds(tmp_path_factory):
    return make_dataset(tmp_path_factory.mktemp("bop") / "ds")


def test_rot6d_round_trip():
    R = torch.from_numpy(Rotation.random(50, random_state=1).as_matrix()).float()
    assert torch.allclose(rot6d_to_matrix(matrix_to_rot6d(R)), R, atol=1e-6)
    # Gram-Schmidt makes any 6-vector a rotation
    M = rot6d_to_matrix(torch.randn(20, 6))
    assert torch.allclose(M.transpose(1, 2) @ M, torch.eye(3).expand(20, 3, 3), atol=1e-5)
    assert torch.allclose(torch.det(M), torch.ones(20), atol=1e-5)


def test_align_about_z_recovers_the_symmetric_equivalent():
    R = torch.from_numpy(Rotation.random(10, random_state=2).as_matrix()).float()
    a = torch.linspace(-3, 3, 10)
    Rp = R @ rot_z(a)
    assert torch.allclose(align_about_z(R, Rp), Rp, atol=1e-5)


def _pose_case(dt=(3.0, 0.0, 0.0), rot_deg=0.0, sym=False, symmetric_rot=False, **kw):
    P = torch.tensor([[[10.0, 0, 0], [-10.0, 0, 0], [0, 10.0, 0], [0, -10.0, 0]]])
    R_gt = torch.eye(3)[None]
    t_gt = torch.tensor([[0.0, 0.0, 400.0]])
    Rp = R_gt @ rot_z(torch.tensor([np.deg2rad(rot_deg)], dtype=torch.float32))
    tp = t_gt + torch.tensor([dt])
    uv_gt = torch.tensor([[100.0, 100.0]])
    uvp = uv_gt + torch.tensor([[3.0, 4.0]])
    box = torch.tensor([[80.0, 80.0, 120.0, 130.0]])  # area 2000
    w = LossWeights(symmetric_rot=symmetric_rot, **kw)
    return pose_terms(
        PosePrediction(Rp, tp, uvp),
        PoseTruth(R_gt, t_gt, uv_gt, box),
        ObjectTensors(P, torch.tensor([20.0]), torch.tensor([sym])),
        w,
    )


def test_log_depth_loss_keeps_a_gradient_on_a_collapsed_depth_output():
    from trainer.model import F_REF, decode

    # log form: |ln tz^ - ln tz| tz / diameter, equal to |dz| / diameter to first order
    lg = float(_pose_case(dt=(0, 0, 8.0), depth_space="log", depth_norm="diameter")["ard"])
    assert lg == pytest.approx(abs(np.log(408.0 / 400.0)) * 400.0 / 20.0, rel=1e-5)
    assert lg == pytest.approx(8.0 / 20.0, rel=0.02)
    with pytest.raises(ValueError, match="depth_space"):
        LossWeights(depth_space="cubic")
    # one anchor, one class, through compute_loss: its predicted box is the ground truth's, so SimOTA makes it
    # the positive; its depth output (ln tz) sits far below the decoder's bound of -10: tz ~ 0
    from trainer_cases import one_anchor_case

    from trainer.loss import LossBatch, compute_loss

    K, tg, P = one_anchor_case()
    grads = {}
    for space in ("linear", "log"):
        raw = torch.zeros(1, 1, 15)  # box 4, obj 1, cls 1, rot6d 6, uv 2, depth 1
        raw[0, 0, :2] = 0.5
        raw[0, 0, 6:12] = torch.tensor([1.0, 0, 0, 0, 1.0, 0])
        raw[0, 0, 12:14] = 0.5
        raw[0, 0, 14] = -20.0
        raw.requires_grad_(True)
        _, _, _, _, t, _ = decode(raw, torch.zeros(1, 2), torch.ones(1), K, 1)
        assert float(t[0, 0, 2].detach()) == pytest.approx(
            np.exp(-10.0) * 300.0 / F_REF, rel=1e-4
        )  # forward bounded
        w = LossWeights(
            depth_space=space, depth_norm="diameter", obj=0, cls=0, iou=0, add=1, rot=0, axis=0, oks=0, ard=1
        )
        total, parts = compute_loss(
            raw,
            torch.zeros(1, 2),
            torch.ones(1),
            LossBatch(K, tg, torch.ones(1, 1, dtype=torch.bool)),
            ObjectTensors(P, torch.tensor([20.0]), torch.tensor([False])),
            1,
            w,
        )
        assert parts["n_pos"] == 1
        total.backward()
        grads[space] = float(raw.grad[0, 0, 14])
    assert (
        abs(grads["linear"]) < 1e-6
    )  # neither ADD nor |dz| moves a collapsed depth: the anchor never recovers
    assert grads["log"] == pytest.approx(
        -400.0 / 20.0, rel=1e-4
    )  # the log term pulls ln tz up at full strength


def test_loss_terms_match_hand_computation():
    # the reference's terms (edgeai-yolox): depth in diameters, linear, centre OKS sigma 0.026
    t = _pose_case(dt=(3.0, 0.0, 8.0), depth_space="linear", depth_norm="diameter", oks_sigma=0.026)
    assert float(t["add"]) == pytest.approx(np.sqrt(9 + 64) / 20.0, rel=1e-5)  # every point moves by |dt|
    assert float(t["ard"]) == pytest.approx(8.0 / 20.0, rel=1e-5)  # depth error in diameters (reference)
    assert float(t["oks"]) == pytest.approx(
        1 - np.exp(-25.0 / (2000 * 4 * 0.026**2)), rel=1e-5
    )  # sigma 0.026
    assert float(t["rot"]) == pytest.approx(0.0, abs=1e-7)
    assert float(_pose_case(dt=(0, 0, 8.0), depth_norm="z", depth_space="linear")["ard"]) == pytest.approx(
        8.0 / 400.0, rel=1e-5
    )
    # a 90 deg turn about z: ADD counts it, ADD-S on these four points does not; rot6d L1 by hand
    t = _pose_case(dt=(0, 0, 0), rot_deg=90)
    assert float(t["add"]) == pytest.approx(np.sqrt(200) / 20.0, rel=1e-5)
    # rot6d columns: (0,1,0) vs (1,0,0) and (-1,0,0) vs (0,1,0): |diffs| sum to 4 (summed, as the reference)
    assert float(t["rot"]) == pytest.approx(4.0, rel=1e-5)
    assert float(_pose_case(dt=(0, 0, 0), rot_deg=90, rot_reduction="mean")["rot"]) == pytest.approx(
        4 / 6, rel=1e-5
    )
    assert float(t["axis"]) == pytest.approx(0.0, abs=1e-6)  # a turn about z keeps the axis
    t = _pose_case(dt=(0, 0, 0), rot_deg=90, sym=True, symmetric_rot=True)
    assert float(t["add"]) == pytest.approx(0.0, abs=1e-6)
    assert float(t["rot"]) == pytest.approx(0.0, abs=1e-6)  # symmetry-aware target does not fight ADD-S
    # an object NOT declared symmetric keeps the full target even with symmetric_rot on: its spin is learned
    t = _pose_case(dt=(0, 0, 0), rot_deg=90, sym=False, symmetric_rot=True)
    assert float(t["rot"]) == pytest.approx(4.0, rel=1e-5)


def test_default_loss_is_the_recipe_of_the_overfit_bar():
    """The defaults: depth relative to depth in log depth (|ln tz^ - ln tz| tz / tz = |dz| / z to first order),
    centre OKS with sigma 0.05; against the same case by hand."""
    w = LossWeights()
    assert (w.depth_norm, w.depth_space, w.oks_sigma) == ("z", "log", 0.05)
    t = _pose_case(dt=(0, 0, 8.0))
    assert float(t["ard"]) == pytest.approx(np.log(408.0 / 400.0), rel=1e-5)  # |ln(408/400)| 400 / 400
    assert float(t["oks"]) == pytest.approx(1 - np.exp(-25.0 / (2000 * 4 * 0.05**2)), rel=1e-5)
    assert float(t["ard"]) != pytest.approx(8.0 / 20.0, rel=0.05)  # not the diameter form (negative control)
    assert w.centre == 5.0 and float(t["centre"]) == pytest.approx((3 + 4) / 8.0, rel=1e-6)  # L1, stride 8


def test_centre_l1_is_in_stride_units_and_pulls_where_the_oks_has_let_go():
    """The centre L1 (default weight 5): |du| + |dv| over the anchor's stride; 5 px from the centre of a 15 px box
    the OKS's gradient is all but gone (the 20-image overfit left centres 3-10 px off), the L1's is the same as
    at 1 px."""
    uv_gt = torch.tensor([[50.0, 50.0]])
    box = torch.tensor([[42.5, 42.5, 57.5, 57.5]])  # 15 px
    P = torch.zeros(1, 1, 3)
    R, t = torch.eye(3)[None], torch.tensor([[0.0, 0.0, 300.0]])
    w = LossWeights()

    def grads(off, stride):
        uvp = (uv_gt + torch.tensor([[off, 0.0]])).requires_grad_(True)
        out = pose_terms(PosePrediction(R, t, uvp, stride=torch.tensor([stride])), PoseTruth(R, t, uv_gt, box),
                         ObjectTensors(P, torch.tensor([40.0]), torch.tensor([False])), w)  # fmt: skip
        g_oks = torch.autograd.grad(out["oks"].sum(), uvp, retain_graph=True)[0][0, 0]
        g_l1 = torch.autograd.grad(out["centre"].sum(), uvp)[0][0, 0]
        return float(out["centre"].detach()), float(g_oks), float(g_l1)

    c1, oks_near, l1_near = grads(1.0, 8.0)
    c5, oks_far, l1_far = grads(5.0, 8.0)
    assert c1 == pytest.approx(1 / 8) and c5 == pytest.approx(5 / 8)
    assert grads(5.0, 16.0)[0] == pytest.approx(5 / 16)  # the unit is the anchor's own stride
    assert l1_far == pytest.approx(l1_near) == pytest.approx(1 / 8)
    assert oks_far < 0.02 * oks_near  # the OKS's pull 5 px out is under 2 % of its pull at 1 px


def test_axis_term_penalises_a_flipped_axis():
    P = torch.tensor([[[10.0, 0, 0], [0, 0, 10.0]]])
    R_gt = torch.eye(3)[None]
    flip = torch.tensor([[[1.0, 0, 0], [0, -1.0, 0], [0, 0, -1.0]]])  # 180 deg about x: z -> -z
    t = torch.tensor([[0.0, 0, 400.0]])
    uv = torch.tensor([[10.0, 10.0]])
    box = torch.tensor([[0.0, 0.0, 20.0, 20.0]])
    out = pose_terms(
        PosePrediction(flip, t, uv),
        PoseTruth(R_gt, t, uv, box),
        ObjectTensors(P, torch.tensor([20.0]), torch.tensor([True])),
        LossWeights(symmetric_rot=True),
    )
    assert float(out["axis"]) == pytest.approx(2.0, rel=1e-6)  # |(0,0,-1) - (0,0,1)|_1


def test_allocentric_round_trip():
    from trainer.geometry import ray_rotation

    d = torch.nn.functional.normalize(torch.tensor([[0.3, -0.2, 1.0], [0.0, 0.0, 1.0]]), dim=-1)
    Q = ray_rotation(d)
    assert torch.allclose(Q @ torch.tensor([0.0, 0, 1]), d, atol=1e-6)
    assert torch.allclose(Q.transpose(1, 2) @ Q, torch.eye(3).expand(2, 3, 3), atol=1e-6)
    assert torch.allclose(torch.det(Q), torch.ones(2), atol=1e-6)


def test_augmented_pose_projects_onto_augmented_mask(ds):
    """The warped mask is covered by the model rendered at the augmented pose."""
    import imageio.v3 as iio
    from bop_fixture import models

    recs = list_images(ds, "train_pbr")
    ms = models()
    rng = np.random.default_rng(0)
    checked = 0
    for r in recs:
        img = iio.imread(r["path"])
        for inst in r["instances"]:
            mask = iio.imread(ds / "train_pbr/000000/mask" / f"{r['im_id']:06d}_{inst['gt_idx']:06d}.png")
            if mask.sum() < 255 * 200:
                continue
            _, K, _ = letterbox(img, r["K"], (128, 96))
            m = ms[inst["obj_id"]]
            verts = np.asarray(m.vertices)
            for _ in range(3):
                theta = rng.uniform(-10, 10)
                a = {
                    "theta": np.deg2rad(theta),
                    "scale": rng.uniform(0.9, 1.1),
                    "shift": rng.uniform(-0.1, 0.1, 2) * [128, 96],
                    "hsv": np.array([0, 1, 1.0]),
                }
                m2 = warp(mask, augment_affine(K, a), fill=0, nearest=True) > 127
                R2, t2 = augment_pose(inst["R"], inst["t"], K, a)
                assert np.isclose(np.linalg.det(R2), 1.0) and np.allclose(R2.T @ R2, np.eye(3), atol=1e-9)
                proj = render_depth(verts, m.faces, R2, t2, K, 128, 96) > 0
                iou = (proj & m2).sum() / (proj | m2).sum()
                assert iou > 0.9, (r["im_id"], inst["gt_idx"], a, iou)
                checked += 1
    assert checked >= 6


def test_a_removed_augment_key_is_refused_by_name(tmp_path):
    """augment.flip (a mirror flip; it made held-out recall worse) was removed: a config that sets it fails with
    a message naming the key and the reason, where an unknown key of the same place is only "not permitted"."""
    from common.errors import UserError
    from trainer.config import load_train_config

    p = tmp_path / "old.yaml"
    p.write_text("augment: {enabled: true, flip: 0.5}\n")
    with pytest.raises(UserError, match=r"old.yaml: augment.flip: this key was removed \(the mirror flip"):
        load_train_config(p)
    p.write_text("augment: {enabled: true, flop: 0.5}\n")
    with pytest.raises(UserError, match="augment.flop: Extra inputs are not permitted"):
        load_train_config(p)


def test_color_jitter_is_hue_rotation_saturation_and_value():
    """Against per-pixel arithmetic: saturation pulls each pixel towards its channel mean, value scales, and a
    hue step of 1/3 turns pure red into pure green and green into blue (a 120 deg turn about the grey axis)."""
    from trainer.augment import color_jitter

    rng = np.random.default_rng(0)
    img = rng.integers(0, 256, (7, 5, 3), dtype=np.uint8)
    x = img.astype(float)
    g = x.mean(-1, keepdims=True)
    for s, v in [(1.0, 1.0), (0.5, 1.0), (1.4, 0.8), (0.0, 1.2)]:
        want = np.clip((g + (x - g) * s) * v, 0, 255)
        got = color_jitter(img, np.array([0.0, s, v]))
        assert got.dtype == np.uint8 and got.shape == img.shape
        assert np.abs(got.astype(float) - want).max() <= 1.0  # the cast truncates
    assert np.array_equal(color_jitter(img, np.array([0.0, 1.0, 1.0])), img)  # the identity is exact
    rgb = np.array([[[200, 0, 0], [0, 200, 0], [90, 90, 90]]], np.uint8)
    turned = color_jitter(rgb, np.array([1 / 3, 1.0, 1.0])).astype(int)
    assert np.abs(turned - [[[0, 200, 0], [0, 0, 200], [90, 90, 90]]]).max() <= 1


def test_dataset_samples_and_targets(ds):
    recs = list_images(ds, "train_pbr")
    d = PoseDataset(recs, (128, 96), augment=AugmentCfg())
    img, K, tg = d[0]
    # uint8 (3, H, W) out of the loader (a quarter of float32's bytes through the workers and to the device),
    # the letterboxed image's pixels in channel-first order; to_input scales a batch to [0, 1] on its device
    assert img.shape == (3, 96, 128) and img.dtype == torch.uint8 and img.is_contiguous()
    raw = d.load(0, np.random.default_rng([d.seed, d.epoch, 0]))[0]
    assert np.array_equal(img.numpy(), raw.transpose(2, 0, 1))
    x = to_input(img[None])
    assert x.dtype == torch.float32 and torch.equal(x[0], img.float() / 255.0)
    assert to_input(x) is x  # a float batch passes as it is
    assert tg.shape[1] == 20 and len(tg) >= 1
    R = tg[0, 5:14].reshape(3, 3).numpy()
    assert np.allclose(R.T @ R, np.eye(3), atol=1e-5)


def test_evaluator_exact_and_perturbed(ds, tmp_path):
    recs = list_images(ds, "train_pbr")
    exact, pert = [], []
    dR = Rotation.from_euler("x", 5, degrees=True).as_matrix()
    for r in recs:
        for g in r["instances"]:
            base = {
                "scene_id": r["scene_id"],
                "im_id": r["im_id"],
                "obj_id": g["obj_id"],
                "score": 0.9,
                "time": 0.01,
            }
            exact.append(base | {"R": g["R"], "t": g["t"]})
            pert.append(base | {"R": g["R"] @ dR, "t": g["t"] + np.array([3.0, 0, 0])})
    res = evaluate(ds, "train_pbr", exact)
    assert res["adds_recall"] == [1.0] * 5
    assert res["rotation_error_deg_mean"] == pytest.approx(0.0, abs=1e-4)
    assert res["translation_error_mm_mean"] == pytest.approx(0.0, abs=1e-6)
    assert res["detection_precision"] == res["detection_recall"] == 1.0
    write_predictions_csv(tmp_path / "p.csv", pert)
    res = evaluate(ds, "train_pbr", read_predictions_csv(tmp_path / "p.csv"))
    assert res["rotation_error_deg_mean"] == pytest.approx(5.0, abs=1e-3)
    assert res["translation_error_mm_mean"] == pytest.approx(3.0, abs=1e-3)
    assert res["matched"] == res["ground_truths"]


def test_bad_predictions_csv(tmp_path):
    from common.errors import UserError

    (tmp_path / "bad.csv").write_text("scene_id,im_id\n0,0\n")
    with pytest.raises(UserError, match="bad.csv: line 1: needs 7 comma-separated fields"):
        read_predictions_csv(tmp_path / "bad.csv")


def test_nms_keeps_touching_neighbours():
    boxes = np.array([[0, 0, 10, 10], [7, 0, 17, 10], [0.5, 0, 10.5, 10]], float)  # IoU 0.18 and 0.9
    keep = nms(boxes, np.array([0.9, 0.8, 0.7]), 0.65)
    assert list(keep) == [0, 1]


def test_onnx_parity_with_intrinsics_as_input(tmp_path):
    pytest.importorskip("onnxruntime")
    import onnxruntime as ort

    from trainer.infer import Deployable, export_onnx

    torch.manual_seed(0)
    net = PoseNet("nano").eval()
    p = export_onnx(net, tmp_path / "m.onnx", (128, 96))
    img = torch.rand(1, 3, 96, 128)
    K = torch.tensor([[[150.0, 0, 60.0], [0, 151.0, 45.0], [0, 0, 1]]])  # not the export-time K
    with torch.no_grad():
        want = [x.numpy() for x in Deployable(net)(img, K)]
    got = ort.InferenceSession(str(p), providers=["CPUExecutionProvider"]).run(
        None, {"image": img.numpy(), "K": K.numpy()}
    )
    for w, g in zip(want, got, strict=True):
        assert np.allclose(w, g, rtol=1e-3, atol=1e-3)
    K2 = K.clone()
    K2[0, 0, 0] *= 2.0  # depth is predicted focal-normalised: doubling fx doubles tz in the same graph
    got2 = ort.InferenceSession(str(p), providers=["CPUExecutionProvider"]).run(
        None, {"image": img.numpy(), "K": K2.numpy()}
    )
    assert np.allclose(got2[4][..., 2], 2.0 * got[4][..., 2], rtol=1e-4)
