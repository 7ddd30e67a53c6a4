"""The gripper as a config: loading and validation, the simulated hand against its boxes, labels that fit each
gripper (widths within its opening, pads-only contact at a labelled pose), datasets and checkpoints that
record their gripper and refuse another one."""

import json
from pathlib import Path

import numpy as np
import pybullet as p
import pytest
import torch
from conftest import assert_one_line_error, cli, sim_config
from omegaconf import OmegaConf

from vmfcontact import CONF_DIR
from vmfcontact.data.datamodule import SceneDataModule, ensure_dataset
from vmfcontact.data.scene import SceneFileError, load_scene, validate_scene
from vmfcontact.gripper import (
    FRANKA,
    Gripper,
    GripperError,
    check_same_gripper,
    gripper_from_config,
    load_gripper,
)
from vmfcontact.sim.gripper import SimHand, hand_pose
from vmfcontact.sim.objects import load_object_set
from vmfcontact.sim.pipeline import restore_scene

GRIPPERS = sorted(p.stem for p in Path(CONF_DIR, "gripper").glob("*.yaml"))
ROBOTIQ = load_gripper("robotiq_2f85")


def test_both_grippers_are_configured():
    assert GRIPPERS == ["franka", "robotiq_2f85"]


@pytest.mark.parametrize("name", GRIPPERS)
def test_gripper_configs_load_and_round_trip(name, tmp_path):
    path = Path(CONF_DIR, "gripper", f"{name}.yaml")
    g = gripper_from_config(OmegaConf.to_container(OmegaConf.load(path)))
    assert g.name == name
    assert load_gripper(name) == g
    assert load_gripper(str(path)) == g  # a user's own file, by path
    record = json.loads(json.dumps(g.to_dict()))  # what scene files and checkpoints store
    assert gripper_from_config(record) == g
    assert isinstance(g.finger_z, tuple)
    assert g.finger_z[0] < g.depth < g.finger_z[1]  # the contact line lies on the fingers


def test_the_franka_config_is_the_measured_default():
    assert load_gripper("franka") == FRANKA
    assert (FRANKA.depth, FRANKA.max_width) == (0.1034, 0.08)
    assert gripper_from_config(None) == FRANKA  # checkpoints and datasets from before the option


def test_robotiq_dimensions_are_the_data_sheets():
    assert ROBOTIQ.max_width == 0.085  # the 2F-85's stroke
    assert ROBOTIQ.palm_mesh is None  # simulated as its boxes
    assert ROBOTIQ.data_suffix == "_robotiq_2f85"


@pytest.mark.parametrize(
    "key,value,needle",
    [
        ("max_width", -0.01, "max_width must be a finite number > 0"),
        ("depth", 0.2, "must lie on the fingers"),
        ("finger_z", [0.1], "finger_z must be a pair"),
        ("palm_z", [0.0, 0.05], "must be increasing and reach the fingers' base"),
        ("finger_joint_z", 0.03, "finger_joint_z"),
        ("palm_mesh", None, "give both palm_mesh and finger_mesh"),
        ("friction", float("nan"), "friction"),
        ("fingers", 3, "unknown key(s) ['fingers']"),
        ("_target_", "os.system", "_target_ must be vmfcontact.gripper.Gripper"),
    ],
)
def test_bad_gripper_configs_name_the_key(key, value, needle):
    cfg = {**FRANKA.to_dict(), key: value}
    with pytest.raises(GripperError, match="my_hand") as e:
        gripper_from_config(cfg, "my_hand")
    assert needle in str(e.value)


def test_unknown_gripper_names_the_known_ones():
    with pytest.raises(GripperError, match=r"no such gripper \(known: \['franka', 'robotiq_2f85'\]"):
        load_gripper("schunk")


