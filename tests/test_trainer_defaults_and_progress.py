"""The trainer's defaults and progress output: the split picked when there is one, best.pt always there,
progress lines, the thread choice said at start, and an evaluation table without empty rows."""

import json
import shutil

import pytest

torch = pytest.importorskip("torch")

from bop_fixture import make_dataset  # noqa: E402

from trainer.cli import main  # noqa: E402
from trainer.config import TrainCfg  # noqa: E402
from trainer.train import train  # noqa: E402


@pytest.fixture(scope="module")
def ds(tmp_path_factory):
    return make_dataset(tmp_path_factory.mktemp("newcomer") / "ds")


@pytest.fixture(autouse=True)
def _threads_back():
    before = torch.get_num_threads()
    yield
    torch.set_num_threads(before)


def _cfg(**kw):
    base = dict(
        model="nano", input_size=(96, 64), epochs=3, batch_size=2, num_workers=0, threads=1, points=16
    )
    return TrainCfg(**(base | kw))


@pytest.fixture(scope="module")
def run(ds, tmp_path_factory):
    out = tmp_path_factory.mktemp("newcomer_run") / "run"
    train(ds, out, _cfg(augment={"enabled": False}), log=lambda *_: None)
    return out


def test_without_validation_best_pt_is_a_copy_of_last_pt(run):
    """One name works after every run: without validation nothing picks a best, so best.pt is last.pt's weights
    (and the summary says which it is)."""
    a = torch.load(run / "best.pt", weights_only=True)
    b = torch.load(run / "last.pt", weights_only=True)
    assert a["epoch"] == b["epoch"] == 2 and a.keys() == b.keys()
    assert all(torch.equal(a["model"][k], b["model"][k]) for k in a["model"])
    assert "copy of last.pt" in json.loads((run / "train_summary.json").read_text())["best_pt"]


def test_predict_and_evaluate_pick_the_only_split_and_say_so(ds, run, tmp_path, capsys):
    out = tmp_path / "p.csv"
    assert main(["predict", "--dataset", str(ds), "--weights", str(run / "best.pt"), "--out", str(out)]) == 0
    err = capsys.readouterr().err
    assert f"split: train_pbr (the only split of {ds}" in err and out.is_file()
    assert main(["evaluate", "--dataset", str(ds), "--predictions", str(out)]) == 0
    cap = capsys.readouterr()
    assert "split: train_pbr (the only split" in cap.err and "ADD-S@0.1d" in cap.out


def test_several_splits_are_named_and_a_missing_one_lists_them(ds, run, tmp_path, capsys):
    two = tmp_path / "two"
    shutil.copytree(ds, two)
    shutil.copytree(two / "train_pbr", two / "test")
    (two / "empty").mkdir()  # a folder without scenes is not a split
    args = ["evaluate", "--dataset", str(two), "--weights", str(run / "best.pt")]
    assert main(args) == 2
    assert f"--dataset {two} has the splits test, train_pbr: pass --split" in capsys.readouterr().err
    assert main([*args, "--split", "val"]) == 2
    assert "val: split folder does not exist (--split); the dataset's splits: test, train_pbr" in (
        capsys.readouterr().err
    )
    assert main([*args, "--split", "test"]) == 0  # named: no note about picking
    assert "the only split" not in capsys.readouterr().err


def test_evaluate_prints_matching_once_and_no_empty_rows(ds, run, capsys):
    assert main(["evaluate", "--dataset", str(ds), "--weights", str(run / "best.pt"), "--conf", "0.0"]) == 0
    out = capsys.readouterr().out
    assert sum("matching" in line for line in out.splitlines()) == 1, out
    rows = [line for line in out.splitlines() if line.startswith("| ") and "n/a" in line]
    assert rows == [], rows
    # the rows shown are those with instances: both objects of the fixture have estimates at conf 0
    assert "| every target with an estimate, all |" in out and "| estimated, obj 1 |" in out


def test_the_thread_choice_leaves_cores_to_workers_and_other_work(monkeypatch):
    import trainer.threads as th

    monkeypatch.setattr(th, "physical_cores", lambda: 8)
    assert th.choose_threads(None, workers=2, busy=0) == (6, "8 physical cores - 2 loader workers")
    assert th.choose_threads(None, workers=0, busy=3)[0] == 5
    assert th.choose_threads(None, workers=4, busy=9) == (
        1,
        "8 physical cores - 4 loader workers - 9 busy with other work",
    )
    assert th.choose_threads(3, workers=4, busy=9) == (3, "as set")
    lines = []
    monkeypatch.setattr(th, "busy_cores", lambda: 0)
    assert th.set_threads(None, 2, lines.append) == 6 and torch.get_num_threads() == 6
    assert lines == [
        "threads: 6 torch CPU threads (8 physical cores - 2 loader workers; --threads N to change)"
    ]


def test_busy_cores_is_the_machine_use_now_not_the_lagging_load_average(monkeypatch):
    """Right after a render the 1-minute load average still says 2 busy cores; what counts is the CPU use over
    the sampling window, in physical cores (here 8 logical CPUs, 2 threads a core, 3 of 8 CPUs busy)."""
    import trainer.threads as th

    samples = iter([(1000.0, 4000.0), (1300.0, 4800.0)])  # (busy, total) jiffies: 300 of 800 = 3 of 8 CPUs
    monkeypatch.setattr(th, "_cpu_times", lambda: next(samples))
    monkeypatch.setattr(th.os, "cpu_count", lambda: 8)
    monkeypatch.setattr(th, "physical_cores", lambda: 4)
    monkeypatch.setattr(th.os, "getloadavg", lambda: (2.0, 2.0, 2.0))
    assert th.busy_cores(window_s=0.0) == 2  # 1.5 physical cores, rounded to the nearest
    samples = iter(
        [(1000.0, 4000.0), (1000.0, 4800.0)]
    )  # nothing else runs: none busy, whatever the load avg
    assert th.busy_cores(window_s=0.0) == 0
    monkeypatch.setattr(th, "_cpu_times", lambda: None)  # no /proc/stat: the load average
    assert th.busy_cores(window_s=0.0) == 2


