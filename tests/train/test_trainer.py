"""Training: runs end to end, keeps the best weights, resumes, and is deterministic by seed."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from convoy.cli.main import main
from convoy.data.generate import generate
from convoy.data.reader import read_dataset
from convoy.perception.backends import onnx_metadata
from convoy.perception.detector import create
from convoy.perception.models.weights import file_digest, load_model, read_weights
from convoy.perception.settings import DetectorSettings
from convoy.train.trainer import TrainSettings, evaluate_model, is_hard, mine_hard, split, train
from convoy.types import Box, Detection


@pytest.fixture(scope="module")
def data(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("ds") / "tp"
    generate("third-person", 12, 11, root, scene_size=6)
    return root


def _quiet(_msg: str) -> None:
    return None


def test_train_writes_loadable_weights_with_metadata(tmp_path, data):
    ts = TrainSettings(model="reduced_yolo", epochs=1, batch=4, warmup_steps=1, val_fraction=0.25)
    summary = train(ts, read_dataset(data), tmp_path / "w.pt", tmp_path / "ck" / "last.ckpt", log=_quiet)
    assert summary["best_epoch"] == 1
    meta = read_weights(tmp_path / "w.pt")["meta"]
    assert meta["trained"]["model"] == "reduced_yolo" and meta["trained"]["seed"] == 0
    assert set(meta["val"]) >= {"precision", "recall", "iou", "lfr", "threshold"}
    det = create(DetectorSettings(weights=str(tmp_path / "w.pt"), backend="torch"), tmp_path)
    dets = det.detect(np.zeros((240, 320, 3), np.uint8), 0.0)  # whatever one epoch learnt, the output is valid
    assert all(0 <= d.confidence <= 1 and 0 <= d.box.w <= 1.5 and 0 <= d.box.h <= 1.5 for d in dets)
    assert det.threshold == pytest.approx(meta["val"]["threshold"])
    assert json.loads((tmp_path / "ck" / "history.json").read_text())[0]["epoch"] == 1


def test_same_seed_same_weights_and_resume_continues(tmp_path, data):
    samples = read_dataset(data)
    ts1 = TrainSettings(model="reduced_yolo", epochs=1, batch=4, warmup_steps=1, val_fraction=0.0)
    ts2 = TrainSettings(model="reduced_yolo", epochs=2, batch=4, warmup_steps=1, val_fraction=0.0)
    train(ts2, samples, tmp_path / "a.pt", tmp_path / "a" / "last.ckpt", log=_quiet)
    train(ts2, samples, tmp_path / "b.pt", tmp_path / "b" / "last.ckpt", log=_quiet)
    train(ts1, samples, tmp_path / "c.pt", tmp_path / "c" / "last.ckpt", log=_quiet)
    logs: list[str] = []
    train(ts2, samples, tmp_path / "c.pt", tmp_path / "c" / "last.ckpt", resume=True, log=logs.append)
    assert any("resumed" in m for m in logs)
    a = torch.load(tmp_path / "a" / "last.ckpt", weights_only=False)["model"]
    b = torch.load(tmp_path / "b" / "last.ckpt", weights_only=False)["model"]
    c = torch.load(tmp_path / "c" / "last.ckpt", weights_only=False)["model"]
    for k in a:
        assert torch.equal(a[k], b[k]), k
    # the resumed run did a second epoch (its learning-rate schedule was stretched to 2 epochs only
    # after epoch 1, so its weights are close to, not equal to, an uninterrupted run's)
    assert torch.load(tmp_path / "c" / "last.ckpt", weights_only=False)["state"]["epoch"] == 2
    assert any(not torch.equal(a[k], c[k]) for k in a)


def test_resume_with_other_settings_is_refused(tmp_path, data):
    samples = read_dataset(data)
    train(
        TrainSettings(model="reduced_yolo", epochs=1, batch=4, val_fraction=0.0),
        samples,
        tmp_path / "a.pt",
        tmp_path / "ck",
        log=_quiet,
    )
    with pytest.raises(ValueError, match="batch differ"):
        train(
            TrainSettings(model="reduced_yolo", epochs=1, batch=2, val_fraction=0.0),
            samples,
            tmp_path / "a.pt",
            tmp_path / "ck",
            resume=True,
            log=_quiet,
        )


def test_is_hard_names_misses_poor_boxes_and_false_alarms():
    truth = Box(0.5, 0.5, 0.2, 0.2)
    good, poor = Detection(Box(0.51, 0.5, 0.2, 0.2), 0.9), Detection(Box(0.62, 0.5, 0.2, 0.2), 0.9)
    assert not is_hard(truth, good, 0.5)
    assert is_hard(truth, poor, 0.5)  # IoU 0.25: a localisation failure
    assert is_hard(truth, Detection(good.box, 0.4), 0.5)  # below the threshold: missed
    assert is_hard(truth, None, 0.5)
    assert (
        is_hard(None, good, 0.5) and not is_hard(None, Detection(good.box, 0.4), 0.5) and not is_hard(None, None, 0.5)
    )


def test_hard_examples_are_mined_once_drawn_more_often_and_kept_on_resume(tmp_path, data):
    samples = read_dataset(data)
    base = TrainSettings(model="reduced_yolo", epochs=1, batch=4, warmup_steps=1, val_fraction=0.0)
    train(base, samples, tmp_path / "w.pt", tmp_path / "w" / "last.ckpt", log=_quiet)
    hard, threshold = mine_hard(tmp_path / "w.pt", "reduced_yolo", samples)
    assert threshold == read_weights(tmp_path / "w.pt")["meta"]["threshold"]
    model, _ = load_model(tmp_path / "w.pt", expected="reduced_yolo")
    _, frames = evaluate_model(model.eval(), "reduced_yolo", samples)
    assert hard == [i for i, (t, d) in enumerate(frames) if is_hard(t, d, threshold)]
    assert 0 < len(hard) <= len(samples)

    mined = TrainSettings(**{**base.__dict__, "epochs": 2, "hard_from": str(tmp_path / "w.pt"), "hard_weight": 3})
    logs: list[str] = []
    ck = tmp_path / "m" / "last.ckpt"
    train(TrainSettings(**{**mined.__dict__, "epochs": 1}), samples, tmp_path / "m.pt", ck, log=logs.append)
    assert any(f"mined {len(hard)} hard of {len(samples)}" in m for m in logs)
    state = torch.load(ck, weights_only=False)["state"]
    assert state["hard"] == hard
    assert state["step"] == -(-(len(samples) + 2 * len(hard)) // 4)  # each hard image drawn 3 times
    assert read_weights(tmp_path / "m.pt")["meta"]["trained"]["hard_images"] == len(hard)
    logs.clear()
    train(mined, samples, tmp_path / "m.pt", ck, resume=True, log=logs.append)
    assert not any(m.startswith("mined") for m in logs)  # a resumed run keeps the images it mined
    state = torch.load(ck, weights_only=False)["state"]
    assert state["hard"] == hard and state["epoch"] == 2


def test_a_checkpoint_from_before_mining_existed_resumes(tmp_path, data):
    samples = read_dataset(data)
    ts = TrainSettings(model="reduced_yolo", epochs=1, batch=4, warmup_steps=1, val_fraction=0.0)
    ck = tmp_path / "ck"
    train(ts, samples, tmp_path / "a.pt", ck, log=_quiet)
    old = torch.load(ck, weights_only=False)
    for key in ("hard_from", "hard_weight"):
        del old["settings"][key]
    del old["state"]["hard"]
    torch.save(old, ck)
    logs: list[str] = []
    train(TrainSettings(**{**ts.__dict__, "epochs": 2}), samples, tmp_path / "a.pt", ck, resume=True, log=logs.append)
    assert any("resumed" in m for m in logs) and torch.load(ck, weights_only=False)["state"]["epoch"] == 2


def test_split_keeps_sequences_whole():
    from convoy.data.sample import Sample

    samples = [Sample(Path(f"{q}-{k}.jpg"), (), f"s{q}", k) for q in range(10) for k in range(5)]
    tr, va = split(samples, 0.2, 0)
    assert len(va) == 10 and not {s.sequence for s in tr} & {s.sequence for s in va}
    assert split(samples, 0.2, 0) == (tr, va)


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"epochs": 0}, "epochs must be ≥ 1"),
        ({"lr": 0.0}, "lr must be > 0"),
        ({"val_fraction": 1.0}, r"val_fraction must be in \[0, 1\)"),
        ({"hard_weight": 0}, "hard_weight must be ≥ 1"),
        ({"hard_weight": 3}, "hard_from must be given with hard_weight > 1"),
    ],
)
def test_bad_settings(kwargs, message):
    with pytest.raises(ValueError, match=message):
        TrainSettings(model="reduced_yolo", **kwargs)


def test_cli_train_then_eval_and_export(tmp_path, data, capsys):
    out = tmp_path / "r.pt"
    assert (
        main(
            [
                "train",
                "--model",
                "reduced_yolo",
                "--data",
                str(data),
                "--epochs",
                "1",
                "--batch",
                "4",
                "--threads",
                "1",
                "--out",
                str(out),
                "--checkpoint",
                str(tmp_path / "ck" / "last.ckpt"),
            ]
        )
        == 0
    )
    capsys.readouterr()
    assert (
        main(
            [
                "eval",
                "--detector",
                "reduced_yolo",
                "--weights",
                str(out),
                "--data",
                str(data),
                "--format",
                "json",
                "--pr-curve",
                str(tmp_path / "pr.png"),
            ]
        )
        == 0
    )
    row = json.loads(capsys.readouterr().out)
    assert {"accuracy", "precision", "recall", "iou", "lfr", "fps", "threshold"} <= set(row)
    assert row["frames"] == 12 and row["fps"] > 0 and (tmp_path / "pr.png").is_file()
    assert (
        main(
            [
                "eval",
                "--detector",
                "reduced_yolo",
                "--weights",
                str(out),
                "--data",
                str(data),
                "--data",
                str(data),
                "--format",
                "json",
            ]
        )
        == 0
    )  # several datasets scored as one
    row = json.loads(capsys.readouterr().out)
    assert row["frames"] == 24 and row["data"] == f"{data} {data}"
    assert (
        main(
            [
                "eval",
                "--detector",
                "reduced_yolo",
                "--weights",
                str(out),
                "--data",
                str(data),
                "--format",
                "json",
                "--frames",
                "--breakdown",
                "--threshold",
                "0.0",
            ]
        )
        == 0
    )
    row = json.loads(capsys.readouterr().out)
    detail = row["frames_detail"]
    assert sum(g["frames"] for k, g in row["breakdown"].items() if k.startswith("area")) == sum(
        1 for d in detail if d["truth"]
    )
    assert len(detail) == 12 and {"image", "truth", "best", "confidence", "iou"} <= set(detail[0])
    assert main(["export", "--model", "reduced_yolo", "--weights", str(out), "--onnx", str(tmp_path / "r.onnx")]) == 0
    assert json.loads(capsys.readouterr().out)["max_abs_diff"] < 1e-4
    # calibrate the confidence floor on labelled footage: stored in the .pt, the ONNX beside it redone
    before = read_weights(out)["meta"]
    assert (
        main(
            [
                "eval",
                "--detector",
                "reduced_yolo",
                "--weights",
                str(out),
                "--data",
                str(data),
                "--format",
                "json",
                "--threshold",
                "0.25",
                "--store-threshold",
            ]
        )
        == 0
    )
    capsys.readouterr()
    meta = read_weights(out)["meta"]
    assert meta["threshold"] == 0.25 and meta["threshold_trained"] == before["threshold"]
    assert meta["threshold_source"]["data"] == str(data) and meta["threshold_source"]["frames"] == 12
    assert onnx_metadata(tmp_path / "r.onnx")["convoy.threshold"] == "0.25"
    assert onnx_metadata(tmp_path / "r.onnx")["convoy.source_sha256"] == file_digest(out)
    assert (
        main(
            [
                "eval",
                "--detector",
                "reduced_yolo",
                "--weights",
                str(tmp_path / "r.onnx"),
                "--data",
                str(data),
                "--store-threshold",
            ]
        )
        == 2
    )
    assert "--store-threshold needs one --detector and its --weights .pt file" in capsys.readouterr().err
    assert (
        main(
            [
                "eval",
                "--detector",
                "reduced_yolo",
                "--weights",
                str(tmp_path / "r.onnx"),
                "--data",
                str(data),
                "--format",
                "markdown",
            ]
        )
        == 0
    )
    assert "| reduced_yolo |" in capsys.readouterr().out
    # a stricter precision floor than the paper's: the PR-curve threshold that reaches it, stored with its rule
    argv = ["eval", "--detector", "reduced_yolo", "--weights", str(out), "--data", str(data), "--format", "json"]
    assert main([*argv, "--min-precision", "0.5", "--store-threshold"]) == 0
    row = json.loads(capsys.readouterr().out)
    meta = read_weights(out)["meta"]
    assert meta["threshold"] == pytest.approx(row["threshold"])
    assert meta["threshold_source"]["rule"] == "best recall with precision ≥ 0.5 (PR curve)"
    assert row["precision"] >= 0.5 or not row["precision_met"]


def test_cli_errors_exit_2(tmp_path, capsys):
    assert main(["eval", "--detector", "reduced_yolo", "--data", str(tmp_path / "nothing")]) == 2
    assert "no such file or directory" in capsys.readouterr().err
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"xx")
    (tmp_path / "ds" / "images").mkdir(parents=True)
    (tmp_path / "ds" / "labels").mkdir()
    import cv2

    cv2.imwrite(str(tmp_path / "ds" / "images" / "a.jpg"), np.zeros((10, 10, 3), np.uint8))
    (tmp_path / "ds" / "labels" / "a.txt").write_text("")
    assert main(["eval", "--detector", "reduced_yolo", "--weights", str(bad), "--data", str(tmp_path / "ds")]) == 2
    assert "bad.pt: not a readable weights file" in capsys.readouterr().err