def test_another_gripper_is_refused_naming_both_unless_overridden():
    with pytest.raises(GripperError) as e:
        check_same_gripper(FRANKA, ROBOTIQ, "checkpoint x.ckpt")
    msg = str(e.value)
    assert "checkpoint x.ckpt was made for gripper 'franka', not 'robotiq_2f85'" in msg
    assert "max_width" in msg
    assert "override_gripper=true" in msg
    check_same_gripper(FRANKA, ROBOTIQ, "checkpoint x.ckpt", override=True)
    check_same_gripper(FRANKA, Gripper(), "checkpoint x.ckpt")  # equal: no error
    softer = Gripper(finger_force=80.0)  # the closing force is no part of the geometry
    check_same_gripper(FRANKA, softer, "checkpoint x.ckpt")


def _hand_frame_box(g: Gripper, k: int, opening: float) -> tuple[np.ndarray, np.ndarray]:
    """Box k of ``g.boxes`` (gripper frame) in the simulated hand's frame (x = -y, y = x of the gripper)."""
    lo, hi = g.boxes(np.array([opening]))
    lo, hi = lo[0, k], hi[0, k]
    return np.array([-hi[1], lo[0], lo[2]]), np.array([-lo[1], hi[0], hi[2]])


@pytest.mark.parametrize("name", GRIPPERS)
def test_the_simulated_hand_is_the_grippers_boxes(name):
    """pybullet's bounding box of each link equals the gripper's box (boxes: exactly; the Franka meshes:
    their bounding boxes, which the boxes are, within pybullet's 2 mm collision margin and the palm's
    3.6 mm of symmetrisation)."""
    g = load_gripper(name)
    cid = p.connect(p.DIRECT)
    try:
        hand = SimHand(cid, gripper=g)
        for opening in (0.02, g.max_width, g.max_width + 0.02):  # clipped to the opening
            hand.set_pose(np.eye(3), np.zeros(3), opening)
            assert hand.width() == pytest.approx(min(opening, g.max_width), abs=1e-9)
            for link, k in ((0, 0), (1, 1), (-1, 2)):
                lo, hi = (np.array(x) for x in p.getAABB(hand.body, link, physicsClientId=cid))
                blo, bhi = _hand_frame_box(g, k, opening)
                if g.palm_mesh is None:
                    np.testing.assert_allclose(lo, blo, atol=1e-6)
                    np.testing.assert_allclose(hi, bhi, atol=1e-6)
                else:
                    assert (lo >= blo - 0.0025).all()
                    assert (hi <= bhi + 0.0025).all()
                    assert (lo <= blo + 0.0045).all()
                    assert (hi >= bhi - 0.0045).all()
    finally:
        p.disconnect(cid)


@pytest.fixture(scope="module")
def robotiq_data(tmp_path_factory):
    """Two small scenes (sim=small) labelled for the Robotiq 2F-85."""
    root = tmp_path_factory.mktemp("robotiq")
    return ensure_dataset(root / "everyday", 2, "everyday", 0, sim_config("small"), gripper=ROBOTIQ)


def _data(name, smoke_data, robotiq_data) -> Path:
    return smoke_data["id"] if name == "franka" else robotiq_data


@pytest.mark.parametrize("name", GRIPPERS)
def test_stored_labels_fit_the_gripper(name, smoke_data, robotiq_data):
    g = load_gripper(name)
    widths = []
    for f in sorted(_data(name, smoke_data, robotiq_data).glob("scene_*.npz")):
        scene = load_scene(f)
        assert scene.gripper == g  # recorded in every file
        widths.append(scene.grasp_widths)
    widths = np.concatenate(widths)
    assert len(widths) > 50
    assert widths.max() <= g.max_width + 1e-6
    assert widths.min() > 0


def test_a_width_beyond_the_recorded_grippers_opening_is_invalid(robotiq_data):
    scene = load_scene(sorted(robotiq_data.glob("scene_*.npz"))[0])
    scene.grasp_widths[0] = 0.084  # within the 2F-85's 85 mm, beyond the Franka hand's 80
    validate_scene(scene)
    scene.meta["gripper"] = FRANKA.to_dict()
    with pytest.raises(SceneFileError, match="outside \\(0, 0.08\\] \\(gripper franka's opening\\)"):
        validate_scene(scene)


