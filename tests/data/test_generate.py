"""Dataset generation: reproducible from the seed, labelled from the renderer's truth, in the promised layouts."""

from __future__ import annotations

import json

import pytest

from convoy.data.generate import TEST, TRAIN, conditions_named, generate
from convoy.data.reader import read_dataset


@pytest.mark.parametrize("kind", ["third-person", "overlay"])
def test_training_kinds_are_reproducible(tmp_path, kind):
    a = generate(kind, 6, 3, tmp_path / "a", scene_size=3)
    b = generate(kind, 6, 3, tmp_path / "b", scene_size=3)
    assert a["stats"] == b["stats"] and a["stats"]["images"] == 6
    for name in sorted(p.name for p in (tmp_path / "a" / "labels").iterdir()):
        assert (tmp_path / "a" / "labels" / name).read_text() == (tmp_path / "b" / "labels" / name).read_text()
    assert set(a["stats"]["appearance"]) <= set(TRAIN.appearances)
    samples = read_dataset(tmp_path / "a")
    assert len(samples) == 6 and any(s.boxes for s in samples)


def test_first_person_marks_a_robot_leaving_the_image_as_dont_care(tmp_path):
    m = generate("first-person", 40, 200, tmp_path / "fp")  # validation seed 200's first sequence
    samples = read_dataset(tmp_path / "fp")
    dont_care = [s for s in samples if s.dont_care]
    assert m["stats"]["dont_care"] == len(dont_care) > 0
    for s in dont_care:
        assert s.truth is None and len(s.dont_care) == 1
        x0, y0, x1, y1 = s.dont_care[0].xyxy()
        assert min(x0, y0) < 0.01 or max(x1, y1) > 0.99 or s.dont_care[0].w * 320 < 3  # at an edge, or tiny


def test_first_person_sequences_in_yolo_and_mot_layouts(tmp_path):
    m = generate("first-person", 20, 7, tmp_path / "fp", sequence_length=10)
    assert m["sequences"] and m["sequence_names"] == ["fp7-000", "fp7-001"]
    assert set(m["stats"]["appearance"]) == {"aqua-sensor-pack"}
    assert set(m["stats"]["water"]) <= set(TEST.water_types)
    assert not set(TEST.water_types) & set(TRAIN.water_types)
    yolo = read_dataset(tmp_path / "fp")
    assert [(s.sequence, s.frame) for s in yolo[:2]] == [("fp7-000", 1), ("fp7-000", 2)]
    motd = read_dataset(tmp_path / "fp" / "mot")
    assert [bool(s.boxes) for s in motd] == [bool(s.boxes) for s in yolo]
    for a, b in zip(motd, yolo, strict=True):
        if a.boxes:
            assert a.boxes[0].iou(b.boxes[0]) > 0.95
    manifest = json.loads((tmp_path / "fp" / "manifest.json").read_text())
    assert (
        manifest["seed"] == 7
        and manifest["version"] == 2
        and manifest["conditions"]["appearances"] == ["aqua-sensor-pack"]
    )


def test_refuses_to_overwrite_and_bad_arguments(tmp_path):
    generate("third-person", 1, 0, tmp_path / "d")
    with pytest.raises(ValueError, match="already holds a dataset"):
        generate("third-person", 1, 0, tmp_path / "d")
    with pytest.raises(ValueError, match="kind must be one of"):
        generate("aerial", 1, 0, tmp_path / "e")
    with pytest.raises(ValueError, match="count must be ≥ 1"):
        generate("overlay", 0, 0, tmp_path / "f")


def test_cli_appearance_narrows_the_table_and_is_recorded(tmp_path):
    from convoy.cli.main import main

    out = tmp_path / "pack"
    rc = main(
        [
            "dataset",
            "generate",
            "--kind",
            "first-person",
            "--conditions",
            "train",
            "--appearance",
            "aqua-sensor-pack",
            "--count",
            "10",
            "--seed",
            "4",
            "--out",
            str(out),
            "--sequence-length",
            "5",
        ]
    )
    assert rc == 0
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["conditions"]["appearances"] == ["aqua-sensor-pack"]
    assert set(manifest["conditions"]["water_types"]) == set(TRAIN.water_types)
    assert manifest["command"].endswith("--appearance aqua-sensor-pack")


def test_cli_unknown_appearance_exits_2(tmp_path, capsys):
    from convoy.cli.main import main

    with pytest.raises(SystemExit) as e:
        main(
            [
                "dataset",
                "generate",
                "--kind",
                "overlay",
                "--appearance",
                "aqua-pink",
                "--count",
                "1",
                "--seed",
                "0",
                "--out",
                str(tmp_path / "x"),
            ]
        )
    assert e.value.code == 2 and "aqua-pink" in capsys.readouterr().err


def test_train_wide_conditions_draw_continuum_water_away_from_the_test_types(tmp_path):
    from convoy.data.convoy_views import generate_convoy_views

    m = generate("third-person", 8, 5, tmp_path / "wide", conditions=conditions_named("train-wide"), scene_size=2)
    waters = set(m["stats"]["water"])
    assert waters and all("~" in w for w in waters) and not waters & set(TEST.water_types)
    assert m["conditions"]["water_continuum"] is True
    with pytest.raises(ValueError, match="draw from the continuum"):
        generate_convoy_views(4, 0, tmp_path / "cv", conditions="train-wide")


