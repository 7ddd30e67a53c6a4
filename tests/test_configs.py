"""The configs compose: scale=tiny shrinks every part, the simulation is structured config checked when
composed
and instantiated, one trainer base, presets that inherit."""

from pathlib import Path

import pytest
from hydra import compose, initialize_config_dir
from hydra.errors import ConfigCompositionException
from omegaconf import OmegaConf

from vmfcontact import CONF_DIR
from vmfcontact.data.datamodule import SceneDataModule, check_generate_config, sim_settings

PRESETS = sorted(p.stem for p in (Path(CONF_DIR) / "experiment").glob("*.yaml"))


def _train(overrides):
    with initialize_config_dir(CONF_DIR, version_base="1.3"):
        return compose("train", overrides)


@pytest.mark.parametrize("preset", PRESETS)
def test_every_preset_composes(preset):
    cfg = _train([f"experiment={preset}"])
    assert cfg.max_steps >= 1
    if cfg.data.generate is not None:
        check_generate_config(OmegaConf.to_container(cfg.data.generate, resolve=True))


@pytest.mark.parametrize("encoder", ["pointnet2", "pointnext", "spotr"])
def test_scale_tiny_shrinks_encoder_heads_flow_folding_and_data(encoder):
    paper, tiny = _train([f"encoder={encoder}"]), _train([f"encoder={encoder}", "scale=tiny"])
    assert tiny.encoder.num_contacts < paper.encoder.num_contacts
    assert tiny.encoder.out_dim < paper.encoder.out_dim
    assert tiny.model.heads.hidden_dim < paper.model.heads.hidden_dim
    assert tiny.model.folding.hidden_dim < paper.model.folding.hidden_dim
    assert tiny.model.folding.grid_size < paper.model.folding.grid_size
    assert tiny.flow.hidden_dim < paper.flow.hidden_dim
    assert tiny.flow.num_blocks < paper.flow.num_blocks
    assert tiny.data.num_points < paper.data.num_points
    assert tiny.data.num_gt_points < paper.data.num_gt_points


def test_smoke_is_scale_tiny_on_the_small_simulation():
    smoke, tiny = _train(["experiment=smoke"]), _train(["scale=tiny"])
    for key in ("encoder", "model", "flow"):
        assert smoke[key] == tiny[key]
    assert smoke.data.num_points == tiny.data.num_points
    assert OmegaConf.to_container(smoke.data.generate.sim) == sim_settings("small")


def test_small_simulation_is_the_default_with_a_small_camera():
    default, small = sim_settings("default"), sim_settings("small")
    assert (small["camera"]["width"], small["camera"]["height"]) == (320, 240)
    # the same field of view: the focal length scales with the image
    assert (
        small["camera"]["fx"] / small["camera"]["width"]
        == default["camera"]["fx"] / default["camera"]["width"]
    )
    assert small["labels"]["pairs_per_object"] < default["labels"]["pairs_per_object"]
    assert small["num_views"] == default["num_views"]
    assert small["depth_correction"] == default["depth_correction"]


def test_a_misspelt_simulation_key_fails_at_compose_time():
    with pytest.raises(ConfigCompositionException, match="widht"):
        _train(["experiment=smoke", "data.generate.sim.camera.widht=100"])


def test_the_datamodule_checks_its_generator_config(tmp_path):
    generate = {"num_scenes": 2, "objects": "everyday", "sim": {"camera": {"widht": 100}}}
    with pytest.raises(ValueError, match=r"data\.generate\.sim\.camera"):
        SceneDataModule(data_dir=str(tmp_path), generate=generate)
    with pytest.raises(ValueError, match=r"data\.generate\.\['extra'\]"):
        SceneDataModule(
            data_dir=str(tmp_path), generate={"num_scenes": 2, "objects": "everyday", "extra": []}
        )
    with pytest.raises(ValueError, match="no object set"):
        SceneDataModule(data_dir=str(tmp_path), generate={"num_scenes": 2, "objects": "everydya"})


def test_trainers_share_one_base():
    cpu, gpu = (OmegaConf.to_container(_train([f"trainer={t}"]).trainer) for t in ("cpu", "gpu"))
    assert cpu.pop("accelerator") == "cpu"
    assert gpu.pop("accelerator") == "gpu"
    assert cpu == gpu
