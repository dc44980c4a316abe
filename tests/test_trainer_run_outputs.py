"""What a training run leaves and does: the CI-sized overfit test, resume, best.pt, args.yaml/results.csv,
predict on a folder of images with a K file, ONNX metadata, per-object vs class-agnostic matching."""

import csv
import json
import os
import shutil

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from bop_fixture import make_dataset  # noqa: E402

from trainer.config import TrainCfg  # noqa: E402
from trainer.train import train  # noqa: E402

SIZE = (96, 64)


@pytest.fixture(scope="module")
def ds(tmp_path_factory):
    return make_dataset(tmp_path_factory.mktemp("habits") / "ds")


def _cfg(**kw):
    base = dict(
        model="nano",
        input_size=SIZE,
        epochs=40,
        batch_size=2,
        base_lr=0.16,
        warmup_epochs=20,
        ema=True,
        num_workers=0,
        augment={"enabled": False},
        threads=1,
        points=64,
    )
    return TrainCfg(**(base | kw))


def _curve(run):
    with open(run / "loss_curve.csv", newline="") as f:
        return list(csv.DictReader(f))


@pytest.mark.slow
def test_overfit_rotation_beats_the_constant_baseline(ds, tmp_path):
    """150 steps on the two-image fixture (a sphere declared symmetric, a box that is not): the
    rotation loss of the trained network falls clearly below the rotation loss of the best constant
    rotation, both computed with the same loss function on the same images and the same SimOTA positives."""
    from trainer.checkpoint import load_checkpoint
    from trainer.data import PoseDataset, collate, list_images, model_points, symmetry_axes, to_input
    from trainer.geometry import matrix_to_rot6d
    from trainer.loss import LossBatch, ObjectTensors, compute_loss

    run = tmp_path / "run"
    cfg = _cfg(epochs=150, ema=False)  # the trained loss is ~0.13 of the baseline at 150 steps, ~0.06 at 300
    train(ds, run, cfg, log=lambda *_: None)
    model, ck = load_checkpoint(run / "last.pt")
    model.train()  # batch statistics, as in training
    obj_ids = ck["obj_ids"]
    recs = list_images(ds, "train_pbr")
    d = PoseDataset(recs, SIZE, obj_ids)
    imgs, Ks, tg, valid = collate([d[k] for k in range(len(d))])
    imgs = to_input(imgs)
    pts, diam, sym = (torch.from_numpy(x) for x in model_points(ds, obj_ids, cfg.points))
    axes = torch.from_numpy(symmetry_axes(ds, obj_ids))
    nc = len(obj_ids)

    def rot_loss(raw):
        batch, objects = LossBatch(Ks, tg, valid), ObjectTensors(pts, diam, sym, axes)
        return compute_loss(raw, grid, stride, batch, objects, nc, cfg.weights())[1]["rot"]

    with torch.no_grad():
        raw, grid, stride = model(imgs)
        trained = rot_loss(raw)
        # constant predictions: every ground truth's rot6d and the component-wise median (the L1 optimum is
        # a weighted component-wise median of the targets)
        R = tg[valid][:, 5:14].reshape(-1, 3, 3)
        cands = list(matrix_to_rot6d(R)) + [matrix_to_rot6d(R).median(0).values]
        base = []
        for c in cands:
            r2 = raw.clone()
            r2[..., 5 + nc : 11 + nc] = c
            base.append(rot_loss(r2))
    baseline = min(base)
    assert trained < 0.5 * baseline, (trained, baseline)
    rows = _curve(run)
    assert np.mean([float(r["rot"]) for r in rows[:10]]) > baseline  # it started above the baseline


def test_loss_curve_logs_the_gradient_norm_before_clipping(ds, tmp_path):
    """grad_norm is the total norm before clipping (how often would grad_clip bite?): the same first step
    logs the same norm with and without a clip, and a tiny clip limits the update, not the logged value."""
    runs = {}
    for name, clip in (("free", 0.0), ("clip", 1e-3)):
        train(ds, tmp_path / name, _cfg(epochs=3, ema=False, grad_clip=clip), log=lambda *_: None)
        runs[name] = _curve(tmp_path / name)
    g_free = [float(r["grad_norm"]) for r in runs["free"]]
    g_clip = [float(r["grad_norm"]) for r in runs["clip"]]
    assert all(np.isfinite(g_free)) and min(g_free) > 1e-3
    assert g_clip[0] == pytest.approx(g_free[0], rel=1e-4)  # same weights, same batch: same norm
    # later steps differ: with the clip the weights moved by far less
    assert float(runs["clip"][-1]["loss"]) != pytest.approx(float(runs["free"][-1]["loss"]), rel=1e-4)


