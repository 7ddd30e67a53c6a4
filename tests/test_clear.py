"""The clearing benchmark and the gripper geometry it rests on (pybullet, the Franka hand)."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pybullet as p
import pytest
import torch
from conftest import sim_config
from test_train import ROOT

from vmfcontact import CONF_DIR
from vmfcontact.clear import ModelPolicy, OraclePolicy, RandomPolicy
from vmfcontact.grasp import contact_grasp_to_pose, pose_to_contact_grasp
from vmfcontact.sim.clearing import ClearingConfig, run_clearing
from vmfcontact.sim.gripper import SimHand, grasp_and_lift, hand_pose, hand_pose_from_grasp_pose
from vmfcontact.sim.objects import load_object_set
from vmfcontact.sim.pipeline import GenConfig
from vmfcontact.sim.scene import add_floor, new_client

SMALL_CAMERA = sim_config("small")["camera"]  # conf/sim/small.yaml's 320 x 240 camera


def test_pose_to_contact_to_pose_round_trip():
    from scipy.spatial.transform import Rotation

    rng = np.random.default_rng(0)
    pose = np.tile(np.eye(4), (64, 1, 1))
    pose[:, :3, :3] = Rotation.random(64, random_state=rng).as_matrix()
    pose[:, :3, 3] = rng.normal(size=(64, 3)) * 0.3
    w = torch.from_numpy(rng.uniform(0, 0.08, 64))
    c, b, a = pose_to_contact_grasp(torch.from_numpy(pose), w)
    np.testing.assert_allclose(contact_grasp_to_pose(c, b, a, w).numpy(), pose, atol=1e-12)


def test_grasp_pose_and_sim_hand_frame_agree():
    rng = np.random.default_rng(1)
    for _ in range(20):
        c, b = rng.normal(size=3), rng.normal(size=3)
        b /= np.linalg.norm(b)
        a = np.cross(b, rng.normal(size=3))
        w = rng.uniform(0.0, 0.08)
        pose = contact_grasp_to_pose(*(torch.from_numpy(x) for x in (c, b, a, np.array(w)))).numpy()
        R1, t1 = hand_pose_from_grasp_pose(pose)
        R2, t2 = hand_pose(c, b, a, w)
        np.testing.assert_allclose(R1, R2, atol=1e-12)
        np.testing.assert_allclose(t1, t2, atol=1e-12)


def _box_world(size):
    cid = new_client()
    p.setTimeStep(1 / 240, physicsClientId=cid)
    floor = add_floor(cid)
    he = [s / 2 for s in size]
    col = p.createCollisionShape(p.GEOM_BOX, halfExtents=he, physicsClientId=cid)
    box = p.createMultiBody(0.1, col, -1, basePosition=[0.15, 0.15, he[2]], physicsClientId=cid)
    p.changeDynamics(box, -1, lateralFriction=1.0, physicsClientId=cid)
    return cid, floor, box


def test_gripper_at_a_correct_contact_grasp_closes_on_a_box_without_collision():
    size = (0.04, 0.07, 0.05)  # m: grasped across x (4 cm), 7 cm deep along y
    cid, floor, box = _box_world(size)
    try:
        centre = np.array([0.15, 0.15, 0.03])
        c, b, a, w = centre - [0.02, 0, 0], np.array([1.0, 0, 0]), np.array([0, 0, -1.0]), 0.04  # from above
        pose = contact_grasp_to_pose(*(torch.tensor(x, dtype=torch.float64) for x in (c, b, a, w))).numpy()
        R, t = hand_pose_from_grasp_pose(pose)
        hand = SimHand(cid, dynamic=True)
        hand.set_pose(R, t, 0.06)  # opened to the pre-grasp width
        assert not hand.collides([box, floor])
        gap = min(pt[8] for pt in p.getClosestPoints(hand.body, box, 0.05, physicsClientId=cid))
        assert (
            0.005 < gap < 0.0105
        )  # 1 cm a side (less pybullet's few-mm contact margin on the finger meshes)
        # the contact-grasp convention matters: the Contact-GraspNet rotation used as the hand's collides
        hand.set_pose(pose[:3, :3], t, 0.06)
        assert hand.collides([box])
        # too narrow an opening collides too
        hand.set_pose(R, t, 0.03)
        assert hand.collides([box])
        held = grasp_and_lift(cid, hand, R, t, 0.06, [box])
        assert held == box
        assert hand.width() == pytest.approx(0.04, abs=3e-3)  # the fingers stopped on the box's faces
    finally:
        p.disconnect(cid)


@pytest.fixture(scope="module")
def everyday():
    from omegaconf import OmegaConf

    return load_object_set(
        OmegaConf.to_container(OmegaConf.load(Path(CONF_DIR, "objects/everyday.yaml")), resolve=True)
    )


def _cfg(n=3):
    return ClearingConfig(
        objects_per_round=n,
        sim=GenConfig.from_dict({"camera": SMALL_CAMERA, "labels": {"pairs_per_object": 8}}),
    )


def test_clearing_config_keeps_the_sim_settings_it_is_given():
    sim = GenConfig.from_dict({"camera": SMALL_CAMERA, "scene": {"min_objects": 2, "max_objects": 6}})
    cfg = ClearingConfig(objects_per_round=3, sim=sim)
    assert cfg.sim is sim
    assert (sim.scene.min_objects, sim.scene.max_objects) == (2, 6)
    rounds = cfg.round_sim()  # every round's scene has objects_per_round objects
    assert (rounds.scene.min_objects, rounds.scene.max_objects) == (3, 3)
    assert rounds.camera == sim.camera


def _check_protocol(res, cfg):
    assert 0.0 <= res["success_rate"] <= 1.0
    assert 0.0 <= res["clearing_rate"] <= 1.0
    for r in res["round_records"]:
        outcomes = [a["outcome"] for a in r["attempts"]]
        assert r["cleared"] == outcomes.count("held")
        assert r["num_placed"] == len(r["placed"]) <= cfg.objects_per_round
        assert r["cleared"] + len(r["escaped"]) + r["left"] == r["num_placed"]
        assert r["end"] in ("cleared", "no_proposal", "failures", "max_attempts")
        run = 0
        for o in outcomes:
            run = 0 if o == "held" else run + 1
            assert run <= cfg.max_consecutive_failures
        assert (r["end"] == "cleared") == (r["left"] == 0)
        assert (r["end"] == "failures") == (run == cfg.max_consecutive_failures and r["left"] > 0)
    return res


def test_oracle_beats_random_and_the_model_completes(everyday, smoke_ckpt):
    from vmfcontact.predict import GraspPredictor

    cfg = _cfg()
    oracle = _check_protocol(run_clearing(OraclePolicy(), everyday, cfg, rounds=2, seed=0), cfg)
    rand = _check_protocol(run_clearing(RandomPolicy(), everyday, cfg, rounds=2, seed=0), cfg)
    model = _check_protocol(
        run_clearing(
            ModelPolicy(
                GraspPredictor.from_checkpoint(smoke_ckpt),
                "certainty",
                min_score=0.0,
                collision_check=False,
            ),
            everyday,
            cfg,
            rounds=2,
            seed=0,
        ),
        cfg,
    )
    print(
        "\nclearing (everyday, 2 rounds x 3): oracle "
        f"{oracle['success_rate']:.2f}/{oracle['clearing_rate']:.2f}, "
        f"random {rand['success_rate']:.2f}/{rand['clearing_rate']:.2f}, "
        f"smoke model {model['success_rate']:.2f}/{model['clearing_rate']:.2f} (success/clearing)"
    )
    assert oracle["success_rate"] > rand["success_rate"]
    assert oracle["clearing_rate"] > rand["clearing_rate"]
    assert oracle["clearing_rate"] >= 0.5
    assert model["attempts"] >= 2
    assert model["policy"] == "model[certainty|top50][no collision check]"
    assert all(a["certainty"] is not None for r in model["round_records"] for a in r["attempts"])


def test_rounds_are_reproducible_from_the_seed(everyday, smoke_ckpt):
    from vmfcontact.predict import GraspPredictor

    cfg = _cfg(2)
    policy = ModelPolicy(GraspPredictor.from_checkpoint(smoke_ckpt), min_score=0.0)
    strip = lambda res: [{k: v for k, v in r.items() if k != "seconds"} for r in res["round_records"]]  # noqa: E731
    a, b = (run_clearing(policy, everyday, cfg, rounds=1, seed=5) for _ in range(2))
    assert strip(a) == strip(b)
    c = run_clearing(RandomPolicy(), everyday, cfg, rounds=2, seed=6)
    assert (
        strip(c)[0]["placed"] != strip(c)[1]["placed"] or strip(c)[0]["attempts"] != strip(c)[1]["attempts"]
    )


def test_cli_writes_json_and_frames_and_rejects_bad_options(tmp_path):
    out, gif = tmp_path / "clear.json", tmp_path / "round.png"
    cmd = [
        sys.executable,
        "-m",
        "vmfcontact.clear",
        "policy=oracle",
        "rounds=1",
        "objects_per_round=2",
        "layout=packed",
        f"out={out}",
        f"frames={gif}",
        "sim=small",
    ]
    r = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT)
    assert r.returncode == 0, r.stderr[-2000:]
    res = json.loads(out.read_text())
    assert res["policy"] == "oracle"
    assert res["layout"] == "packed"
    assert res["rounds"] == 1
    assert "| oracle | everyday | packed | 1 |" in r.stdout
    assert gif.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    for bad, msg in (
        ("policy=greedy", "policy must be one of"),
        ("layout=heap", "layout must be 'pile' or 'packed'"),
        ("scene=heap", "layout must be 'pile' or 'packed'"),  # the option's earlier name, still read
        ("sort=entropy", "sort must be one of"),
        ("colour=red", "colour"),
    ):
        extra = ["ckpt=missing.ckpt"] if bad.startswith("sort") else []
        r = subprocess.run(
            [sys.executable, "-m", "vmfcontact.clear", "rounds=1", bad, *extra],
            capture_output=True,
            text=True,
            cwd=ROOT,
        )
        assert r.returncode != 0, (bad, r.stderr[-500:])
        assert msg in r.stdout + r.stderr, (bad, r.stderr[-500:])
    r = subprocess.run(
        [sys.executable, "-m", "vmfcontact.clear", "ckpt=missing.ckpt", "rounds=1"],
        capture_output=True,
        text=True,
        cwd=ROOT,
    )
    assert r.returncode != 0
    assert "checkpoint missing.ckpt does not exist" in r.stderr


def _first_draw(pred, scene):
    """The grasps a ModelPolicy predicts for ``scene`` on its first draw from ``default_rng(0)``."""
    return pred.predict(
        scene.points,
        scene.normals,
        viewpoint=scene.camera_pose[:3, 3],
        table_height=0.0,
        seed=int(np.random.default_rng(0).integers(2**31)),
    )


def test_model_policy_ranks_certainty_within_the_score_pool(smoke_ckpt, smoke_data):
    from vmfcontact.data.scene import load_scene
    from vmfcontact.predict import GraspPredictor
    from vmfcontact.sim.clearing import Observation

    pred = GraspPredictor.from_checkpoint(smoke_ckpt)
    scene = load_scene(sorted(smoke_data["id"].glob("scene_*.npz"))[0])
    obs = Observation(scene.points, scene.normals, scene.point_object_ids, scene.camera_pose, scene=None)
    policy = ModelPolicy(pred, "certainty", top_k=5, pool=20, collision_check=False)  # the ranking alone
    g = _first_draw(pred, scene)
    pool = g.ranked("score")[:20]
    allowed = {tuple(c) for c in pool.ranked("certainty").contacts[:5]}
    everything_best = {tuple(c) for c in g.ranked("certainty").contacts[:5]}
    picks = {tuple(policy.propose(obs, np.random.default_rng(0)).contacts[0]) for _ in range(3)}
    assert len(picks) == 1
    assert picks <= allowed  # same rng, same pick; among the 5 most certain of the 20 best
    unpooled = ModelPolicy(pred, "certainty", top_k=5, pool=None, collision_check=False).propose(
        obs, np.random.default_rng(0)
    )
    assert tuple(unpooled.contacts[0]) in everything_best  # without a pool: among the 5 most certain of all
    with pytest.raises(ValueError, match="pool"):
        ModelPolicy(pred, "certainty", top_k=10, pool=5)


def test_model_policy_ranks_by_score_only_the_certain_part_of_the_pool(smoke_ckpt, smoke_data):
    from vmfcontact.data.scene import load_scene
    from vmfcontact.predict import GraspPredictor
    from vmfcontact.sim.clearing import Observation

    pred = GraspPredictor.from_checkpoint(smoke_ckpt)
    assert pred.has_flow
    scene = load_scene(sorted(smoke_data["id"].glob("scene_*.npz"))[0])
    obs = Observation(scene.points, scene.normals, scene.point_object_ids, scene.camera_pose, scene=None)
    policy = ModelPolicy(pred, "score", top_k=3, pool=20, collision_check=False, certain_fraction=0.5)
    assert policy.name == "model[score][certain 0.5 of top20][no collision check]"
    g = _first_draw(pred, scene)
    pool = g.ranked("score")[:20]
    gated = pool[pool.certainty >= np.median(pool.certainty)]  # the more certain half of the 20 best
    got = policy.candidates(obs, np.random.default_rng(0))
    np.testing.assert_array_equal(got.contacts, gated.contacts)
    assert len(got) == 10
    allowed = {tuple(c) for c in gated.ranked("score").contacts[:3]}
    assert tuple(policy.propose(obs, np.random.default_rng(0)).contacts[0]) in allowed  # the same first draw
    for bad in (1.5, 0.0, "half", True):
        with pytest.raises(ValueError, match="certain_fraction"):
            ModelPolicy(pred, certain_fraction=bad)
    assert ModelPolicy(pred, pool=None, certain_fraction=0.25).name == "model[score][certain 0.25 of all]"
    no_flow = GraspPredictor.from_checkpoint(smoke_ckpt)
    no_flow.model.flow = None
    with pytest.raises(ValueError, match="a model with a flow"):
        ModelPolicy(no_flow, certain_fraction=0.5)


def test_the_oracle_checks_its_grasps_at_the_opening_the_protocol_executes():
    from omegaconf import OmegaConf

    from vmfcontact.clear import make_policy

    cfg = OmegaConf.to_container(OmegaConf.load(Path(CONF_DIR, "clear.yaml")))
    cfg["sim"] = OmegaConf.to_container(OmegaConf.load(Path(CONF_DIR, "sim/default.yaml")))
    assert cfg["protocol"]["pregrasp_clearance"] is None and ClearingConfig().pregrasp_clearance is None
    assert cfg["sim"]["labels"]["pregrasp_clearance"] == 0.02  # the training labels' check
    cfg["sim"]["labels"]["collision_margin"] = 0.006
    oracle = make_policy({**cfg, "policy": "oracle"})
    assert oracle.labels.pregrasp_clearance is None  # fully open, as the hand comes in
    assert oracle.labels.pairs_per_object == 16 and oracle.labels.collision_margin == 0.006  # the rest: sim's
    cfg["protocol"]["pregrasp_clearance"] = 0.03
    assert make_policy({**cfg, "policy": "oracle"}).labels.pregrasp_clearance == 0.03
    with pytest.raises(ValueError, match="sim.labels"):
        make_policy({**cfg, "policy": "oracle", "sim": {**cfg["sim"], "labels": {"bogus": 1}}})


def test_the_stage_density_ablation_needs_a_model_with_one(smoke_ckpt):
    from vmfcontact.clear import make_policy

    cfg = {"policy": "model", "ckpt": str(smoke_ckpt), "sort": "score", "top_k": 10, "min_score": 0.0}
    assert make_policy(cfg).predictor.model.stage_flow is None  # a model trained without one
    with pytest.raises(ValueError, match="no stage density"):
        make_policy({**cfg, "stage_density": False})
    r = subprocess.run(  # the CLI takes the option (no config group of that name)
        [sys.executable, "-m", "vmfcontact.clear", f"ckpt={smoke_ckpt}", "stage_density=false", "rounds=1"],
        capture_output=True,
        text=True,
        cwd=ROOT,
    )
    assert r.returncode != 0
    assert "stage_density=false: the checkpoint has no stage density" in r.stderr, r.stderr[-1000:]


def _labelled_round(objects, cfg):
    """Round 0 of seed 3 (the caller closes the scene) and its collision-free labelled grasps."""
    from vmfcontact.sim.clearing import open_round
    from vmfcontact.sim.labels import LabelConfig, label_grasps

    scene, _, rng = open_round(objects, cfg, seed=3, index=0)
    try:
        hand = SimHand(scene.client)
        try:
            acc, _ = label_grasps(scene, LabelConfig(pairs_per_object=8), rng, hand)
        finally:
            hand.remove()
    except BaseException:
        scene.close()
        raise
    return scene, acc


def test_trial_grasps_match_attempts_on_fresh_copies_and_leave_the_pile_as_it_was(everyday):
    """Each trial (save, attempt, restore) has the outcome the same grasp has on a freshly built copy of the
    round's pile, and the pile ends where it started: so trials of many grasps are trials of one pile."""
    from vmfcontact.grasp import Grasps
    from vmfcontact.sim.clearing import attempt_grasp, open_round, trial_grasps

    cfg = _cfg()
    scene, acc = _labelled_round(everyday, cfg)
    try:
        assert len(acc) >= 3
        good = acc[np.arange(3)]
        # the same contacts with the baseline turned onto the approach's normal: not an antipodal pair
        turned = np.cross(good.approaches, good.baselines)
        bad = Grasps.from_arrays(good.contacts, turned, good.approaches, good.widths)
        grasps = Grasps.from_arrays(
            np.concatenate([good.contacts, bad.contacts]),
            np.concatenate([good.baselines, bad.baselines]),
            np.concatenate([good.approaches, bad.approaches]),
            np.concatenate([good.widths, bad.widths]),
        )
        before = [p.getBasePositionAndOrientation(b, physicsClientId=scene.client) for b in scene.bodies]
        outcomes = trial_grasps(scene, grasps, cfg)
        after = [p.getBasePositionAndOrientation(b, physicsClientId=scene.client) for b in scene.bodies]
        assert len(scene.bodies) == len(before)
        positions = lambda poses: np.array([pose[0] for pose in poses])  # noqa: E731
        np.testing.assert_allclose(positions(after), positions(before), atol=1e-9)
        assert trial_grasps(scene, grasps, cfg) == outcomes  # the restored pile gives the same outcomes
    finally:
        scene.close()
    fresh = []
    for i in range(len(grasps)):
        copy, _, _ = open_round(everyday, cfg, seed=3, index=0)
        try:
            fresh.append(attempt_grasp(copy, grasps[i], cfg)[0])
        finally:
            copy.close()
    assert outcomes == fresh
    assert "held" in outcomes and any(o != "held" for o in outcomes), outcomes