@pytest.mark.parametrize("name", GRIPPERS)
def test_at_a_labelled_pose_the_hand_touches_the_object_only_with_its_pads(name, smoke_data, robotiq_data):
    """The hand opened to the pre-grasp width at labelled grasps, then closed (the gripper's force): every
    contact with the scene is on a finger's inner face (the pad), within the finger's extent; none is on the
    palm, the finger's outside or with the floor."""
    g = load_gripper(name)
    files = sorted(_data(name, smoke_data, robotiq_data).glob("scene_*_v00.npz"))[:2]
    objects = load_object_set(
        OmegaConf.to_container(OmegaConf.load(Path(CONF_DIR, "objects/everyday.yaml")), resolve=True)
    )
    rng = np.random.default_rng(0)
    checked = 0
    for f in files:
        data = load_scene(f)
        scene = restore_scene(data, objects)
        cid = scene.client
        try:
            state = p.saveState(physicsClientId=cid)
            for i in rng.choice(len(data.grasp_widths), 4, replace=False):
                p.restoreState(state, physicsClientId=cid)
                w = float(data.grasp_widths[i])
                R, t = hand_pose(
                    data.grasp_contacts[i], data.grasp_baselines[i], data.grasp_approaches[i], w, g.depth
                )
                hand = SimHand(cid, dynamic=True, gripper=g)
                try:
                    pre = min(w + 0.02, g.max_width)
                    hand.set_pose(R, t, pre)
                    hand.hold(R, t)
                    hand.drive_fingers(0.0)
                    for _ in range(120):
                        p.stepSimulation(physicsClientId=cid)
                    q = [p.getJointState(hand.body, j, physicsClientId=cid)[0] for j in (0, 1)]
                    pose_t, pose_q = p.getBasePositionAndOrientation(hand.body, physicsClientId=cid)
                    Rh = np.array(p.getMatrixFromQuaternion(pose_q)).reshape(3, 3)
                    touches = [
                        pt
                        for b in scene.statics
                        for pt in p.getContactPoints(hand.body, b, physicsClientId=cid)
                    ]
                    assert not touches, "the hand touches the floor"
                    obj = [
                        pt
                        for b in scene.bodies
                        for pt in p.getContactPoints(hand.body, b, physicsClientId=cid)
                    ]
                    assert obj, "the closed fingers touch nothing"
                    for pt in obj:
                        link = pt[3]
                        assert link in (0, 1), f"link {link} (the palm) touches the object"
                        local = Rh.T @ (np.array(pt[5]) - np.array(pose_t))  # on the hand, hand frame
                        side = 1.0 if link == 0 else -1.0  # the +y and -y fingers
                        assert side * local[1] == pytest.approx(q[link], abs=0.003)  # on the inner face
                        assert g.finger_z[0] - 0.002 <= local[2] <= g.finger_z[1] + 0.002
                        assert abs(local[0]) <= g.finger_half_width + 0.002
                    checked += 1
                finally:
                    hand.remove()
        finally:
            scene.close()
    assert checked == 4 * len(files)


def test_generate_refuses_a_folder_labelled_for_another_gripper(robotiq_data, tmp_path):
    from vmfcontact.generate import GenerateError, run

    manifest = json.loads((robotiq_data / "dataset.json").read_text())
    assert manifest["gripper"]["name"] == "robotiq_2f85"
    cfg = {
        "objects": "everyday",
        "out_dir": str(robotiq_data),
        "num_scenes": 3,
        "start_index": 0,
        "seed": 0,
        "workers": 1,
        "validate": None,
        "compress": False,
        "progress": False,
        "sim": manifest["sim"],
        "gripper": FRANKA.to_dict(),
    }
    cfg["objects"] = manifest["objects"]
    with pytest.raises(GenerateError, match="made for gripper 'robotiq_2f85', not 'franka'.*another out_dir"):
        run(cfg)
    assert len(list(robotiq_data.glob("scene_*.npz"))) == 2 * manifest["sim"]["num_views"]  # nothing lost


