"""vmfcontact: uncertainty-aware 6-DoF grasp learning with von Mises-Fisher contact grasps."""

__version__ = "0.1.0"
