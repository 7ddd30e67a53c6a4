"""vmfcontact: uncertainty-aware 6-DoF grasp learning with von Mises-Fisher contact grasps."""

from importlib.resources import files as _files

__version__ = "0.1.0"

# the Hydra configs ship inside the package (vmfcontact/conf/, package data): found the same way in a
# checkout, an editable install and a wheel
CONF_DIR = str(_files("vmfcontact") / "conf")
