"""Slicing settings: the options of `c5x slice`, validated once, with messages naming the option."""
from __future__ import annotations

import math
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, PrivateAttr, ValidationError, field_validator, model_validator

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
    layers: int = Field(1, ge=1, le=50, description="conformal layers, each laid on the one below: layer k on the "
                                                     "surface offset by (k-1)·layer_height along its normals")
    layer_inset: float = Field(0.0, ge=0.0, le=10.0, description="each layer's boundary lies this much inside the "
                                                                  "one below's, mm")
    folds: Literal["refuse", "trim"] = Field(
        "refuse", description="where the layers' offset surfaces fold (the part concave with a radius under the "
                              "layers' height): refuse the job naming the place, or trim each layer's region away "
                              "from it")
    angles: list[float] | None = Field(None, min_length=1, max_length=50,
                                       description="zig-zag angle per layer, repeated in turn (0, 90: crossing "
                                                   "layers); in place of angle")
    patterns: list[Literal["contour", "zigzag"]] | None = Field(
        None, min_length=1, max_length=50, description="pattern per layer, repeated in turn; in place of pattern")
    square_to: float | None = Field(
        None, description="zig-zag: lines square to those of a layer at this angle (the geodesics normal to its "
                          "reference curve), so they cross it at 90° on a curved surface too; degrees")
    seam: Literal["nearest", "aligned", "concave"] = Field(
        "nearest", description="where a joined contour starts: nearest the nozzle, aligned on one line from the "
                               "region's centre, or hidden in the sharpest concave place of the boundary")
    join_contours: bool = Field(True, description="contour rings joined into one extrusion where the region allows")
    tool: str | None = Field(None, min_length=1, max_length=64,
                             description="the machine's tool to print with (default: its conformal_tool)")
    material: str | None = Field(None, min_length=1, max_length=64,
                                 description="one of the machine's materials (default: the tool's)")
    # the daemon's, not slicing's: whether the part is probed and the layers re-sliced on its
    # real surface before printing (c5xd/probing/registrations.py)
    registration: Literal["off", "probe"] = Field(
        "off", description="probe: before the first layer the daemon probes the part, fits its "
                           "real pose and shape, and prints on that surface; off: on the mesh")
    # where the part sits on the platter; slicing works in the part frame and ignores it, the
    # kinematics, collision check and verify use it (kinematics/placement.py)
    placement: Literal["identity", "auto", "machine", "base"] | list[list[float]] | None = Field(
        None, description="the part on the platter: identity (the mesh is drawn in the platter "
                          "frame, the default), auto (on its lowest flat face, centred on the B "
                          "axis), machine (the mesh is in the machine's bed coordinates, as a "
                          "3-axis slicer placed it), base (onto the base part's G-code print), "
                          "or a rigid 4x4 part-to-platter matrix")
    split_angle: float | None = Field(
        55.0, description="projection: a region whose normals spread more than this from its projection "
                          "direction is split into sub-regions with their own directions, degrees; 0 or None: never")
    # set by for_layer, not by a user: this layer's zig-zag lines cross (or are crossed by) a
    # neighbouring layer's at 90°, so the slice keeps them straight (squareness.py)
    _crossing: bool = PrivateAttr(False)

    @field_validator("placement", mode="before")
    @classmethod
    def _check_placement(cls, v):
        names = ("identity", "auto", "machine", "base")
        if v is None or (isinstance(v, str) and v in names):
            return v
        rows = v if isinstance(v, list) and len(v) == 4 else None
        if rows is None or any(not isinstance(r, list) or len(r) != 4 for r in rows) or any(
                isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(x)
                for r in rows for x in r):
            raise ValueError("must be identity, auto, machine, base or a 4x4 matrix of numbers "
                             "(part -> platter)")
        R = [r[:3] for r in rows[:3]]
        gram = [[sum(R[i][k] * R[j][k] for k in range(3)) for j in range(3)] for i in range(3)]
        det = (R[0][0] * (R[1][1] * R[2][2] - R[1][2] * R[2][1]) - R[0][1] * (R[1][0] * R[2][2] - R[1][2] * R[2][0])
               + R[0][2] * (R[1][0] * R[2][1] - R[1][1] * R[2][0]))
        if (any(abs(gram[i][j] - (i == j)) > 1e-6 for i in range(3) for j in range(3)) or det <= 0
                or any(abs(x - y) > 1e-12 for x, y in zip(rows[3], (0, 0, 0, 1)))):
            raise ValueError("must be a rigid transform: rotation and translation only, last row 0 0 0 1")
        return [[float(x) for x in r] for r in rows]

    @field_validator("split_angle")
    @classmethod
    def _check_split_angle(cls, v: float | None) -> float | None:
        if v is not None and v != 0 and not (10.0 <= v < 90.0):
            raise ValueError("must be 0 (never split) or from 10 up to (not including) 90 degrees")
        return v

    @model_validator(mode="after")
    def _check(self) -> "SliceSettings":
        if not math.isfinite(self.angle) or not all(math.isfinite(a) for a in self.angles or ()):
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

    def for_layer(self, k: int) -> "SliceSettings":
        """The settings layer k (1-based) is sliced with: its pattern and angle from the lists."""
        update = {"layers": 1, "angles": None, "patterns": None}
        if self.patterns:
            update["pattern"] = self.layer_pattern(k)
        if self.angles:
            update["angle"] = self.layer_angle(k)
            if self._squared(k):   # crossing the layer below: square to its lines on the surface
                update["square_to"] = self.layer_angle(k - 1)
        out = self.model_copy(update=update)
        out._crossing = self._crosses_below(k) or self._crosses_below(k + 1)
        return out

    def layer_angle(self, k: int) -> float:
        return float(self.angles[(k - 1) % len(self.angles)]) if self.angles else self.angle

    def layer_pattern(self, k: int) -> str:
        return self.patterns[(k - 1) % len(self.patterns)] if self.patterns else self.pattern

    def _squared(self, k: int) -> bool:
        """Whether layer k's zig-zag lines are laid square to layer k − 1's: it crosses a zig-zag
        at 90° whose lines are parallels (a layer squared to one below has the parallels' normals
        as lines, and lines square to those are parallels again)."""
        return self._crosses_below(k) and not self._squared(k - 1)

    def _crosses_below(self, k: int) -> bool:
        """Whether layers k and k − 1 are zig-zags whose lines cross at 90°."""
        if k < 2 or k > self.layers or self.layer_pattern(k) != "zigzag" or self.layer_pattern(k - 1) != "zigzag":
            return False
        return abs(((self.layer_angle(k) - self.layer_angle(k - 1)) % 180.0) - 90.0) < 1e-9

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
