"""vmfcontact: uncertainty-aware 6-DoF grasp learning with von Mises-Fisher contact grasps."""

from pathlib import Path as _Path

__version__ = "0.1.0"

# the Hydra configs (conf/ at the repository root; the package is installed editable from the checkout)
CONF_DIR = str(_Path(__file__).resolve().parents[2] / "conf")