def test_close_third_person_views_draw_the_robot_near_and_wide(tmp_path):
    from convoy.cli.main import main

    out = tmp_path / "close"
    argv = ["dataset", "generate", "--kind", "third-person", "--range-m", "0.6,1.2", "--count", "24", "--seed", "5"]
    assert main([*argv, "--out", str(out)]) == 0
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["conditions"]["range_m"] == [0.6, 1.2] and "--range-m 0.6,1.2" in manifest["command"]
    close = [b.w for s in read_dataset(out) for b in s.boxes]
    generate("third-person", 24, 5, tmp_path / "usual")
    usual = [b.w for s in read_dataset(tmp_path / "usual") for b in s.boxes]
    assert len(close) >= 12 and len(usual) >= 12
    assert sorted(close)[len(close) // 2] > 0.4 > sorted(usual)[len(usual) // 2]  # median widths
    assert max(close) > 0.8  # robots nearly as wide as the image


def test_light_and_snow_ranges_can_be_widened_beyond_a_table(tmp_path):
    from convoy.cli.main import main

    out = tmp_path / "deep"
    argv = ["dataset", "generate", "--kind", "first-person", "--conditions", "train-wide", "--count", "60"]
    extra = [
        "--camera-depth-m",
        "18,21",
        "--floor-depth-m",
        "25,26",
        "--marine-snow",
        "3,3.5",
        "--sequence-length",
        "20",
    ]
    assert main([*argv, "--seed", "4", "--out", str(out), *extra]) == 0
    m = json.loads((out / "manifest.json").read_text())
    assert m["conditions"]["camera_depth_m"] == [18.0, 21.0] and m["conditions"]["marine_snow"] == [3.0, 3.5]
    assert "--camera-depth-m 18,21 --floor-depth-m 25,26 --marine-snow 3,3.5" in m["command"]
    depths = [c["depth_m"] for c in m["sequence_conditions"].values()]
    assert len(depths) == 3 and all(18.0 <= d <= 21.0 for d in depths)  # the train table's camera stays above 14 m


@pytest.mark.parametrize("kind", ["third-person", "overlay"])
def test_negatives_share_sets_how_many_frames_are_robot_free(tmp_path, kind):
    from convoy.cli.main import main

    argv = ["dataset", "generate", "--kind", kind, "--conditions", "train-wide", "--count", "30", "--seed", "7"]
    assert main([*argv, "--negatives", "1", "--out", str(tmp_path / "all")]) == 0
    m = json.loads((tmp_path / "all" / "manifest.json").read_text())
    assert m["stats"]["without_robot"] == 30 and m["conditions"]["negatives"] == 1.0
    assert "--negatives 1.0" in m["command"]
    assert all(not s.boxes for s in read_dataset(tmp_path / "all"))
    assert main([*argv, "--negatives", "0", "--out", str(tmp_path / "none")]) == 0
    # with no robot-free draw, a frame is robot-free only when the robot is out of view or too small
    m = json.loads((tmp_path / "none" / "manifest.json").read_text())
    assert m["stats"]["with_robot"] >= 20


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--kind", "third-person", "--range-m", "far"], "--range-m must be MIN,MAX in metres"),
        (["--kind", "third-person", "--range-m", "1.2,0.4"], "range_m must be two ranges 0 < MIN ≤ MAX"),
        (["--kind", "overlay", "--range-m", "0.4,1.2"], "--range-m is for --kind third-person"),
        (["--kind", "convoy", "--range-m", "0.4,1.2"], "--range-m is for --kind third-person"),
        (["--kind", "overlay", "--heading", "behind"], "--heading is for --kind third-person"),
        (["--kind", "first-person", "--camera-depth-m", "deep"], "--camera-depth-m must be MIN,MAX in metres"),
        (["--kind", "overlay", "--marine-snow", "3,1"], "marine_snow must be two values 0 ≤ MIN ≤ MAX, got (3.0, 1.0)"),
        (["--kind", "convoy", "--floor-depth-m", "10,20"], "--floor-depth-m is for --kind third-person or overlay"),
        (["--kind", "first-person", "--negatives", "0.5"], "--negatives is for --kind third-person or overlay"),
        (["--kind", "overlay", "--negatives", "1.5"], "negatives must be a share 0 ≤ SHARE ≤ 1, got 1.5"),
    ],
)
def test_cli_bad_range_is_one_line_and_exit_2(tmp_path, capsys, extra, message):
    from convoy.cli.main import main

    rc = main(["dataset", "generate", *extra, "--count", "2", "--seed", "0", "--out", str(tmp_path / "x")])
    err = capsys.readouterr().err
    assert rc == 2 and message in err and len(err.strip().splitlines()) == 1, err


def test_behind_views_face_the_robot_away_from_the_camera(tmp_path, monkeypatch):
    import math

    import convoy.data.generate as gen

    seen: list[tuple[float, float]] = []
    view, target = gen._view, gen._target

    def spy_view(scene, rng):
        cam, yaw, pitch = view(scene, rng)
        seen.append((yaw, math.nan))
        return cam, yaw, pitch

    def spy_target(scene, pos, yaw, pitch, roll, rng):
        seen[-1] = (seen[-1][0], yaw)
        return target(scene, pos, yaw, pitch, roll, rng)

    monkeypatch.setattr(gen, "_view", spy_view)
    monkeypatch.setattr(gen, "_target", spy_target)
    for heading, bound in (("behind", 0.5), ("any", math.pi)):
        seen.clear()
        generate("third-person", 40, 6, tmp_path / heading, conditions_named("train", heading=heading))
        offsets = [math.remainder(robot - cam, 2 * math.pi) for cam, robot in seen if not math.isnan(robot)]
        assert len(offsets) >= 30 and max(abs(o) for o in offsets) <= bound
        if heading == "any":
            assert max(abs(o) for o in offsets) > 1.5  # some robots face the camera
    with pytest.raises(ValueError, match="heading must be one of any, behind"):
        conditions_named("train", heading="sideways")
