"""The daemon's configuration (config/wheelchaird.toml): one validated model, checked before any port opens.

`load_config(path)` returns a `DaemonConfig` or raises `ConfigError` whose
message names the file, the dotted field and the problem, one line each.
Relative paths (map, chair, rule bases, telemetry) are relative to the config
file, so a config and the files it names travel together.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any, Literal

from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    FiniteFloat,
    ValidationError,
    ValidationInfo,
    field_validator,
    model_validator,
)

from wheelchaird.chairconfig import format_validation_error, read_toml
from wheelchaird.control import ControlSettings
from wheelchaird.errors import ConfigError
from wheelchaird.localisation import LocalisationSettings
from wheelchaird.localisation.ekf import EkfParams
from wheelchaird.route import RouteSettings
from wheelchaird.telemetry import TelemetrySettings
from wheelchaird.view.settings import ViewSettings

__all__ = ["DaemonConfig", "load_config", "config_from_dict", "DEFAULT_CONFIG"]

DEFAULT_CONFIG = Path(__file__).resolve().parent.parent / "config" / "wheelchaird.toml"

# The baud rates a PC serial port and both boards' firmware can agree on.
BAUD_RATES = (9600, 19200, 38400, 57600, 115200)


class _Model(BaseModel):
    # A misspelt safety setting must not be silently ignored.
    model_config = ConfigDict(extra="forbid", frozen=True)


def _relative(value: Any, info: ValidationInfo) -> Any:
    """A relative path is relative to the config file's directory (context 'base')."""
    if value is None:
        return None
    if not isinstance(value, (str, Path)):
        # pydantic turns only ValueError into a field error; Path(3) would raise TypeError.
        raise ValueError(f"must be a path (a string), not {type(value).__name__}")
    base = (info.context or {}).get("base")
    path = Path(value)
    if base is not None and not path.is_absolute():
        path = Path(base) / path
    return path


class BoardSettings(_Model):
    """One board's serial port and how patiently to talk to it."""

    port: str = Field(min_length=1)
    baudrate: int = 19200
    parity: Literal["N", "E", "O"] = "E"
    timeout_s: FiniteFloat = Field(default=0.1, gt=0.0, le=5.0)
    retries: int = Field(default=1, ge=0, le=5)

    @field_validator("baudrate")
    @classmethod
    def _known_baud(cls, value: int) -> int:
        if value not in BAUD_RATES:
            raise ValueError(f"must be one of {', '.join(map(str, BAUD_RATES))}")
        return value


class Cb405Settings(BoardSettings):
    """The motion board: its port, and the settings written to it at start."""

    watchdog_ms: int = Field(default=1500, ge=100, le=10000)
    joy_deadband_permille: int = Field(default=100, ge=0, le=500)


class PicSettings(BoardSettings):
    """The sonar board."""


class BoardsSettings(_Model):
    cb405: Cb405Settings
    pic: PicSettings


class CycleSettings(_Model):
    period_s: FiniteFloat = Field(default=1.0, ge=0.1, le=10.0)


class SwitchSettings(_Model):
    low_m: FiniteFloat = Field(default=0.45, gt=0.0)
    high_m: FiniteFloat = Field(default=0.55, gt=0.0)

    @model_validator(mode="after")
    def _ordered(self) -> SwitchSettings:
        if not self.low_m < self.high_m:
            raise ValueError(f"low_m ({self.low_m}) must be below high_m ({self.high_m})")
        return self


class FuzzySettings(_Model):
    avoid: Path = Path("fuzzy/avoid.toml")
    seek: Path = Path("fuzzy/seek.toml")
    goal_tolerance_m: FiniteFloat = Field(default=0.25, gt=0.0, le=2.0)

    _paths = field_validator("avoid", "seek", mode="before")(_relative)


class GovernorConfig(_Model):
    """The last stage before the wire (see docs/safety.md)."""

    # None: the chair file's limits.
    max_wheel_speed_m_s: FiniteFloat | None = Field(default=None, gt=0.0, le=1.0)
    max_accel_m_s2: FiniteFloat | None = Field(default=None, gt=0.0, le=2.0)
    stop_distance_m: FiniteFloat = Field(default=0.25, ge=0.05, le=2.0)
    lateral_margin_m: FiniteFloat = Field(default=0.05, ge=0.0, le=0.5)


