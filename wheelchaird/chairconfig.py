"""The daemon's model of config/chair.toml: drive geometry, limits, footprint and sonar mounts."""

from __future__ import annotations

import math
import tomllib
from pathlib import Path

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator

from wheelchaird.errors import ConfigError

__all__ = ["ChairConfig", "Drive", "Footprint", "Limits", "SensorMount", "load_chair", "format_validation_error"]


class _Model(BaseModel):
    # The emulator reads the same file and may know more keys: ignore them.
    model_config = ConfigDict(extra="ignore", frozen=True)


class Drive(_Model):
    """Differential drive: the paper's L and the encoders' resolution."""

    track_m: float = Field(gt=0.0, lt=5.0)
    wheel_radius_m: float = Field(gt=0.0, lt=2.0)
    encoder_counts_per_rev: int = Field(gt=0)


class Limits(_Model):
    """Speed and wheel-acceleration limits (the CB405's ACCEL_LIMIT)."""

    max_wheel_speed_m_s: float = Field(gt=0.0, le=1.0)
    accel_limit_m_s2: float = Field(gt=0.0, le=2.0)


class Footprint(_Model):
    """The chair's rectangle in the body frame (x forward, y left, origin mid-axle)."""

    length: float = Field(gt=0.0)
    width: float = Field(gt=0.0)
    axle_to_back: float = Field(ge=0.0)


class SensorMount(_Model):
    """One ultrasonic ranger: body-frame pose, beam half-angle (rad), range (m)."""

    name: str = Field(min_length=1)
    x: float
    y: float
    theta: float
    half_angle: float = Field(gt=0.0, lt=math.pi / 2)
    max_range: float = Field(gt=0.0, le=20.0)

    @field_validator("x", "y", "theta")
    @classmethod
    def _finite(cls, value: float) -> float:
        if not math.isfinite(value):
            raise ValueError("must be finite")
        return value


class ChairConfig(_Model):
    """Everything the navigation core needs to know about the chair."""

    name: str = "chair"
    drive: Drive
    limits: Limits
    footprint: Footprint
    sensors: list[SensorMount] = Field(min_length=1, max_length=8)

    @field_validator("sensors")
    @classmethod
    def _unique_names(cls, sensors: list[SensorMount]) -> list[SensorMount]:
        names = [s.name for s in sensors]
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise ValueError(f"duplicate sensor names {dup}")
        return sensors

    @property
    def counts_per_m(self) -> float:
        """Encoder counts per metre of wheel travel."""
        return self.drive.encoder_counts_per_rev / (2.0 * math.pi * self.drive.wheel_radius_m)

    def sensor_index(self, name: str) -> int:
        """Index of the sensor called `name` (KeyError if there is none)."""
        for i, s in enumerate(self.sensors):
            if s.name == name:
                return i
        raise KeyError(name)


def format_validation_error(path: Path | str, exc: ValidationError) -> str:
    """One line per problem: `file: field.path: message`."""
    lines = []
    for err in exc.errors():
        loc = ".".join(str(p) for p in err["loc"]) or "(top level)"
        lines.append(f"{path}: {loc}: {err['msg']}")
    return "\n".join(lines)


def read_toml(path: Path | str) -> dict:
    """Read a TOML file, turning every failure into a ConfigError naming the file."""
    p = Path(path)
    try:
        with p.open("rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError as exc:
        raise ConfigError(f"{p}: file not found") from exc
    except OSError as exc:
        raise ConfigError(f"{p}: cannot read: {exc.strerror or exc}") from exc
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{p}: not valid TOML: {exc}") from exc
    except UnicodeDecodeError as exc:  # tomllib decodes the whole file before parsing it
        raise ConfigError(f"{p}: not valid UTF-8 (TOML must be): byte {exc.start}: {exc.reason}") from exc
    except RecursionError as exc:  # tomllib recurses once per nesting level of an array or inline table
        raise ConfigError(f"{p}: not valid TOML: nested too deeply") from exc


def load_chair(path: Path | str) -> ChairConfig:
    """Load and validate a chair file; errors name the file and the field."""
    data = read_toml(path)
    try:
        return ChairConfig.model_validate(data)
    except ValidationError as exc:
        raise ConfigError(format_validation_error(path, exc)) from exc