def test_a_collision_names_what_the_hand_hit(everyday):
    """``attempt_grasp(...).hit``: a hand shut on a labelled contact runs into that object; the same grasp
    with its contact inside the floor runs into the floor (-1)."""
    from vmfcontact.grasp import Grasps
    from vmfcontact.sim.clearing import attempt_grasp

    cfg = _cfg()
    scene, acc = _labelled_round(everyday, cfg)
    try:
        g = acc[np.flatnonzero(acc.widths > 0.03)[:1]]
        assert len(g) == 1
        target = scene.object_index[int(g.object_ids[0])]
        shut = attempt_grasp(scene, Grasps.from_arrays(g.contacts, g.baselines, g.approaches, [0.0]), cfg)
        assert shut.outcome == "collision" and target in shut.hit, shut
        floor = g.contacts * [1.0, 1.0, 0.0] - [0.0, 0.0, 0.003]  # the contact 3 mm into the 1 cm floor slab
        under = attempt_grasp(scene, Grasps.from_arrays(floor, g.baselines, g.approaches, g.widths), cfg)
        assert under.outcome == "collision" and -1 in under.hit, under
        # last, since a held object leaves the pile: a labelled grasp comes in without touching anything
        assert attempt_grasp(scene, g, cfg).hit == ()
    finally:
        scene.close()


