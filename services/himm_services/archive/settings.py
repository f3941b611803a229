"""Settings of the map archive (``HIMM_*`` variables; see :mod:`himm_services.runtime.settings`)."""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

from pydantic import Field, SecretStr, ValidationInfo, field_validator, model_validator

from himm_services.runtime.settings import HimmSettings

#: A database URL: a scheme, "://", and no spaces (the backend checks the rest).
_URL = re.compile(r"^[A-Za-z][A-Za-z0-9+.-]*://\S*$")


class ArchiveSettings(HimmSettings):
    """Settings of ``himm service archive``."""

    data_dir: Path = Field(Path("himm-data"), description="directory of the archive's SQLite database")
    database_url: SecretStr | None = Field(
        None,
        description="the archive's database as a URL, its scheme choosing the backend: "
        "postgresql://USER:PASSWORD@HOST:PORT/DB (a secret: never logged with its password); "
        "unset: SQLite in HIMM_DATA_DIR",
    )
    database_pool_size: int = Field(
        8, ge=1, le=256, description="most connections the archive opens to a PostgreSQL database"
    )
    http_host: str = Field("127.0.0.1", min_length=1, description="address the REST API listens on")
    http_port: int = Field(8080, ge=0, le=65535, description="port of the REST API (0: any free port)")
    api_token: SecretStr | None = Field(
        None, description="bearer token for writes (POST goal, DELETE map); unset: writes are disabled"
    )
    api_token_file: Path | None = Field(
        None, description="a file holding the bearer token (instead of HIMM_API_TOKEN; e.g. a mounted secret)"
    )
    reads_require_token: bool = Field(False, description="reads need the bearer token too")
    max_goal_distance_m: float = Field(
        1000.0, gt=0, le=1e6, description="goals farther from the robot's map are refused (422) [m]"
    )
    max_body_bytes: int = Field(
        65536, ge=1024, le=16 * 1024 * 1024, description="longest request body; longer ones get 413 unread"
    )
    version_interval_s: float = Field(
        60.0, gt=0, le=86400, description="a changed map gets a new version at most this often [s]"
    )
    max_image_cells: int = Field(
        4096, ge=1, le=65535, description="largest picture (PNG, PGM) side, in cells"
    )
    max_image_px: int = Field(
        4096,
        ge=64,
        le=65535,
        description="largest PNG map side in pixels at its scale (cells x scale; the legend and axes "
        "add a few hundred at most) [px]",
    )
    max_region_cells: int = Field(
        1_000_000, ge=1, le=100_000_000, description="most cells in one /cells region"
    )
    snapshot_timeout_s: float = Field(
        30.0, gt=0, le=600, description="longest a snapshot query (all its chunks) may take [s]"
    )
    snapshot_backoff_max_s: float = Field(
        10.0,
        gt=0,
        le=600,
        description="longest wait between snapshot queries no mapper answers, or whose "
        "check of a delta far ahead found nothing newer [s]",
    )
    idle_probe_s: float = Field(
        30.0, gt=0, le=86400, description="ask a quiet robot's mapper for its snapshot this often [s]"
    )
    retain_all_s: float = Field(
        3600.0,
        ge=0,
        description="every version younger than this is kept (inf: every version, forever) [s]",
    )
    retain_hourly_s: float = Field(
        86400.0,
        ge=0,
        description="the newest version of each clock hour younger than this is kept; older, the newest "
        "of each UTC day [s]",
    )
    prune_interval_s: float = Field(
        300.0, gt=0, le=86400, description="versions the retention no longer keeps are deleted this often [s]"
    )
    max_streams: int = Field(
        16, ge=1, le=1024, description="live-map streams (the console's map views) open at once; more get 503"
    )
    stream_period_s: float = Field(
        0.25, ge=0.05, le=60, description="a live-map stream sends a changed grid at most this often [s]"
    )
    cache_mb: int = Field(
        256, ge=0, le=65536, description="memory for decoded versions and tiles and rendered files [MiB]"
    )

    @model_validator(mode="before")
    @classmethod
    def _token_from_file(cls, data: Any) -> Any:
        if isinstance(data, dict) and data.get("api_token_file") and not data.get("api_token"):
            path = Path(data["api_token_file"])
            try:
                data = {**data, "api_token": path.read_text(encoding="utf-8").strip()}
            except OSError as exc:
                raise ValueError(f"HIMM_API_TOKEN_FILE={path}: cannot read it ({exc.strerror})") from None
        return data

    @field_validator("api_token", mode="before")
    @classmethod
    def _token_rules(cls, value: object) -> object:
        if value is None:
            return None
        text = value.get_secret_value() if isinstance(value, SecretStr) else value
        if isinstance(text, str):
            if text == "":
                return None
            if len(text) < 8 or any(ch.isspace() for ch in text):
                raise ValueError("must be at least 8 characters without spaces")
        return value

    @field_validator("database_url", mode="before")
    @classmethod
    def _database_url_form(cls, value: object) -> object:
        text = value.get_secret_value() if isinstance(value, SecretStr) else value
        if text is None or text == "":
            return None
        if not isinstance(text, str) or not _URL.match(text):
            raise ValueError("must be a URL, SCHEME://... (e.g. postgresql://user:password@host:5432/db)")
        return value

    @field_validator("reads_require_token")
    @classmethod
    def _reads_need_a_token(cls, value: bool, info: ValidationInfo) -> bool:
        if value and info.data.get("api_token") is None:
            raise ValueError("needs HIMM_API_TOKEN to be set")
        return value
