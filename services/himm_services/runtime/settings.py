"""Deployment settings of the services: environment variables, optionally a YAML file.

Every service reads one settings class. A field ``foo`` of a class with prefix
``HIMM_`` is set by the variable ``HIMM_FOO``; lists are comma-separated. The file
named by ``HIMM_CONFIG_FILE`` (YAML, keys = field names) supplies defaults that
the environment overrides. A bad value stops the service with a
:class:`SettingsError` naming the variable (or the file key) and what was expected.

Algorithm parameters (grid, VFH) are not settings: they are frozen dataclasses
passed into the cores.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Annotated, Any, Literal, TypeVar

import yaml
from pydantic import Field, ValidationError, field_validator
from pydantic_settings import BaseSettings, NoDecode, PydanticBaseSettingsSource, SettingsConfigDict

from himm.wire import keys

CONFIG_FILE_VARIABLE = "HIMM_CONFIG_FILE"

CommaList = Annotated[list[str], NoDecode]


class SettingsError(ValueError):
    """A setting has a bad value; the message names the variable and the expectation."""


class _YamlFileSource(PydanticBaseSettingsSource):
    """Defaults from the YAML file named by HIMM_CONFIG_FILE (lower precedence than env)."""

    def __init__(self, settings_cls: type[BaseSettings]) -> None:
        super().__init__(settings_cls)
        self.path = os.environ.get(CONFIG_FILE_VARIABLE) or None
        self.data: dict[str, Any] = {}
        if self.path:
            try:
                loaded = yaml.safe_load(Path(self.path).read_text(encoding="utf-8"))
            except OSError as exc:
                raise SettingsError(
                    f"{CONFIG_FILE_VARIABLE}={self.path}: cannot read the file ({exc.strerror})"
                ) from None
            except yaml.YAMLError as exc:
                raise SettingsError(f"{CONFIG_FILE_VARIABLE}={self.path}: not valid YAML ({exc})") from None
            if loaded is None:
                loaded = {}
            if not isinstance(loaded, dict):
                raise SettingsError(
                    f"{CONFIG_FILE_VARIABLE}={self.path}: expected a mapping of setting names to values"
                )
            self.data = loaded

    def get_field_value(self, field: Any, field_name: str) -> tuple[Any, str, bool]:
        return self.data.get(field_name), field_name, False

    def __call__(self) -> dict[str, Any]:
        known = set(self.settings_cls.model_fields)
        unknown = sorted(set(self.data) - known)
        if unknown:
            raise SettingsError(
                f"{CONFIG_FILE_VARIABLE}={self.path}: unknown setting(s) {', '.join(unknown)}; "
                f"known: {', '.join(sorted(known))}"
            )
        return {k: v for k, v in self.data.items() if k in known}


class HimmSettings(BaseSettings):
    """Settings every service has: the zenoh session and the robots it serves."""

    model_config = SettingsConfigDict(env_prefix="HIMM_", extra="ignore", frozen=True)

    zenoh_mode: Literal["peer", "client", "router"] = Field("peer", description="zenoh session mode")
    zenoh_connect: CommaList = Field(
        default_factory=list, description="endpoints to connect to, e.g. tcp/zenohd:7447"
    )
    zenoh_listen: CommaList = Field(
        default_factory=list, description="endpoints to listen on, e.g. tcp/0.0.0.0:7447"
    )
    zenoh_multicast: bool = Field(
        False, description="multicast scouting (off: there is none in Docker; use endpoints)"
    )
    zenoh_config: Path | None = Field(
        None, description="a zenoh JSON5 config file; the settings above override its keys"
    )
    zenoh_identity: Path | None = Field(
        None,
        description="folder with ca.pem, cert.pem, key.pem: join the bus over mutual TLS as that identity",
    )
    zenoh_acl: Path | None = Field(
        None, description="the router's access control, a JSON5 file (routers only)"
    )
    zenoh_insecure: bool = Field(
        False,
        description="allow listening without TLS and access control (a closed lab network only)",
    )
    robots: CommaList = Field(default_factory=lambda: ["r1"], description="robot ids this instance serves")
    status_period_s: float = Field(1.0, gt=0, description="interval between status messages [s]")
    log_level: Literal["DEBUG", "INFO", "WARNING", "ERROR"] = Field("INFO", description="log level")

    @field_validator("zenoh_connect", "zenoh_listen", "robots", mode="before")
    @classmethod
    def _split_commas(cls, value: Any) -> Any:
        if isinstance(value, str):
            return [part.strip() for part in value.split(",") if part.strip()]
        return value

    @field_validator("robots")
    @classmethod
    def _robot_ids(cls, value: list[str]) -> list[str]:
        if not value:
            raise ValueError("at least one robot id")
        for robot in value:
            keys.validate_robot_id(robot)  # ValueError naming the bad id
        if len(set(value)) != len(value):
            raise ValueError("a robot id is listed twice")
        return value

    @classmethod
    def settings_customise_sources(
        cls,
        settings_cls: type[BaseSettings],
        init_settings: PydanticBaseSettingsSource,
        env_settings: PydanticBaseSettingsSource,
        dotenv_settings: PydanticBaseSettingsSource,
        file_secret_settings: PydanticBaseSettingsSource,
    ) -> tuple[PydanticBaseSettingsSource, ...]:
        return init_settings, env_settings, _YamlFileSource(settings_cls)


S = TypeVar("S", bound=HimmSettings)


def _is_secret(cls: type[HimmSettings], name: str) -> bool:
    """Whether setting ``name`` holds a secret (SecretStr): its bad value is not echoed."""
    field = cls.model_fields.get(name)
    return field is not None and "SecretStr" in repr(field.annotation)


def load_settings(cls: type[S], **overrides: Any) -> S:
    """Read ``cls`` from the environment (and HIMM_CONFIG_FILE); SettingsError on a bad value."""
    try:
        return cls(**overrides)
    except ValidationError as exc:
        prefix = cls.model_config.get("env_prefix", "")
        problems = []
        for error in exc.errors():
            if not error["loc"]:  # a check across settings: its message names them itself
                problems.append(str(error["msg"]).removeprefix("Value error, "))
                continue
            field = str(error["loc"][0])
            name = f"{prefix}{field}".upper()
            shown = "a secret, not shown" if _is_secret(cls, field) else repr(error.get("input"))
            problems.append(f"{name}: {error['msg']} (got {shown})")
        raise SettingsError("; ".join(problems)) from None


def described(cls: type[HimmSettings]) -> list[tuple[str, str, str]]:
    """Every setting of ``cls`` as (environment variable, default as it would be written, description),
    in the class's order, the common ones first; for ``himm service NAME --help``."""
    prefix = cls.model_config.get("env_prefix", "")
    common = [name for name in HimmSettings.model_fields if name in cls.model_fields]
    own = [name for name in cls.model_fields if name not in HimmSettings.model_fields]
    rows = []
    for name in own + common:
        field = cls.model_fields[name]
        if field.is_required():
            default = "(required)"
        else:
            value = field.get_default(call_default_factory=True)
            if value is None:
                default = "unset"
            elif isinstance(value, bool):
                default = str(value).lower()
            elif isinstance(value, list | tuple):
                default = ",".join(str(v) for v in value) or "empty"
            else:
                default = str(value)
        rows.append((f"{prefix}{name}".upper(), default, field.description or ""))
    return rows


def environment_names(cls: type[HimmSettings]) -> dict[str, str]:
    """Environment variable name -> description, for docs and the compose-file check."""
    prefix = cls.model_config.get("env_prefix", "")
    return {f"{prefix}{name}".upper(): (field.description or "") for name, field in cls.model_fields.items()}