def _stored(pregrasp_clearance, **options) -> dict:
    """A clear result as the JSON records it (its protocol and options; the counts of a small run)."""
    protocol = {"max_consecutive_failures": 2, "lift": 0.1, "approach_clearance": 0.05, "max_attempts": 50}
    return {
        "policy": "oracle", "objects": "everyday", "layout": "pile", "attempts": 10, "successes": 9,
        "placed": 10, "cleared": 9, "outcomes": {"held": 9, "dropped": 1, "collision": 0},
        "config": {**protocol, "pregrasp_clearance": pregrasp_clearance}, "options": options,
    }  # fmt: skip


def test_a_stored_run_is_reused_only_when_it_is_what_the_command_runs_now(tmp_path):
    from vmfcontact.clear import stale_reason

    now = ["policy=oracle", "objects=everyday"]
    assert stale_reason(_stored(None, collision_margin=0.004), now) is None  # today's protocol
    why = stale_reason(_stored(0.02), now)
    assert "protocol.pregrasp_clearance=0.02" in why and "None" in why
    assert stale_reason(_stored(0.02), [*now, "protocol.pregrasp_clearance=0.02"]) is None
    model = {
        **_stored(None, collision_margin=0.004, width_offset=0.01),
        "policy": "model[score]",
        "ckpt": "m.ckpt",
    }
    as_model = ["ckpt=m.ckpt", "objects=everyday"]
    assert stale_reason(model, as_model) is None
    assert "collision_margin=0.004" in stale_reason(model, [*as_model, "collision_margin=0.006"])
    # an option the stored run predates ran as its default (the behaviour before it): a new value is stale
    predates = {**model, "options": {"width_offset": 0.01}}
    assert "collision_margin=0.004, where the run would now use 0.006" in stale_reason(
        predates, [*as_model, "collision_margin=0.006"]
    )
    # ... or as PREDATED says, where the default changed since: a model run from before width_offset (or from
    # before options were recorded) used the widths as predicted, today's default widens them
    for run in ({**model, "options": {}}, {**model, "options": None}):
        assert "width_offset=0.0, where the run would now use 0.01" in stale_reason(run, as_model)
        assert stale_reason(run, [*as_model, "width_offset=0.0"]) is None
    # a scripted policy is judged only on the options it runs with (the oracle: top_k)
    assert stale_reason(_stored(None), [*now, "width_offset=0.02", "sort=certainty"]) is None
    assert "top_k=10, where the run would now use 5" in stale_reason(
        _stored(None, top_k=10), [*now, "top_k=5"]
    )
    older = _stored(None)
    del older["config"]["pregrasp_clearance"]
    assert "before the option" in stale_reason(older, now)

    # the benchmark: a stale file stops it with the reason and stays as it was; a current one is reused
    path = tmp_path / "clear_oracle_everyday_pile.json"
    path.write_text(json.dumps(_stored(0.02)))
    before = path.read_bytes()
    cmd = [sys.executable, "benchmarks/clearing.py", "--settings", "everyday:pile", "--policies", "oracle"]
    r = subprocess.run([*cmd, "--out", str(tmp_path)], capture_output=True, text=True, cwd=ROOT)
    assert r.returncode != 0 and "protocol.pregrasp_clearance=0.02" in r.stderr
    assert path.read_bytes() == before and not (tmp_path / "table.md").exists()
    path.write_text(json.dumps(_stored(None)))
    # an earlier call's run into the same folder stays in the table (with its rounds); a broken file is named
    (tmp_path / "clear_oracle_blobs_pile.json").write_text(
        json.dumps({**_stored(None), "objects": "blobs", "rounds": 3})
    )
    (tmp_path / "clear_broken.json").write_text("{")
    r = subprocess.run([*cmd, "--out", str(tmp_path)], capture_output=True, text=True, cwd=ROOT)
    assert r.returncode == 0, r.stderr
    table = (tmp_path / "table.md").read_text()
    assert "| everyday | pile | oracle | 90.0 (60-98) |" in table  # no new run
    assert "| blobs | pile | oracle (3 rounds, seed None) | 90.0 (60-98) |" in table
    assert (
        "clear_broken.json left out of the table" in r.stderr
        and (tmp_path / "clear_broken.json").read_text() == "{"
    )