def test_training_data_of_another_gripper_is_refused(robotiq_data):
    dm = SceneDataModule(
        str(robotiq_data), val_fraction=0.0, test_fraction=0.0, num_points=256, gripper=FRANKA
    )
    with pytest.raises(GripperError, match="scene file .* made for gripper 'robotiq_2f85', not 'franka'"):
        dm.setup("fit")
    ok = SceneDataModule(
        str(robotiq_data), val_fraction=0.0, test_fraction=0.0, num_points=256, gripper=ROBOTIQ
    )
    ok.setup("fit")
    assert len(ok.splits["train"]) == len(list(robotiq_data.glob("scene_*.npz")))


@pytest.fixture(scope="module")
def robotiq_ckpt(tmp_path_factory):
    """An untrained smoke-preset checkpoint for the Robotiq 2F-85 (the stored config and weights are what
    matter here)."""
    from test_train import compose_cfg

    from vmfcontact.checkpoint import build_model

    out = tmp_path_factory.mktemp("robotiq_ckpt")
    cfg = compose_cfg(["experiment=smoke", "gripper=robotiq_2f85", "logger=none"], out)
    model, _ = build_model(cfg)
    path = out / "last.ckpt"
    torch.save(
        {
            "vmfcontact_config": OmegaConf.to_container(cfg, resolve=True),
            "state_dict": {f"model.{k}": v for k, v in model.state_dict().items()},
            "global_step": 0,
        },
        path,
    )
    return path


def test_a_checkpoint_records_its_gripper(robotiq_ckpt, smoke_ckpt):
    from vmfcontact.predict import GraspPredictor

    pred = GraspPredictor.from_checkpoint(robotiq_ckpt)
    assert pred.gripper == ROBOTIQ
    assert pred.model.heads.max_width == 0.085  # the width head spans the 2F-85's opening
    assert GraspPredictor.from_checkpoint(smoke_ckpt).gripper == FRANKA
    with pytest.raises(GripperError, match="made for gripper 'robotiq_2f85', not 'franka'"):
        GraspPredictor.from_checkpoint(robotiq_ckpt, gripper=FRANKA)
    forced = GraspPredictor.from_checkpoint(robotiq_ckpt, gripper=FRANKA, override_gripper=True)
    assert forced.gripper == FRANKA


def test_predicted_poses_use_the_grippers_depth(robotiq_ckpt, smoke_data):
    from vmfcontact.predict import GraspPredictor

    scene = load_scene(sorted(smoke_data["id"].glob("scene_*.npz"))[0])
    g = GraspPredictor.from_checkpoint(robotiq_ckpt).predict(scene.points, scene.normals, table_height=0.0)
    origin = g.contacts + 0.5 * g.widths[:, None] * g.baselines - ROBOTIQ.depth * g.approaches
    np.testing.assert_allclose(g.poses[:, :3, 3], origin, atol=1e-5)


def test_clearing_with_another_gripper_is_a_one_line_error(robotiq_ckpt):
    proc = cli("vmfcontact.clear", f"ckpt={robotiq_ckpt}", "gripper=franka", "rounds=1", "out=null")
    assert_one_line_error(proc, "robotiq_2f85", "franka", "override_gripper=true")


def test_the_oracle_clears_with_the_robotiq_hand():
    from test_clear import SMALL_CAMERA

    from vmfcontact.clear import OraclePolicy
    from vmfcontact.sim.clearing import ClearingConfig, run_clearing
    from vmfcontact.sim.pipeline import GenConfig

    everyday = load_object_set(
        OmegaConf.to_container(OmegaConf.load(Path(CONF_DIR, "objects/everyday.yaml")), resolve=True)
    )
    cfg = ClearingConfig(
        objects_per_round=3,
        sim=GenConfig.from_dict({"camera": SMALL_CAMERA, "labels": {"pairs_per_object": 8}}),
        gripper=ROBOTIQ,
    )
    res = run_clearing(OraclePolicy(gripper=ROBOTIQ), everyday, cfg, rounds=2, seed=0)
    assert res["attempts"] >= 3
    assert res["success_rate"] >= 0.8
    assert res["config"]["gripper"]["name"] == "robotiq_2f85"