def test_training_says_its_threads_and_prints_one_line_an_epoch(ds, tmp_path):
    msgs = []
    train(ds, tmp_path / "r", _cfg(threads=0, epochs=4), log=msgs.append)
    assert any(m.startswith("threads: ") and "torch CPU thread" in m for m in msgs), msgs
    ep = [m for m in msgs if m.startswith("epoch ")]
    # a quick run: the first and the last epoch (at most one line every 10 s in between)
    assert ep[0].startswith("epoch 1/4 step 1/4: loss ") and ep[-1].startswith("epoch 4/4 step 4/4: loss ")
    assert all(" lr " in m and "ETA " in m and "(add " in m for m in ep)
    assert not any(m.startswith("step ") for m in msgs)  # no step lines in a run this short


def test_a_terminal_gets_a_progress_bar_within_the_epoch(ds, tmp_path, monkeypatch, capsys):
    """tqdm over each epoch's steps when stderr is a TTY; the epoch lines then go through the bar."""
    pytest.importorskip("tqdm")
    import trainer.runlog as rl

    made = []
    real = rl.Progress.__init__

    def init(self, *a, **kw):
        real(self, *a, **(kw | {"tty": True}))
        made.append(self)

    monkeypatch.setattr(rl.Progress, "__init__", init)
    msgs = []
    train(ds, tmp_path / "r", _cfg(epochs=2), log=msgs.append)
    assert made and made[0].tqdm is not None
    err = capsys.readouterr().err
    assert "epoch 1/2" in err and "step" in err  # the bar's description and unit
    assert any(m.startswith("epoch 2/2 step 2/2") for m in msgs) or "epoch 2/2 step 2/2" in err


def test_overwrite_replaces_the_run_files_instead_of_appending(ds, tmp_path):
    """--overwrite writes a new run: its loss curve and results hold only its own steps and epochs, not the
    rows of the run it replaced (they used to be appended below them, and the curve plotted both)."""
    out = tmp_path / "run"
    train(ds, out, _cfg(epochs=2, augment={"enabled": False}), log=lambda *_: None)
    first = (out / "loss_curve.csv").read_text().splitlines()
    train(ds, out, _cfg(epochs=1, augment={"enabled": False}), log=lambda *_: None, overwrite=True)
    curve = (out / "loss_curve.csv").read_text().splitlines()
    results = (out / "results.csv").read_text().splitlines()
    assert len(first) > len(curve) > 1 and curve[0] == first[0]
    assert [r.split(",")[0] for r in curve[1:]] == [str(i) for i in range(len(curve) - 1)]  # steps from 0
    assert len(results) == 2 and results[1].split(",")[0] == "0"  # one epoch, epoch 0


def test_resume_with_other_loss_weights_is_refused_naming_them(ds, run, tmp_path):
    """Checkpoints keep every loss weight resolved (not only the keys a config set), so a run cannot resume under
    other weights unseen, e.g. after a default changed; the refusal names the weight."""
    from common.errors import UserError

    ck = torch.load(run / "last.pt", weights_only=True)
    assert ck["config"]["loss"]["centre"] == 5.0 and ck["config"]["loss"]["oks_sigma"] == 0.05
    cut = tmp_path / "run"
    shutil.copytree(run, cut)
    with pytest.raises(UserError, match=r"another config or dataset \(loss\.centre: 5\.0 -> 0\.0\)"):
        train(
            ds, cut, _cfg(augment={"enabled": False}, loss={"centre": 0.0}), log=lambda *_: None, resume=True
        )
    ck["config"]["loss"] = {}  # a checkpoint of the old kind: only the keys its config set
    torch.save(ck, cut / "last.pt")
    with pytest.raises(UserError, match=r"loss\.add: None -> 1\.0"):
        train(ds, cut, _cfg(augment={"enabled": False}), log=lambda *_: None, resume=True)


@pytest.mark.parametrize("every, saved", [(1e6, [0, 4]), (0.0, [0, 1, 2, 3, 4])])
def test_last_pt_is_written_after_the_first_and_last_epoch_and_every_save_every_s(
    ds, tmp_path, monkeypatch, every, saved
):
    """A checkpoint a small set's every epoch doubled the run (a save took as long as a step): last.pt is written
    after the first epoch, then once save_every_s passed, and after the last; 0 writes it after every epoch."""
    import trainer.train as tt

    epochs = []
    real = tt.save_checkpoint

    def spy(path, *a, **kw):
        if path.name == "last.pt":
            epochs.append(a[3])  # (net, cfg, obj_ids, epoch, ...)
        return real(path, *a, **kw)

    monkeypatch.setattr(tt, "save_checkpoint", spy)
    out = tmp_path / "run"
    train(ds, out, _cfg(epochs=5, save_every_s=every, augment={"enabled": False}), log=lambda *_: None)
    assert epochs == saved
    assert torch.load(out / "last.pt", weights_only=True)["epoch"] == 4  # the run's end is always kept