class FaultsSettings(_Model):
    max_consecutive_failures: int = Field(default=2, ge=1, le=20)
    sonar_max_age_s: FiniteFloat = Field(default=1.0, gt=0.0, le=60.0)
    sweep_stall_cycles: int = Field(default=2, ge=1, le=100)


class PoseSettings(_Model):
    x: FiniteFloat
    y: FiniteFloat
    theta: FiniteFloat


class StartSettings(_Model):
    # Where the chair stands when the daemon starts; none: wait for a `pose` request.
    pose: PoseSettings | None = None


class DaemonConfig(_Model):
    """The whole of wheelchaird.toml."""

    map: Path
    chair: Path = Path("chair.toml")
    boards: BoardsSettings
    control: ControlSettings = ControlSettings()
    telemetry: TelemetrySettings = TelemetrySettings()
    cycle: CycleSettings = CycleSettings()
    switch: SwitchSettings = SwitchSettings()
    fuzzy: FuzzySettings = FuzzySettings()
    localisation: LocalisationSettings = LocalisationSettings()  # which estimator runs
    ekf: EkfParams = EkfParams()  # the navigation core's own model of the [ekf] table
    governor: GovernorConfig = GovernorConfig()
    route: RouteSettings = RouteSettings()  # intermediate target points (wheelchaird/route.py)
    faults: FaultsSettings = FaultsSettings()
    start: StartSettings = StartSettings()
    view: ViewSettings = ViewSettings()  # wheelchair-view's address (the daemon ignores it)
    source: Path | None = Field(default=None, exclude=True)

    _paths = field_validator("map", "chair", mode="before")(_relative)

    @field_validator("telemetry", mode="before")
    @classmethod
    def _telemetry_path(cls, value: Any, info: ValidationInfo) -> Any:
        if isinstance(value, dict) and isinstance(value.get("path"), str):
            value = dict(value, path=str(_relative(value["path"], info)))
        return value


def _check_watchdog(config: DaemonConfig, path: Path | str) -> None:
    # A command arrives once a period; a watchdog shorter than 1.5 periods
    # would trip on the normal jitter of one late cycle.
    minimum_ms = math.ceil(1.5 * config.cycle.period_s * 1000.0)
    if config.boards.cb405.watchdog_ms < minimum_ms:
        raise ConfigError(
            f"{path}: boards.cb405.watchdog_ms: {config.boards.cb405.watchdog_ms} ms is shorter than "
            f"1.5 periods of cycle.period_s = {config.cycle.period_s} s (needs >= {minimum_ms})"
        )


def _is_file(file: Path) -> bool:
    # is_file() lets some OSErrors through (ENAMETOOLONG for a component over 255 bytes, ELOOP...):
    # a path the system cannot even look up is a file that is not there.
    try:
        return Path(file).is_file()
    except OSError:
        return False


def _check_files(config: DaemonConfig, path: Path | str) -> None:
    named = {"map": config.map, "chair": config.chair, "fuzzy.avoid": config.fuzzy.avoid, "fuzzy.seek": config.fuzzy.seek}
    problems = [f"{path}: {field}: file not found: {file}" for field, file in named.items() if not _is_file(file)]
    if problems:
        raise ConfigError("\n".join(problems))


def config_from_dict(data: dict[str, Any], path: Path | str, check_files: bool = True) -> DaemonConfig:
    """Validate a config already read (e.g. a test's, or one with overrides) as if read from `path`."""
    base = Path(path).resolve().parent
    try:
        config = DaemonConfig.model_validate(dict(data, source=str(path)), context={"base": base})
    except ValidationError as exc:
        raise ConfigError(format_validation_error(path, exc)) from exc
    _check_watchdog(config, path)
    if check_files:
        _check_files(config, path)
    return config


def load_config(path: Path | str = DEFAULT_CONFIG) -> DaemonConfig:
    """Read and validate the daemon's config; ConfigError names the file, the field and the problem."""
    return config_from_dict(read_toml(path), path)