@pytest.mark.parametrize("name", GRIPPERS)
def test_check_gripper_shows_pads_at_the_contacts_and_the_palm_clear(name, tmp_path):
    """``python -m vmfcontact.check_gripper``: at the best labelled grasps, with the fingers closed to the
    grasp's width, both pads sit at the object (pybullet's ~2 mm margin reads as a small overlap) and the palm
    keeps the labels' 4 mm collision margin; the picture has two 320 x 320 views per grasp."""
    from hydra import compose, initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra
    from PIL import Image

    from vmfcontact.check_gripper import check_gripper

    GlobalHydra.instance().clear()
    with initialize_config_dir(config_dir=CONF_DIR, version_base="1.3"):
        cfg = compose(
            "check_gripper", [f"gripper={name}", "sim=small", f"out={tmp_path / 'check.png'}", "grasps=2"]
        )
    GlobalHydra.instance().clear()
    res = check_gripper(OmegaConf.to_container(cfg, resolve=True))
    assert res["gripper"] == name
    assert len(res["grasps"]) == 2
    for r in res["grasps"]:
        assert r["width_m"] <= load_gripper(name).max_width
        assert r["palm_clearance_m"] >= 0.0035
        for gap in r["finger_gaps_m"]:
            assert -0.004 <= gap <= 0.001
    assert Image.open(res["out"]).size == (4 * 320, 320)


def test_check_gripper_cli_rejects_an_unknown_gripper():
    proc = cli("vmfcontact.check_gripper", "gripper=schunk")
    assert proc.returncode != 0
    assert "schunk" in proc.stderr
    assert "robotiq_2f85" in proc.stderr  # Hydra lists the available options


def test_trainings_clearing_check_runs_both_policies_with_the_runs_gripper(robotiq_ckpt, tmp_path):
    """``train.py clearing.rounds=N``: the model and the oracle clear with the run's gripper (the oracle's
    hand; the model's checkpoint is checked against it), a gripper given on the command line included."""
    from vmfcontact.train import clearing_check

    own = {**ROBOTIQ.to_dict()}  # as composed by the run (e.g. with gripper.* overrides)
    clear_cfg = OmegaConf.create({"rounds": 1, "objects": "everyday", "layout": "packed", "seed": 0})
    rows = clearing_check(robotiq_ckpt, clear_cfg, tmp_path, own)
    assert set(rows) == {"model", "oracle"}
    for name in ("model", "oracle"):
        r = json.loads((tmp_path / f"clear_{name}.json").read_text())
        assert r["gripper"] == "robotiq_2f85"
        assert r["config"]["gripper"]["max_width"] == 0.085
        assert r["layout"] == "packed"  # the run's clearing.layout reaches the clear CLI
    assert rows["oracle"]["attempts"] >= 1


def test_the_labels_widest_pair_is_the_grippers_opening_unless_narrower():
    from vmfcontact.sim.labels import LabelConfig, label_max_width

    assert label_max_width(LabelConfig(), FRANKA) == 0.08
    assert label_max_width(LabelConfig(), ROBOTIQ) == 0.085
    assert label_max_width(LabelConfig(max_width=0.05), ROBOTIQ) == 0.05
    with pytest.raises(GripperError, match="labels.max_width=0.09 m is wider than gripper franka's opening"):
        label_max_width(LabelConfig(max_width=0.09), FRANKA)


def test_the_pregrasp_opening_is_the_full_opening_or_the_width_plus_the_clearance():
    g = FRANKA
    w = np.array([[0.01, 0.05], [0.07, 0.08]])
    np.testing.assert_array_equal(g.pregrasp_opening(w), np.full((2, 2), g.max_width))  # VGN: fully open
    np.testing.assert_allclose(g.pregrasp_opening(w, 0.02), [[0.03, 0.07], [0.08, 0.08]])
    np.testing.assert_allclose(g.pregrasp_opening(w, 0.0), w)
    assert g.pregrasp_opening(0.03, 0.02).shape == ()
    for bad in (-0.01, float("nan"), float("inf")):
        with pytest.raises(ValueError, match="pregrasp_clearance"):
            g.pregrasp_opening(w, bad)
