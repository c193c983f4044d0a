"""Shared request dependencies: the settings and the simulated scene."""

from __future__ import annotations

import threading
from collections.abc import Iterator
from typing import Annotated

from fastapi import Depends, Request

from server.config import Settings
from server.robot.sim import Scene


class SceneHolder:
    """One pybullet scene per app; pybullet clients are not thread-safe, so requests take turns."""

    def __init__(self) -> None:
        self.scene = Scene()
        self.lock = threading.Lock()


def get_settings(request: Request) -> Settings:
    return request.app.state.settings


def get_scene(request: Request) -> Iterator[Scene]:
    holder: SceneHolder = request.app.state.scene
    with holder.lock:
        yield holder.scene


SettingsDep = Annotated[Settings, Depends(get_settings)]
SceneDep = Annotated[Scene, Depends(get_scene)]
