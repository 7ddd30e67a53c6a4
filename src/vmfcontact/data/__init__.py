"""Data: the scene-file format (``vmfcontact.data.scene``). Light to import: numpy only."""

from .scene import (
    FORMAT_VERSION,
    SceneData,
    SceneFileError,
    load_scene,
    save_scene,
    scene_filename,
    validate_scene,
)

__all__ = [
    "FORMAT_VERSION",
    "SceneData",
    "SceneFileError",
    "load_scene",
    "save_scene",
    "scene_filename",
    "validate_scene",
]