def test_a_stored_run_of_other_objects_scenes_rounds_or_weights_is_not_reused():
    from vmfcontact.clear import compose_config, stale_reason
    from vmfcontact.sim.clearing import ClearingConfig
    from vmfcontact.sim.pipeline import GenConfig

    now = ["policy=oracle", "objects=pile_test", "rounds=3", "seed=1"]
    cfg = compose_config(now)
    sim = ClearingConfig(objects_per_round=5, sim=GenConfig.from_dict(cfg["sim"])).round_sim().to_dict()
    run = {
        **_stored(None), "objects": "pile_test", "rounds": 3, "seed": 1, "sim": sim,
        "objects_config": {**cfg["objects"], "path": "/another/machine/pile/test"},  # the path may differ
    }  # fmt: skip
    assert stale_reason(run, now) is None
    assert "rounds=3, where the run would now use 4" in stale_reason(run, [*now, "rounds=4"])
    assert "seed=1, where the run would now use 2" in stale_reason(run, [*now, "seed=2"])
    assert "layout='pile', where the run would now use 'packed'" in stale_reason(run, [*now, "layout=packed"])
    assert "policy='oracle', where the run would now use 'random'" in stale_reason(
        run, [*now, "policy=random"]
    )
    assert "objects='pile_test'" in stale_reason(
        run, ["policy=oracle", "objects=pile_train", "rounds=3", "seed=1"]
    )
    # the scenes: an object or sim option the run was not made with; one it predates ran as its default
    assert "objects.scale=1.0, where the run would now use 0.9" in stale_reason(
        run, [*now, "objects.scale=0.9"]
    )
    assert "objects.scale=1.0" in stale_reason(
        {k: v for k, v in run.items() if k != "objects_config"}, [*now, "objects.scale=0.9"]
    )
    scaled = [*now, "sim.scene.scale_range=[0.8,1.0]"]
    assert "sim.scene.scale_range=None, where the run would now use [0.8, 1.0]" in stale_reason(run, scaled)
    older = {**run, "sim": {**sim, "scene": {k: v for k, v in sim["scene"].items() if k != "scale_range"}}}
    assert stale_reason(older, now) is None and "scale_range=None" in stale_reason(older, scaled)
    assert "sim.camera.width=640, where the run would now use 320" in stale_reason(
        run, [*now, "sim.camera.width=320"]
    )
    # labels matter to the oracle alone, and not the opening its labels take from the protocol
    assert stale_reason(run, [*now, "sim.labels.pregrasp_clearance=null"]) is None
    assert "sim.labels.collision_margin=0.004" in stale_reason(
        run, [*now, "sim.labels.collision_margin=0.002"]
    )
    hand = "gripper='franka', where the run would now use 'robotiq_2f85'"
    assert hand in stale_reason({**run, "gripper": "franka"}, [*now, "gripper=robotiq_2f85"])
    rand = {**run, "policy": "random"}
    assert stale_reason(rand, ["policy=random", *now[1:], "sim.labels.collision_margin=0.002"]) is None
    # the model's weights: the same file however it is spelled, another file is stale
    model = {
        **run,
        "policy": "model[score]",
        "ckpt": "results/a/last.ckpt",
        "options": {"width_offset": 0.01},
    }
    at = ["objects=pile_test", "rounds=3", "seed=1"]
    assert stale_reason(model, ["ckpt=./results/a/last.ckpt", *at]) is None
    assert "ckpt='results/a/last.ckpt'" in stale_reason(model, ["ckpt=results/b/last.ckpt", *at])


