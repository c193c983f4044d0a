"""Settings from TEACHBENCH_* environment variables, with embedded defaults."""

from __future__ import annotations

from pathlib import Path

from pydantic_settings import BaseSettings, SettingsConfigDict


class Settings(BaseSettings):
    model_config = SettingsConfigDict(env_prefix="TEACHBENCH_")

    data_dir: Path = Path("data")
    host: str = "127.0.0.1"
    port: int = 8000
    max_upload_mb: float = 20.0
    example: bool = False  # serve the bundled example data set