@pytest.mark.slow
def test_resume_reproduces_an_uninterrupted_run(ds, tmp_path):
    from trainer.train import Trainer

    full, cut = tmp_path / "full", tmp_path / "cut"
    s_full = train(ds, full, _cfg(), log=lambda *_: None)
    real = Trainer.before_iter

    def stop(self):  # Ctrl-C in the 21st step (epoch 20), after the checkpoint of epoch 19
        if self.step == 20:
            raise KeyboardInterrupt
        real(self)

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(Trainer, "before_iter", stop)
        with pytest.raises(KeyboardInterrupt):
            train(ds, cut, _cfg(save_every_s=0.0), log=lambda *_: None)  # last.pt after every epoch
    ck = torch.load(cut / "last.pt", weights_only=True)
    assert ck["epoch"] == 19 and ck["step"] == 20 and "optimizer" in ck and ck["ema_updates"] == 20
    s_cut = train(ds, cut, _cfg(), log=lambda *_: None, resume=True)
    a, b = _curve(full), _curve(cut)
    # the summary of the resumed run is the whole run's: its first loss is step 0's, not the resume point's
    assert s_cut["first_loss"] == pytest.approx(s_full["first_loss"], rel=1e-3)
    assert s_cut["first_loss"] == pytest.approx(np.mean([float(r["loss"]) for r in b[:10]]), rel=1e-6)
    resumed_part = np.mean([float(r["loss"]) for r in b[20:30]])  # the first steps after the resume point
    assert s_cut["first_loss"] != pytest.approx(resumed_part, rel=1e-3)
    assert json.loads((cut / "train_summary.json").read_text())["first_loss"] == s_cut["first_loss"]
    assert [int(r["step"]) for r in b] == list(range(40))
    la, lb = np.array([float(r["loss"]) for r in a]), np.array([float(r["loss"]) for r in b])
    assert np.allclose(la, lb, rtol=1e-3, atol=1e-4), np.abs(la - lb).max()
    assert np.allclose([float(r["lr"]) for r in a], [float(r["lr"]) for r in b])
    ea = torch.load(full / "last.pt", weights_only=True)["model"]
    eb = torch.load(cut / "last.pt", weights_only=True)["model"]
    assert max(float((ea[k].float() - eb[k].float()).abs().max()) for k in ea) < 1e-3  # EMA weights too