def _run_result(rounds: list[tuple[int, int, list[str]]], seed: int = 0) -> dict:
    """A clearing result with these rounds: (objects placed, cleared, attempt outcomes)."""
    recs = [
        {"index": i, "num_placed": p, "cleared": c, "attempts": [{"outcome": o} for o in outs]}
        for i, (p, c, outs) in enumerate(rounds)
    ]
    return {"objects": "blobs", "layout": "pile", "seed": seed, "round_records": recs}


def test_paired_difference_is_the_difference_of_the_pooled_rates_with_a_round_bootstrap():
    from itertools import product

    from vmfcontact.clear import paired_difference

    a = _run_result(
        [(5, 3, ["held"] * 3 + ["dropped"] * 2), (5, 5, ["held"] * 5), (4, 2, ["held", "held", "collision"])]
    )
    same = paired_difference(a, {**a, "sim": {"scene": {"scale_range": None}}})  # a setting a run predates
    assert same["rounds"] == same["same"] == 3
    assert same["clearing"] == same["success"] == (0.0, 0.0, 0.0, 1.0)
    b = _run_result(
        [(5, 4, ["held"] * 4 + ["dropped"]), (5, 5, ["held"] * 5), (4, 2, ["held", "held", "collision"])]
    )
    d = paired_difference(a, b, n_boot=20000)
    assert d["same"] == 2
    assert d["clearing"][0] == pytest.approx(100 * (11 / 14 - 10 / 14))
    assert d["success"][0] == pytest.approx(100 * (11 / 13 - 10 / 13))
    # the bootstrap against all 27 equally likely resamples of the 3 rounds, enumerated
    ca, cb, pl = np.array([3, 5, 2]), np.array([4, 5, 2]), np.array([5, 5, 4])
    exact = np.array(
        [
            100 * (cb[list(s)].sum() - ca[list(s)].sum()) / pl[list(s)].sum()
            for s in product(range(3), repeat=3)
        ]
    )
    lo, hi = np.quantile(exact, [0.025, 0.975], method="inverted_cdf")  # the atoms of the exact distribution
    assert d["clearing"][1] == pytest.approx(lo, abs=1e-9) and d["clearing"][2] == pytest.approx(hi, abs=1e-9)
    assert (
        d["clearing"][3] == d["success"][3] == 1.0
    )  # one round differs: swapped, it is as far the other way
    # 36 equal rounds and 4 that each clear one more object: the bootstrap excludes zero, the swap test gives
    # the exact 2 / 16 of all four rounds falling one way
    base = [(5, 3, ["held"] * 3)] * 40
    better = base[:36] + [(5, 4, ["held"] * 3)] * 4
    few = paired_difference(_run_result(base), _run_result(better))
    assert few["clearing"][1] > 0 and few["clearing"][3] == pytest.approx(2 / 16)
    assert few["success"] == (0.0, 0.0, 0.0, 1.0)
    for other, match in (
        (_run_result([(5, 3, [])], seed=1), "different seed"),
        ({**a, "objects": "everyday"}, "different objects"),
        (_run_result([(4, 3, []), (5, 5, []), (4, 2, [])]), "round 0 places 5 objects in one run and 4"),
        ({**a, "round_records": []}, "share no round"),
        ({**a, "sim": {"scene": {"scale_range": [0.8, 1.0]}}}, "sim.scene.scale_range"),
    ):
        with pytest.raises(ValueError, match=match):
            paired_difference(a, other)


