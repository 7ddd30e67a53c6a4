"""Train vMF-Contact: ``python train.py encoder=pointnext loss=bayes recon=true`` (Hydra overrides)."""

import sys

import hydra
from omegaconf import DictConfig


@hydra.main(version_base="1.3", config_path="conf", config_name="train")
def main(cfg: DictConfig) -> None:
    try:
        from vmfcontact.train import run
    except ImportError:
        sys.exit(
            "vmfcontact: training is not available in this version yet (it lands with the training issue).\n"
            "Check the installed stack with: python -m vmfcontact.selfcheck"
        )
    # expected failures (a bad option, a missing or corrupt scene file or checkpoint, an unwritable run
    # directory, a diverged loss) end in one line naming the key or file and exit status 1
    try:
        run(cfg)
    except (
        OSError,
        ValueError,
        FloatingPointError,
    ) as e:  # ValueError: TrainConfigError, SceneFileError, CheckpointError
        sys.exit(f"[vmfcontact.train] error: {e}")
    return None


if __name__ == "__main__":
    main()