def test_validation_writes_best_by_adds(ds, tmp_path):
    import yaml

    run = tmp_path / "run"
    train(ds, run, _cfg(epochs=6, val_every=2), log=lambda *_: None, val_dataset=ds, val_split="train_pbr")
    with open(run / "results.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert [int(r["epoch"]) for r in rows] == list(range(6))
    val = [(int(r["epoch"]), float(r["val_adds_0.1"])) for r in rows if r["val_adds_0.1"]]
    assert [e for e, _ in val] == [1, 3, 5]
    best_epoch, best = max(val, key=lambda x: (x[1], -x[0]))
    ck = torch.load(run / "best.pt", weights_only=True)
    assert ck["best"] == pytest.approx(best) and ck["epoch"] == best_epoch
    args = yaml.safe_load((run / "args.yaml").read_text())
    assert args["config"]["val_every"] == 2 and args["val_split"] == "train_pbr"


def test_predict_folder_with_K_file_draws_detections(ds, tmp_path):
    import imageio.v3 as iio

    from trainer.checkpoint import save_checkpoint
    from trainer.cli import main
    from trainer.model import PoseNet

    cfg = _cfg()
    torch.manual_seed(0)
    info = json.loads((ds / "models/models_info.json").read_text())
    save_checkpoint(tmp_path / "w.pt", PoseNet("nano", 2), cfg, [1, 2], 0, 0, models_info=info)
    src = tmp_path / "imgs"
    shutil.copytree(ds / "train_pbr/000000/rgb", src)
    cam = json.loads((ds / "train_pbr/000000/scene_camera.json").read_text())["0"]
    (tmp_path / "K.json").write_text(json.dumps({"cam_K": cam["cam_K"]}))
    out = tmp_path / "pred"
    rc = main(
        [
            "predict",
            "--source",
            str(src),
            "--K",
            str(tmp_path / "K.json"),
            "--weights",
            str(tmp_path / "w.pt"),
            "--out",
            str(out),
            "--conf",
            "0",
        ]
    )
    assert rc == 0
    rows = list(csv.DictReader(open(out / "predictions.csv")))
    assert {r["image"] for r in rows} == {"000000.png", "000001.png"}
    assert {int(r["obj_id"]) for r in rows} <= {1, 2}
    for name in ("000000", "000001"):
        drawn = iio.imread(out / f"{name}_pred.png")
        orig = iio.imread(src / f"{name}.png")
        assert drawn.shape == orig.shape and (drawn != orig).any()


def test_threads_flag_of_predict_and_evaluate(ds, tmp_path, capsys):
    """--threads N sets torch's CPU threads (on a shared machine torch's default of one per core can be 100x
    slower); a negative count is an error naming the flag, before anything is read or written."""
    from trainer.checkpoint import save_checkpoint
    from trainer.cli import main
    from trainer.model import PoseNet

    save_checkpoint(tmp_path / "w.pt", PoseNet("nano", 2), _cfg(), [1, 2], 0, 0)
    before = torch.get_num_threads()
    n = str(before + 1)  # a count torch is not already at
    try:
        out = tmp_path / "p.csv"
        assert (
            main(
                [
                    "predict",
                    "--dataset",
                    str(ds),
                    "--split",
                    "train_pbr",
                    "--weights",
                    str(tmp_path / "w.pt"),
                    "--out",
                    str(out),
                    "--threads",
                    n,
                ]
            )
            == 0
        )
        assert torch.get_num_threads() == before + 1 and out.is_file()
        torch.set_num_threads(before)
        assert (
            main(
                [
                    "evaluate",
                    "--dataset",
                    str(ds),
                    "--split",
                    "train_pbr",
                    "--predictions",
                    str(out),
                    "--threads",
                    n,
                ]
            )
            == 0
        )
        assert torch.get_num_threads() == before + 1
        torch.set_num_threads(before)
        capsys.readouterr()
        bad = tmp_path / "bad.csv"
        assert (
            main(
                [
                    "predict",
                    "--dataset",
                    str(ds),
                    "--split",
                    "train_pbr",
                    "--weights",
                    str(tmp_path / "w.pt"),
                    "--out",
                    str(bad),
                    "--threads",
                    "-1",
                ]
            )
            == 2
        )
        assert "--threads must be >= 0" in capsys.readouterr().err and not bad.exists()
        assert torch.get_num_threads() == before
    finally:
        torch.set_num_threads(before)


def test_train_threads_flag_overrides_the_config(tmp_path):
    from trainer.config import load_train_config

    cfgf = tmp_path / "c.yaml"
    cfgf.write_text("threads: 2\n")
    assert load_train_config(cfgf, {"threads": 1}).threads == 1
    assert load_train_config(cfgf, {"threads": None}).threads == 2
    from common.errors import UserError

    with pytest.raises(UserError, match="threads"):
        load_train_config(cfgf, {"threads": -1})


def test_onnx_metadata(tmp_path):
    pytest.importorskip("onnxruntime")
    import onnx

    from trainer.checkpoint import save_checkpoint
    from trainer.cli import main
    from trainer.model import PoseNet

    save_checkpoint(tmp_path / "w.pt", PoseNet("nano", 2), _cfg(), [3, 7], 0, 0)
    assert main(["export-onnx", "--weights", str(tmp_path / "w.pt"), "--out", str(tmp_path / "m.onnx")]) == 0
    meta = {p.key: p.value for p in onnx.load(str(tmp_path / "m.onnx")).metadata_props}
    assert json.loads(meta["input_size"]) == list(SIZE)
    assert json.loads(meta["class_names"]) == ["obj_000003", "obj_000007"]
    assert json.loads(meta["obj_ids"]) == [3, 7]
    assert "principal point" in meta["K_convention"]
    assert "box_depth_mm" not in meta  # the box-relative depth option was removed: nothing to tell a runtime


def test_cli_help_shows_defaults_on_every_flag(capsys):
    from trainer.cli import build_parser

    ap = build_parser()
    for name, sp in ap._subparsers._group_actions[0].choices.items():
        for act in sp._actions:
            if act.dest == "help":
                continue
            assert act.help, f"{name} {act.option_strings} has no help text"
    sub = ap._subparsers._group_actions[0].choices
    for name, sp in sub.items():
        text = sp.format_help()
        assert "(default: None)" not in text, name  # "None" tells a user nothing
        assert "(default: all) (default" not in text, name  # a default the help names is not shown twice
    assert (
        "(default: train_pbr)" in sub["train"].format_help()
        and "(default: 0.25)" in sub["evaluate"].format_help()
    )
    assert sub["predict"].get_default("split") == sub["evaluate"].get_default("split")


# ---- evaluation: per-object (bop_toolkit) vs class-agnostic matching on a two-object case ----


def test_per_object_and_class_agnostic_matching_differ(ds):
    """Image 0 has a sphere (obj 1) and a box (obj 2). One estimate labelled obj 1 sits exactly on the box:
    per-object matching (bop_toolkit) may only pair it with the sphere (far: no hit), class-agnostic matching
    pairs it with the box (a hit). A second, lower-scored estimate on the sphere labelled obj 1 is then cut by
    the BOP19 inst_count rule per object (one sphere -> only the best obj-1 estimate counts)."""
    from trainer.data import list_images
    from trainer.evaluate import evaluate

    recs = [r for r in list_images(ds, "train_pbr") if r["im_id"] == 0]
    g = {x["obj_id"]: x for x in recs[0]["instances"]}
    preds = [
        {"scene_id": 0, "im_id": 0, "obj_id": 1, "score": 0.9, "R": g[2]["R"], "t": g[2]["t"], "time": 0.1},
        {"scene_id": 0, "im_id": 0, "obj_id": 1, "score": 0.5, "R": g[1]["R"], "t": g[1]["t"], "time": 0.1},
    ]
    res = evaluate(ds, "train_pbr", preds, scenes=[0])
    n = res["ground_truths"]
    po, ca = res["modes"]["per_object"], res["modes"]["class_agnostic"]
    assert res["matching"] == "per_object" and n >= 2
    # per object: the obj-1 estimate with the top score is on the box -> no sphere hit, box has no obj-2 estimate
    assert po["adds_recall"][0] == 0.0 and po["estimates_considered"] == 1
    assert po["adds_recall"][4] <= 1 / n  # at most the wrong pairing with the sphere, loosely
    # class-agnostic: the top estimate matches the box and the second the sphere (image 0 has 2 targets)
    assert ca["adds_recall"][0] == pytest.approx(2 / n) and ca["matched"] == 2
    assert ca["errors_matched"]["rotation_error_deg_mean"] == pytest.approx(0.0, abs=1e-3)
    res2 = evaluate(ds, "train_pbr", preds, scenes=[0], class_agnostic=True)
    assert res2["matching"] == "class_agnostic" and res2["adds_recall"] == ca["adds_recall"]


def test_greedy_matching_follows_bop_toolkit():
    from bop.metrics import match_poses

    # the higher-scored estimate takes the ground truth it is closest to, even if the other would fit better
    E = np.array([[0.05, 0.08], [0.01, 0.3]])
    assert match_poses([0.9, 0.8], E, 0.1) == {0: 0}  # estimate 1 only fits gt 0, already taken
    assert match_poses([0.7, 0.8], E, 0.1) == {1: 0, 0: 1}
    assert match_poses([0.9, 0.8], E, 0.05) == {1: 0}  # strictly below the threshold
    assert match_poses([0.9], [[0.01, 0.02]], 0.1, valid=[False, True]) == {0: 1}


def test_training_and_evaluation_agree_on_symmetric_objects(ds, tmp_path):
    """The loss's symmetric flags (ADD-S, relaxed rot target) and the evaluation's symmetric ids (bop_toolkit's
    AD error) come from the same models_info rule: continuous or discrete symmetries declared."""
    from bop.metrics import symmetric_obj_ids
    from trainer.data import model_points, symmetry_axes
    from trainer.evaluate import evaluate

    d2 = tmp_path / "ds"
    shutil.copytree(ds, d2)
    info = json.loads((d2 / "models/models_info.json").read_text())
    info["2"]["symmetries_discrete"] = [
        [-1, 0, 0, 0, 0, -1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1]
    ]  # box: 180 deg about z
    (d2 / "models/models_info.json").write_text(json.dumps(info))
    _, _, sym = model_points(d2, [1, 2], 16)
    assert list(sym) == [True, True]
    assert symmetric_obj_ids(info) == {1, 2}
    assert evaluate(d2, "train_pbr", [])["symmetric_obj_ids"] == [1, 2]
    # only the continuous one gets the axis-aligned rot6d target
    assert symmetry_axes(d2, [1, 2]).tolist() == [[0.0, 0.0, 1.0], [0.0, 0.0, 0.0]]


def test_allocentric_head_decodes_to_egocentric(ds, tmp_path):
    from trainer.geometry import ray_rotation
    from trainer.model import PoseNet, decode

    torch.manual_seed(0)
    net = PoseNet("nano", 2, allocentric=True)
    K = torch.tensor([[[200.0, 0, 47.5], [0, 200.0, 31.5], [0, 0, 1]]])
    raw, grid, stride = net(torch.rand(1, 3, SIZE[1], SIZE[0]))
    raw = raw.detach()
    raw[..., 7:13] = torch.randn(raw.shape[1], 6)
    _, _, _, R, t, _, R_head = decode(raw, grid, stride, K, 2, True, with_head=True)
    want = ray_rotation(torch.nn.functional.normalize(t, dim=-1)) @ R_head
    assert torch.allclose(R, want, atol=1e-5)
    assert torch.allclose(torch.det(R), torch.ones_like(torch.det(R)), atol=1e-4)
    s = train(ds, tmp_path / "run", _cfg(epochs=3, allocentric=True), log=lambda *_: None)
    assert s["steps"] == 3 and np.isfinite(s["last_loss"])


REMOVED_CASES = [
    ("variant_experts: true", "variant_experts"),
    ("box_depth: true", "box_depth"),
    ("rot_tower: true", "rot_tower"),
    ("axis_only_epochs: 10", "axis_only_epochs"),
    ("ema_tau: 100", "ema_tau"),
    ("augment: {enabled: true, flip: 0.5}", "augment.flip"),
    ("loss: {variant: 1.0}", "loss.variant"),
]


@pytest.mark.parametrize("yml,key", REMOVED_CASES, ids=[k for _, k in REMOVED_CASES])
def test_a_config_with_a_removed_switch_fails_naming_the_key(tmp_path, yml, key):
    """Switches whose only evidence was "no gain" are gone: an old config that sets one fails with one line
    naming the file, the key and why it went (the schema stays strict: nothing is silently ignored)."""
    from common.errors import UserError
    from trainer.config import REMOVED, load_train_config

    p = tmp_path / "old.yaml"
    p.write_text(yml + "\n")
    with pytest.raises(UserError) as e:
        load_train_config(p)
    msg = str(e.value)
    assert msg.startswith(f"{p}: {key}: this key was removed (") and REMOVED[key] in msg, msg
    assert key.split(".")[-1] not in TrainCfg.model_fields


def test_a_checkpoint_made_with_a_removed_head_option_is_refused(tmp_path, capsys):
    """A checkpoint of an earlier version trained with rot_tower (a head of another layout) is refused by name
    by every command that loads weights, not with a state-dict mismatch."""
    from trainer.checkpoint import save_checkpoint
    from trainer.cli import main
    from trainer.model import PoseNet

    w = tmp_path / "old.pt"
    save_checkpoint(w, PoseNet("nano", 1), _cfg(), [1], 0, 0)
    ck = torch.load(w, weights_only=True)
    ck["config"]["rot_tower"] = True
    torch.save(ck, w)
    assert main(["export-onnx", "--weights", str(w), "--out", str(tmp_path / "m.onnx")]) == 2
    err = capsys.readouterr().err
    assert (
        "trained with rot_tower, a head option this version removed" in err
        and not (tmp_path / "m.onnx").exists()
    )
    ck["config"]["rot_tower"] = False  # the same file with the option off loads (negative control)
    torch.save(ck, w)
    assert main(["export-onnx", "--weights", str(w), "--out", str(tmp_path / "m.onnx")]) == 0


def test_no_aug_epochs_turn_augmentation_off_for_the_last_epochs(ds, tmp_path, monkeypatch):
    import trainer.train as tt

    seen = []
    real = tt._loader

    def spy(d, cfg, epoch, dev, keep=None):
        seen.append(d.augment is not None)
        return real(d, cfg, epoch, dev)

    monkeypatch.setattr(tt, "_loader", spy)
    msgs = []
    train(
        ds,
        tmp_path / "run",
        _cfg(epochs=4, ema=False, augment={"enabled": True}, no_aug_epochs=1),
        log=msgs.append,
    )
    assert seen == [True, True, True, False]
    assert any("augmentation off for the last 1 epochs" in m for m in msgs)
    with pytest.raises(Exception, match="no_aug_epochs"):
        TrainCfg(no_aug_epochs=-1)


def test_checkpoint_loads_with_the_batchnorm_eps_it_was_trained_with(ds, tmp_path):
    from trainer.checkpoint import load_checkpoint

    run = tmp_path / "run"
    train(ds, run, _cfg(epochs=1, max_steps=1, bn_eps=1e-5, bn_momentum=0.1), log=lambda *_: None)
    model, _ = load_checkpoint(run / "last.pt")
    bns = [m for m in model.modules() if isinstance(m, torch.nn.BatchNorm2d)]
    assert bns and all(m.eps == 1e-5 and m.momentum == 0.1 for m in bns)  # not the 1e-3 default


def test_single_class_mode_trains_one_class_and_scores_class_agnostic(ds, tmp_path):
    """classes: single (one "strawberry" class, as the paper's robot sees it): the head has one class, every
    target is class 0 while the pose terms keep each target's own model (column 19), predictions carry
    obj_id 0, evaluate switches to class-agnostic matching for such a checkpoint, and obj_id-0 predictions
    refuse per-object scoring with a message naming the flag."""
    from common.errors import UserError
    from trainer.checkpoint import load_checkpoint
    from trainer.cli import main
    from trainer.data import PoseDataset, list_images
    from trainer.evaluate import evaluate, read_predictions_csv

    recs = list_images(ds, "train_pbr")
    obj_ids = sorted({i["obj_id"] for r in recs for i in r["instances"]})
    assert len(obj_ids) == 2
    tg = np.concatenate(
        [PoseDataset(recs, SIZE, obj_ids, single_class=True)[k][2].numpy() for k in range(len(recs))]
    )
    assert set(tg[:, 0].tolist()) == {0.0} and set(tg[:, 19].tolist()) == {0.0, 1.0}
    run = tmp_path / "run"
    train(ds, run, _cfg(epochs=2, classes="single"), log=lambda *_: None)
    model, ck = load_checkpoint(run / "last.pt")
    assert ck["num_classes"] == 1 and model.num_classes == 1 and ck["obj_ids"] == obj_ids
    csv_p, js = tmp_path / "p.csv", tmp_path / "e.json"
    assert (
        main(
            [
                "evaluate",
                "--dataset",
                str(ds),
                "--split",
                "train_pbr",
                "--weights",
                str(run / "last.pt"),
                "--conf",
                "0",
                "--save-predictions",
                str(csv_p),
                "--json",
                str(js),
            ]
        )
        == 0
    )
    preds = read_predictions_csv(csv_p)
    assert preds and {p["obj_id"] for p in preds} == {0}
    assert json.loads(js.read_text())["matching"] == "class_agnostic"
    with pytest.raises(UserError, match="--class-agnostic"):
        evaluate(ds, "train_pbr", preds)
    assert evaluate(ds, "train_pbr", preds, class_agnostic=True)["estimates_considered"] > 0


def test_optimizer_adamw_is_used_and_resumes_with_its_own_state(ds, tmp_path):
    """optimizer: adamw trains with AdamW (its moment estimates are in the checkpoint, with beta1 from
    momentum and no weight decay on BatchNorm and biases); the default stays YOLOX's SGD."""
    for name, key in (("adamw", "exp_avg_sq"), ("sgd", "momentum_buffer")):
        run = tmp_path / name
        train(ds, run, _cfg(epochs=1, max_steps=2, optimizer=name, momentum=0.937), log=lambda *_: None)
        ck = torch.load(run / "last.pt", map_location="cpu", weights_only=True)
        states = ck["optimizer"]["state"].values()
        assert states and all(key in st for st in states), name
        groups = ck["optimizer"]["param_groups"]
        assert [g["weight_decay"] for g in groups] == [0.0, 5e-4, 0.0]
        if name == "adamw":
            assert all(g["betas"][0] == 0.937 for g in groups)
    from common.errors import UserError
    from trainer.config import load_train_config

    bad = tmp_path / "bad.yaml"
    bad.write_text("optimizer: adam\n")
    with pytest.raises(UserError, match=r"bad.yaml: optimizer: .*'sgd' or 'adamw'"):
        load_train_config(bad)


def test_ema_ramp_follows_ema_tau():
    """The EMA weight of update n is decay (1 - exp(-n / tau)): YOLOX's 2,000 by default (a shorter ramp, the
    removed config key ema_tau, measured no gain; the class keeps the parameter)."""
    import math

    from trainer.ema import EMA

    def after(tau, n):
        net = torch.nn.Linear(1, 1, bias=False)
        with torch.no_grad():
            net.weight.zero_()
        ema = EMA(net, 0.99, tau) if tau else EMA(net, 0.99)
        with torch.no_grad():
            net.weight.fill_(1.0)
        for _ in range(n):
            ema.update(net)
        return float(ema.model.weight)

    def want(tau, n):  # closed form: 1 - prod(d_k)
        return 1 - math.prod(0.99 * (1 - math.exp(-k / tau)) for k in range(1, n + 1))

    assert after(None, 50) == pytest.approx(want(2000.0, 50), rel=1e-5)
    assert after(10.0, 50) == pytest.approx(want(10.0, 50), rel=1e-5)
    assert after(10.0, 50) < after(None, 50)  # a shorter ramp averages more of the past
    with pytest.raises(ValueError, match="ema_tau"):
        _cfg(ema_tau=100.0)  # not a config key any more


def test_ema_update_is_the_average_of_every_weight_and_buffer():
    """The fused EMA update gives what the per-tensor formula gives (e <- d e + (1 - d) m on every float
    parameter and buffer, BatchNorm's integer batch count copied), also after the EMA is loaded from a
    checkpoint and the model is trained further in place, as a resumed run does."""
    import copy
    import math

    from trainer.ema import EMA
    from trainer.model import PoseNet

    torch.manual_seed(0)
    net = PoseNet("nano", 1).train()
    ema = EMA(net, 0.999, 5.0)
    ref = {k: v.clone() for k, v in ema.model.state_dict().items()}
    opt = torch.optim.SGD(net.parameters(), lr=0.1)

    def step_and_update(n0, n):
        for k in range(n0, n0 + n):
            net(torch.rand(2, 3, 64, 64))[0].square().mean().backward()  # moves BN statistics too
            opt.step()
            opt.zero_grad()
            ema.update(net)
            d = 0.999 * (1 - math.exp(-(k + 1) / 5.0))
            for key, v in net.state_dict().items():
                ref[key] = ref[key] * d + v * (1 - d) if v.dtype.is_floating_point else v.clone()

    step_and_update(0, 4)
    got = ema.model.state_dict()
    counts = [int(v) for k, v in got.items() if k.endswith("num_batches_tracked")]
    assert counts and set(counts) == {4}
    for key, v in got.items():
        assert torch.allclose(v.float(), ref[key].float(), rtol=1e-5, atol=1e-6), key
    # a resumed run: the EMA's weights are loaded in place, the model keeps training
    saved = copy.deepcopy(ema.model.state_dict())
    ema.model.load_state_dict({k: torch.zeros_like(v) for k, v in saved.items()})
    ema.model.load_state_dict(saved)
    step_and_update(4, 3)
    for key, v in ema.model.state_dict().items():
        assert torch.allclose(v.float(), ref[key].float(), rtol=1e-5, atol=1e-6), key
    assert not any(p.requires_grad for p in ema.model.parameters())


@pytest.mark.slow
def test_channels_last_trains_the_same_network_in_the_nhwc_layout(ds, tmp_path):
    """channels_last is a speed setting: the same function of the weights (outputs and gradients agree with the
    default layout to float rounding), the same first loss, weights stored NHWC that load into the default layout,
    and a run may resume with the other layout (like threads)."""
    import copy

    from trainer.checkpoint import load_checkpoint
    from trainer.model import PoseNet

    torch.manual_seed(0)
    a = PoseNet("nano", 1).train()
    b = copy.deepcopy(a).to(memory_format=torch.channels_last)
    x = torch.rand(2, 3, SIZE[1], SIZE[0])
    ya, yb = a(x)[0], b(x.contiguous(memory_format=torch.channels_last))[0]
    assert torch.allclose(ya, yb, rtol=1e-3, atol=1e-3)
    ya.square().mean().backward()
    yb.square().mean().backward()
    for p, q in zip(a.parameters(), b.parameters(), strict=True):
        assert torch.allclose(p.grad, q.grad, rtol=1e-2, atol=1e-3 * float(p.grad.abs().max()) + 1e-8)

    from trainer.train import Trainer

    run, plain = tmp_path / "nhwc", tmp_path / "plain"
    real = Trainer.before_iter

    def stop(self):  # Ctrl-C once 21 steps are done
        if self.step == 21:
            raise KeyboardInterrupt
        real(self)

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(Trainer, "before_iter", stop)
        with pytest.raises(KeyboardInterrupt):
            train(ds, run, _cfg(epochs=24, channels_last=True, save_every_s=0.0), log=lambda *_: None)
    train(ds, plain, _cfg(epochs=1), log=lambda *_: None)
    loss, loss0 = (np.array([float(r["loss"]) for r in _curve(r)]) for r in (run, plain))
    assert len(loss) == 21 and np.isfinite(loss).all() and loss[0] == pytest.approx(loss0[0], rel=1e-3)
    sd = torch.load(run / "last.pt", weights_only=True)["train_model"]
    convs = [k for k, v in sd.items() if v.ndim == 4 and v.shape[1] > 1 and v.shape[2] > 1]
    assert convs and all(sd[k].is_contiguous(memory_format=torch.channels_last) for k in convs)
    net, _ = load_checkpoint(run / "last.pt")
    with torch.no_grad():
        assert torch.isfinite(net(x)[0]).all()
    train(ds, run, _cfg(epochs=24), log=lambda *_: None, resume=True)  # the layout does not block a resume
    assert [int(r["step"]) for r in _curve(run)] == list(range(24))


def test_early_input_size_trains_the_first_epochs_smaller_with_K_scaled(ds, tmp_path, monkeypatch):
    """Progressive resizing: the first early_epochs see early_input_size (images and the K of those images), the rest
    input_size; a config that would end at the small size or names no size is refused, naming the field."""
    import trainer.train as tt
    from common.errors import UserError
    from trainer.data import list_images, read_rgb

    seen = []
    real = tt._loader

    def spy(d, cfg, epoch, dev, keep=None):
        imgs, Ks, _, _ = next(iter(real(d, cfg, epoch, dev)))
        seen.append((tuple(imgs.shape[2:]), float(Ks[0, 0, 0]), float(Ks[0, 1, 2])))
        return real(d, cfg, epoch, dev)

    monkeypatch.setattr(tt, "_loader", spy)
    msgs = []
    s = train(
        ds,
        tmp_path / "run",
        _cfg(epochs=3, early_input_size=(64, 32), early_epochs=2, batch_size=100),
        log=msgs.append,
    )
    assert [x[0] for x in seen] == [(32, 64), (32, 64), (64, 96)]
    r = list_images(ds, "train_pbr")[0]  # one batch of every image: the K of the first image after shuffling
    h, w = read_rgb(r["path"]).shape[:2]
    ratio = min(64 / w, 32 / h) / min(SIZE[0] / w, SIZE[1] / h)
    fx = {x[1] for x in seen[:2]}, {x[1] for x in seen[2:]}
    assert len(fx[0]) == 1 and len(fx[1]) == 1  # the same camera in every image of the fixture
    assert fx[0].pop() == pytest.approx(ratio * fx[1].pop(), rel=1e-6)
    assert any("epoch 1: input [64, 32] for the first 2 epochs" in m for m in msgs)  # epochs count from 1
    assert any("epoch 3: input [96, 64]" in m for m in msgs)
    assert s["steps"] == 3 and np.isfinite(s["last_loss"])
    with pytest.raises(UserError, match="early_epochs .3. must be fewer than epochs .3."):
        train(ds, tmp_path / "r2", _cfg(epochs=3, early_input_size=(64, 32), early_epochs=3))
    with pytest.raises(UserError, match="early_input_size is not set"):
        train(ds, tmp_path / "r3", _cfg(epochs=3, early_epochs=1))
    with pytest.raises(UserError, match="early_input_size must be W x H"):
        train(ds, tmp_path / "r4", _cfg(epochs=3, early_input_size=(60, 32), early_epochs=1))
    assert not (tmp_path / "r2").exists() and not (tmp_path / "r4").exists()


def test_loader_workers_live_for_the_run_and_get_each_epochs_state(ds):
    """One DataLoader per run: its worker starts once (not every epoch) and still reads each epoch's input size and
    augmentation (sent with the indices); the batches are those of the main process (no worker), and the order of
    epoch e is that of a RandomSampler seeded as before, so older runs are reproduced."""
    import trainer.train as tt
    from trainer.augment import AugmentCfg
    from trainer.data import EpochSampler, PoseDataset, list_images

    recs = list_images(ds, "train_pbr")
    cfg = _cfg(batch_size=4, num_workers=1, seed=3)
    dev = torch.device("cpu")
    pd = PoseDataset(recs, SIZE, None, AugmentCfg(), seed=3)
    keep = {}
    got, pids = [], []
    for epoch, size, aug in [(0, SIZE, pd.augment), (1, (64, 32), pd.augment), (2, SIZE, None)]:
        pd.epoch, pd.size, pd.augment = epoch, size, aug
        dl = tt._loader(pd, cfg, epoch, dev, keep)
        got.append([b for b in dl])
        pids.append(
            [w.pid for w in dl._iterator._workers]
        )  # the loader's worker processes (private attribute)
    assert pids[0] == pids[1] == pids[2] and len(pids[0]) == 1
    assert [tuple(b[0].shape[2:]) for b in got[1]] == [(32, 64)] * len(got[1])
    assert [tuple(b[0].shape[2:]) for b in got[2]] == [(SIZE[1], SIZE[0])] * len(got[2])
    keep.clear()
    # the same batches without a worker, epoch by epoch
    main = PoseDataset(recs, SIZE, None, AugmentCfg(), seed=3)
    for epoch, size, aug in [(1, (64, 32), main.augment), (2, SIZE, None)]:
        main.epoch, main.size, main.augment = epoch, size, aug
        ref = list(tt._loader(main, cfg.model_copy(update={"num_workers": 0}), epoch, dev))
        for a, b in zip(got[epoch], ref, strict=True):
            assert all(torch.equal(x, y) for x, y in zip(a, b, strict=True))
    main.epoch = 5
    order = [k[0] for k in EpochSampler(main, seed=3)]
    old = list(torch.utils.data.RandomSampler(main, generator=torch.Generator().manual_seed(3 * 100003 + 5)))
    assert order == old and sorted(order) == list(range(len(recs)))


def test_cache_images_gives_the_same_batches_without_reading_the_files_again(ds, tmp_path, monkeypatch):
    """cache_images decodes the training images once: a worker process then reads the batches from memory (the image
    files can be gone), equal to the uncached batches; a run with it logs what it holds and trains the same steps as
    one without; a cache larger than 70 % of the available memory is refused before the run folder is made; the
    train command's --cache-images / --no-cache-images override the config."""
    import trainer.train as tt
    from common.errors import UserError
    from trainer.augment import AugmentCfg
    from trainer.cli import build_parser
    from trainer.data import PoseDataset, cache_estimate, list_images

    copy = tmp_path / "copy"
    shutil.copytree(ds, copy)
    recs = list_images(copy, "train_pbr")
    cached = PoseDataset(recs, SIZE, None, AugmentCfg(), seed=3)
    held = cached.cache_images()
    assert held == cache_estimate(recs) > 0
    for r in recs:
        assert r["path"].startswith(str(copy))
        os.remove(r["path"])
    plain = PoseDataset(list_images(ds, "train_pbr"), SIZE, None, AugmentCfg(), seed=3)
    cfg = _cfg(batch_size=1, num_workers=1, seed=3)
    dev = torch.device("cpu")
    for epoch in (0, 1):
        cached.epoch = plain.epoch = epoch
        got = list(tt._loader(cached, cfg, epoch, dev))  # a forked worker, reading the cache
        ref = list(tt._loader(plain, cfg.model_copy(update={"num_workers": 0}), epoch, dev))
        assert len(got) == len(ref) == len(recs)
        for a, b in zip(got, ref, strict=True):
            assert all(torch.equal(x, y) for x, y in zip(a, b, strict=True))

    msgs = []
    a = train(ds, tmp_path / "cached", _cfg(epochs=2, cache_images=True), log=msgs.append)
    b = train(ds, tmp_path / "plain", _cfg(epochs=2), log=lambda *_: None)
    assert any(m.startswith(f"cache_images: {len(recs)} images, ") and " MB in memory" in m for m in msgs)
    assert [r["loss"] for r in _curve(tmp_path / "cached")] == [r["loss"] for r in _curve(tmp_path / "plain")]
    assert a["last_loss"] == b["last_loss"]

    monkeypatch.setattr(tt, "available_memory", lambda: held // 2)
    with pytest.raises(
        UserError, match=rf"cache_images: the {len(recs)} images of .* need about .* GiB in memory"
    ):
        train(ds, tmp_path / "refused", _cfg(epochs=1, cache_images=True))
    assert not (tmp_path / "refused").exists()

    p = build_parser()
    assert p.parse_args(["train", "--dataset", "d", "--out", "o"]).cache_images is None
    assert p.parse_args(["train", "--dataset", "d", "--out", "o", "--cache-images"]).cache_images is True
    assert p.parse_args(["train", "--dataset", "d", "--out", "o", "--no-cache-images"]).cache_images is False