def test_paired_difference_pools_settings_with_each_settings_rounds_resampled_within_it():
    from itertools import product

    from vmfcontact.clear import paired_difference

    a = _run_result([(5, 3, ["held"] * 3 + ["dropped"]), (5, 5, ["held"] * 5)])
    b = _run_result([(5, 4, ["held"] * 4), (5, 5, ["held"] * 5)])
    c = {**_run_result([(4, 1, ["held", "collision"]), (4, 4, ["held"] * 4)]), "objects": "everyday"}
    d = {**_run_result([(4, 3, ["held"] * 3), (4, 2, ["held"] * 2 + ["dropped"])]), "objects": "everyday"}
    assert paired_difference([a], [b]) == paired_difference(a, b)  # one pair: the same, resamples included
    pooled = paired_difference([a, c], [b, d], n_boot=20000)
    assert pooled["rounds"] == 4 and pooled["same"] == 1
    assert pooled["clearing"][0] == pytest.approx(100 * ((4 + 5 + 3 + 2) - (3 + 5 + 1 + 4)) / 18)
    assert pooled["success"][0] == pytest.approx(100 * ((4 + 5 + 3 + 2) / 15 - (3 + 5 + 1 + 4) / 15))
    # the bootstrap: every pair's 2 rounds resampled within the pair, 4 x 4 equally likely draws, enumerated
    ca, cb, pl = np.array([3, 5, 1, 4]), np.array([4, 5, 3, 2]), np.array([5, 5, 4, 4])
    draws = [
        list(s) + [2 + i for i in t] for s in product(range(2), repeat=2) for t in product(range(2), repeat=2)
    ]
    exact = np.array([100 * (cb[i].sum() - ca[i].sum()) / pl[i].sum() for i in draws])
    lo, hi = np.quantile(exact, [0.025, 0.975], method="inverted_cdf")
    assert pooled["clearing"][1] == pytest.approx(lo, abs=1e-9) and pooled["clearing"][2] == pytest.approx(hi)
    # the swap test: the 3 rounds whose clearing differs, every way of swapping them, enumerated
    diffs = cb - ca  # placed counts are the same in both runs
    flips = np.array(list(product((1, -1), repeat=3)))
    null = np.abs(flips @ diffs[[0, 2, 3]]) / pl.sum() * 100
    assert pooled["clearing"][3] == pytest.approx(np.mean(null >= abs(diffs.sum()) / pl.sum() * 100 - 1e-9))
    for args, match in (
        (([a, c], [b]), "equally long"),
        (([], []), "non-empty"),
        ((a, [b]), "two results, or two lists"),
        (([a, c], [b, {**d, "seed": 1}]), "pair 2: the runs are of different seed"),
    ):
        with pytest.raises(ValueError, match=match):
            paired_difference(*args)


