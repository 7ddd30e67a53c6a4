"""The ablation sweeps: the multirun expands to exactly the 18 distinct Table I cells, each composing."""

from pathlib import Path

import pytest
import yaml
from hydra import compose, initialize_config_dir
from hydra._internal.core_plugins.basic_sweeper import BasicSweeper
from hydra.core.override_parser.overrides_parser import OverridesParser

from vmfcontact import CONF_DIR

ROOT = Path(__file__).resolve().parents[1]


def _jobs(experiment: str) -> list[list[str]]:
    """The job override lists Hydra's basic sweeper makes for ``python train.py -m
    experiment=<experiment>``."""
    with initialize_config_dir(CONF_DIR, version_base="1.3"):
        cfg = compose("train", overrides=[f"experiment={experiment}"], return_hydra_config=True)
    params = cfg.hydra.sweeper.params
    overrides = OverridesParser.create().parse_overrides([f"{k}={v}" for k, v in params.items()])
    batches = BasicSweeper.split_arguments(overrides, max_batch_size=None)
    return [job for batch in batches for job in batch]


@pytest.mark.parametrize("experiment", ["ablation", "ablation_small", "ablation_smoke", "ablation_slurm"])
def test_multirun_composes_exactly_the_18_cells(experiment):
    jobs = _jobs(experiment)
    cells = set()
    with initialize_config_dir(CONF_DIR, version_base="1.3"):
        for job in jobs:
            cfg = compose("train", overrides=[f"experiment={experiment}", *job])
            cells.add((cfg.encoder._target_.rsplit(".", 1)[1], cfg.loss.baseline, cfg.recon))
    assert len(jobs) == 18
    assert len(cells) == 18
    assert {c[0] for c in cells} == {"PointNet2Encoder", "PointNeXtEncoder", "SPoTrEncoder"}
    assert {c[1] for c in cells} == {"cosine", "nll", "bayes"}
    assert {c[2] for c in cells} == {False, True}


def test_every_encoder_of_the_cpu_grid_builds_and_runs_at_its_scale():
    """``experiment=ablation_small`` (the CPU recipe's widths, scale=cpu) builds each encoder of the grid
    from its own conf/encoder_scale/<encoder>_cpu.yaml and runs it on the recipe's cloud: (B, N, 3) points ->
    256 contacts with 48-d features. (The recipe once set PointNeXt's keys for every encoder: the PointNet++
    and SPoTr cells of the grid failed at instantiation.)"""
    import torch
    from hydra.utils import instantiate

    torch.set_num_threads(1)
    with initialize_config_dir(CONF_DIR, version_base="1.3"):
        for encoder in ("pointnet2", "pointnext", "spotr"):
            cfg = compose("train", overrides=["experiment=ablation_small", f"encoder={encoder}"])
            torch.manual_seed(0)
            net = instantiate(cfg.encoder).eval()
            pts = torch.rand(1, cfg.data.num_points, 3) * 0.15
            with torch.no_grad():
                out = net(pts)
            assert out.features.shape == (1, 256, 48), (encoder, out.features.shape)
            assert torch.isfinite(out.features).all()


def test_slurm_preset_uses_submitit_and_ddp():
    with initialize_config_dir(CONF_DIR, version_base="1.3"):
        cfg = compose("train", overrides=["experiment=ablation_slurm"], return_hydra_config=True)
    assert cfg.hydra.launcher._target_.endswith("SlurmLauncher")
    assert cfg.trainer.strategy == "ddp"
    assert cfg.trainer.devices == cfg.hydra.launcher.tasks_per_node


def test_wandb_sweep_is_the_same_grid():
    sweep = yaml.safe_load((ROOT / "sweeps" / "ablation.yaml").read_text())
    assert sweep["method"] == "grid"
    assert sweep["program"] == "train.py"
    p = sweep["parameters"]
    assert p["encoder"]["values"] == ["pointnet2", "pointnext", "spotr"]
    assert p["loss"]["values"] == ["cosine", "nll", "bayes"]
    assert p["recon"]["values"] == [False, True]
    assert "${args_no_hyphens}" in sweep["command"]
