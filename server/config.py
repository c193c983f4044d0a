"""Settings from TEACHBENCH_* environment variables, with embedded defaults."""

from __future__ import annotations

from pathlib import Path
from typing import Literal
from urllib.parse import urlsplit

from pydantic import Field
from pydantic_settings import BaseSettings, SettingsConfigDict

# Where a lab's robot is: loopback, the private ranges (RFC 1918, IPv6 unique local) and link-local,
# on NAOqi's ports (server.robot.addresses reads the entries).
DEFAULT_ROBOT_ADDRESSES = (
    "127.0.0.0/8",
    "::1",
    "10.0.0.0/8",
    "172.16.0.0/12",
    "192.168.0.0/16",
    "169.254.0.0/16",
    "fc00::/7",
    "fe80::/10",
)


class Settings(BaseSettings):
    model_config = SettingsConfigDict(env_prefix="TEACHBENCH_")

    data_dir: Path = Path("data")
    host: str = "127.0.0.1"
    port: int = 8000
    max_upload_mb: float = 20.0  # per uploaded file, and for any body that is not multipart
    max_request_mb: float = 200.0  # a whole multipart request (many files at once)
    allowed_hosts: list[str] = ["127.0.0.1", "localhost", "::1"]  # Host names answered (plus `host`)
    example: bool = False  # load the bundled example data set into an empty database
    database_url: str | None = None  # default: sqlite:///<data_dir>/teachbench.db
    # Where artefacts live: "database" lets workers on other machines share them without a shared
    # disk; "auto" is "database" on PostgreSQL and "directory" (<data_dir>/artifacts) on SQLite.
    artifact_store: Literal["auto", "directory", "database"] = "auto"
    # Without accounts: when set, every write needs "Authorization: Bearer <token>". With them: an
    # admin's credentials (named "bootstrap"), to create the first account or recover a lab's.
    token: str | None = None
    session_idle_minutes: float = 480.0  # a browser session unused this long ends
    session_max_hours: float = 168.0  # and none lasts longer than this
    workers: int = 1  # job worker processes
    # A worker idle this long after a job makes way for a fresh one, which holds no training libraries.
    worker_rest_s: float = Field(60.0, gt=0)
    worker_silent_s: float = 600.0  # a running job whose remote worker said nothing this long is interrupted
    ray_address: str | None = None  # a Ray cluster for study jobs' configurations; none: run them in turn
    # The simulated robot's truth (server.robot.robot_model.robot_errors): none, the URDF exactly,
    # or a seed drawing how this Pepper differs from it. The sim, the example data, the closed loop
    # and the bench errors use it; planners and learners never see it.
    robot_errors: str = "none"
    # The addresses the robot link may reach: hosts, addresses or networks, with ports after a colon
    # (default NAOqi's 9559 and 9503; * any). JSON in the environment: '["192.168.1.0/24", "pepper.local"]'.
    robot_addresses: list[str] = list(DEFAULT_ROBOT_ADDRESSES)
    robot_connect_s: float = 10.0  # every failure to reach a robot is answered after this long, the same way
    view: bool = True  # run the viser 3D view
    viser_host: str = "127.0.0.1"  # the view's own address: loopback unless asked otherwise
    viser_port: int = 8080
    # plain: the view's scene without shadows or an environment map, for browsers that draw in
    # software (no GPU: a VM, a remote desktop, CI), where those make each frame half a second.
    view_lighting: Literal["full", "plain"] = "full"

    @property
    def db_url(self) -> str:
        return self.database_url or f"sqlite:///{(self.data_dir / 'teachbench.db').resolve()}"

    @property
    def artifacts_dir(self) -> Path:
        return self.data_dir / "artifacts"


def host_name(host_header: str) -> str:
    """A Host header's name, as ``allowed_hosts`` lists them: '127.0.0.1:8000' → '127.0.0.1',
    '[::1]:8000' → '::1'."""
    return urlsplit(f"//{host_header}").hostname or ""