def test_the_clearing_benchmark_compares_stored_runs_round_by_round(tmp_path):
    a = _run_result([(5, 3, ["held"] * 3), (5, 5, ["held"] * 5)])
    b = _run_result([(5, 5, ["held"] * 5), (5, 5, ["held"] * 5)])
    (tmp_path / "a.json").write_text(json.dumps(a))
    (tmp_path / "b.json").write_text(json.dumps(b))
    (tmp_path / "bad.json").write_text("{not json")
    cli = [sys.executable, str(ROOT / "benchmarks/clearing.py"), "--compare"]
    r = subprocess.run(
        [*cli, str(tmp_path / "a.json"), str(tmp_path / "b.json")], capture_output=True, text=True
    )
    assert r.returncode == 0, r.stderr
    assert "| 2 (1) | +20.0 (" in r.stdout  # 10 of 10 against 8 of 10 cleared
    pair = [str(tmp_path / "a.json"), str(tmp_path / "b.json")]
    r = subprocess.run([*cli, *pair, *pair, "--pooled"], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert "| pooled: the 2 A runs | the 2 B runs | 4 (2) | +20.0 (" in r.stdout
    r = subprocess.run(
        [*cli, str(tmp_path / "a.json"), str(tmp_path / "bad.json")], capture_output=True, text=True
    )
    assert r.returncode != 0 and "bad.json" in r.stderr and "JSONDecodeError" in r.stderr
    r = subprocess.run([*cli, str(tmp_path / "a.json")], capture_output=True, text=True)
    assert r.returncode != 0 and "pairs of runs" in r.stderr
