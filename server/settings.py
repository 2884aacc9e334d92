"""Console settings: pydantic-settings, env prefix AERMANI_SERVE_ (e.g. AERMANI_SERVE_TOKEN).
`aermani-place serve` flags override them."""
from __future__ import annotations

import secrets
from pathlib import Path

from pydantic import Field, SecretStr
from pydantic_settings import BaseSettings, SettingsConfigDict


class ServerSettings(BaseSettings):
    model_config = SettingsConfigDict(env_prefix="AERMANI_SERVE_", extra="ignore", env_ignore_empty=True)

    host: str = "127.0.0.1"
    port: int = 8000
    data_dir: Path = Path("build/console")           # database, job artefacts
    scenes_dir: Path | None = None                    # scene library (task directories); default data_dir/scenes
    database_url: str | None = None                   # default sqlite:///<data_dir>/console.db
    token: SecretStr | None = None                    # bearer token for mutating calls; generated when unset
    read_token: SecretStr | None = None               # read-only token (GETs, SSE, images) when reads are protected
    protect_reads: bool | None = None                 # reads need a token: default on unless bound to loopback
    allowed_origins: list[str] = Field(default_factory=list)   # origins besides the console's own that may open
                                                      # the 3D view (a reverse proxy's public https origin)
    vehicle_url: str | None = None                    # MAVLink URL to connect at start (None: plans only)
    vehicle_profile: Path | None = None               # the vehicle profile (TOML); the demo: vehicle/profiles/sim.toml
    demo: bool = False                                # demo scene library + simulated vehicle child process
    demo_vehicle_port: int = 0                        # 0: a free UDP port
    camera_options: dict = Field(default_factory=dict)  # the profile camera's source options (the sim: {"port": N});
                                                      # the demo fills in its child's port
    camera_recording: Path | None = None              # a recording (bag / MCAP / TUM folder) as the camera, scrubbed
    camera_intrinsics: Path | None = None             # by time, placed by its own poses; its intrinsics JSON (TUM)
    held_object_scene: str | None = None              # the scene whose held-object view captures take (demo: demo-sample)
    cors_origins: list[str] = Field(default_factory=list)   # closed unless configured
    max_upload_mb: float = 40.0
    max_image_megapixels: float = 12.0
    model_concurrency: int = 32                       # model calls in flight at once (async)
    cpu_workers: int = 2                              # threads for the CPU stages (ground..plan), and as many processes
    cpu_processes: bool = True                        # the backends' decode + marker detection in worker processes
    abort_action: str | None = None                   # what an abort during a flight does: hold | climb (None: the profile's)
    view3d: bool = True                               # the viser 3D view on its own port
    view3d_port: int = 0                              # 0: a free port (viser binds 127.0.0.1 only, reached through /view3d/)
    view3d_max_points: int = 30_000                   # scene cloud budget: software WebGL draws 100k points in ~1 s, 30k in ~0.4 s

    @property
    def scenes_path(self) -> Path:
        return self.scenes_dir if self.scenes_dir is not None else self.data_dir / "scenes"

    @property
    def db_url(self) -> str:
        return self.database_url or f"sqlite:///{self.data_dir / 'console.db'}"

    @property
    def loopback(self) -> bool:
        return is_loopback(self.host)

    @property
    def reads_protected(self) -> bool:
        return (not self.loopback) if self.protect_reads is None else bool(self.protect_reads)

    def ensure_read_token(self) -> str:
        if self.read_token is None or not self.read_token.get_secret_value():
            self.read_token = SecretStr(secrets.token_urlsafe(24))
        return self.read_token.get_secret_value()

    def ensure_token(self) -> str:
        if self.token is None or not self.token.get_secret_value():
            self.token = SecretStr(secrets.token_urlsafe(24))
        return self.token.get_secret_value()


def is_loopback(host: str) -> bool:
    """127.0.0.0/8, ::1 or localhost: only this machine can connect."""
    import ipaddress
    if host.lower() == "localhost":
        return True
    try:
        return ipaddress.ip_address(host.strip("[]")).is_loopback
    except ValueError:
        return False
