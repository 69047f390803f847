"""Slicing settings: the options of `c5x slice`, validated once, with messages naming the option."""
from __future__ import annotations

import math
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from .errors import SliceInputError

STRATEGIES = ("geodesic", "projection")


class SliceSettings(BaseModel):
    # strict: `true` is not a width and "0.5" is not a number (a JSON or YAML typo, not a value);
    # whole numbers are accepted where a number is asked for
    model_config = ConfigDict(extra="forbid", frozen=True, strict=True)

    pattern: Literal["contour", "zigzag"] = "contour"
    angle: float = Field(0.0, description="zig-zag scan-line direction in the projection plane, degrees")
    width: float = Field(0.5, gt=0.05, le=5.0, description="nominal bead width w, mm")
    layer_height: float = Field(0.2, gt=0.01, le=2.0, description="bead height h, mm")
    speed: float = Field(20.0, gt=0.0, le=1000.0, description="tip speed relative to the part, mm/s")
    strategy: Literal["geodesic", "projection"] = "geodesic"
    units: Literal["mm", "inch", "m"] = Field("mm", description="the unit the mesh and boundary files are drawn in")
    compensation: bool = True
    compensation_method: Literal["auto", "greedy", "global"] = Field(
        "auto", description="greedy: the thesis's pass; global: all widths chosen together; "
                            "auto: greedy for projection (global once it splits), global for geodesic")
    gap_fill: bool = True
    perimeters: int = Field(1, ge=0, le=100, description="zig-zag: perimeter loops before the scan-lines")
    min_width_factor: float = Field(0.75, gt=0.0, le=1.0)
    max_width_factor: float = Field(1.5, ge=1.0, le=4.0)
    max_width_jump: float = Field(0.15, gt=0.0, le=1.0,
                                  description="global widths: most a bead's width may differ from its neighbour's, in w")
    max_segment: float = Field(0.2, gt=0.005, le=10.0, description="longest segment between tool-path points, mm")
    snap_tolerance: float = Field(0.5, gt=0.0, le=50.0, description="how far a boundary point may be from the surface, mm")
    coverage_samples: int = Field(40_000, ge=1000, le=5_000_000)
    split_angle: float | None = Field(
        55.0, description="projection: a region whose normals spread more than this from its projection "
                          "direction is split into sub-regions with their own directions, degrees; 0 or None: never")

    @field_validator("split_angle")
    @classmethod
    def _check_split_angle(cls, v: float | None) -> float | None:
        if v is not None and v != 0 and not (10.0 <= v < 90.0):
            raise ValueError("must be 0 (never split) or from 10 up to (not including) 90 degrees")
        return v

    @model_validator(mode="after")
    def _check(self) -> "SliceSettings":
        if not math.isfinite(self.angle):
            raise ValueError("angle must be a finite number of degrees")
        if self.layer_height >= self.width:
            raise ValueError(f"layer_height ({self.layer_height} mm) must be smaller than width ({self.width} mm)")
        return self

    @property
    def width_method(self) -> str:
        if not self.compensation:
            return "off"
        if self.compensation_method != "auto":
            return self.compensation_method
        return "greedy" if self.strategy == "projection" else "global"

    @classmethod
    def parse(cls, data: dict | None = None, **overrides) -> "SliceSettings":
        """Build settings from user data, turning pydantic's report into one SliceInputError line."""
        merged = {**(data or {}), **{k: v for k, v in overrides.items() if v is not None}}
        try:
            return cls(**merged)
        except ValidationError as exc:
            raise SliceInputError(describe_validation_error(exc)) from None
        except TypeError as exc:
            raise SliceInputError(f"settings: {exc}") from None


def describe_validation_error(exc: ValidationError) -> str:
    parts = []
    for err in exc.errors():
        where = ".".join(str(p) for p in err.get("loc", ())) or "settings"
        msg = err.get("msg", "invalid")
        if err.get("type") == "extra_forbidden":
            msg = "unknown option"
        got = err.get("input")
        got_s = f" (got {got!r})" if where != "settings" and not isinstance(got, dict) else ""
        parts.append(f"setting '{where}': {msg}{got_s}")
    return "; ".join(parts)
