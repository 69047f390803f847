"""Machine configuration: the YAML schema, validated once at load.

Every option is read here, with its range; a bad value is a MachineConfigError that names the
option (``axes.tilt.min``), never a traceback from deep inside the maths. Values that probing
measures (``geometry.c_A``, ``geometry.c_B``, each tool's ``offset``) are overridden by
calibration results through ``Machine.with_calibration``.
"""
from __future__ import annotations

import math
import re
import string
from pathlib import Path
from typing import Literal, Optional

import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from kinematics.errors import MachineConfigError

Vec3 = tuple[float, float, float]
_STEPPER_NAME = re.compile(r"[a-z0-9_]+")

# Placeholders the start/end templates may use; the writer fills them in.
TEMPLATE_FIELDS = (
    "job_name", "flavour", "machine", "tool", "tool_number", "temperature", "bed_temperature",
    "filament_diameter", "nozzle_diameter", "tool_offset_x", "tool_offset_y", "tool_offset_z",
    "estimated_seconds", "filament_mm",
    # the flavour's lines that make the rotary axes G-code axes / hand them back (Klipper's
    # MANUAL_STEPPER ... GCODE_AXIS; empty for firmwares whose config has them)
    "register_axes", "release_axes",
)


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class LinearAxis(_Strict):
    letter: str
    min: float
    max: float
    max_speed: float = Field(200.0, gt=0, description="mm/s")
    # the planner's (kinematics/motion.py); None: the flavour's default. Klipper: X's is the
    # toolhead's max_accel, Z's its max_z_accel
    max_accel: Optional[float] = Field(None, gt=0, description="mm/s², None: the firmware's")
    jerk: Optional[float] = Field(None, ge=0, description="mm/s a junction may change the "
                                  "axis's speed at once (RRF M566, Marlin's classic jerk)")
    home: Optional[float] = Field(None, description="where G28 leaves the axis, None: min")

    @model_validator(mode="after")
    def _range(self):
        if not self.min < self.max:
            raise ValueError(f"min ({self.min:g}) must be below max ({self.max:g})")
        return self


class RotaryAxis(_Strict):
    letter: str
    min: Optional[float] = None  # None: unbounded (continuous rotation)
    max: Optional[float] = None
    sign: Literal[1, -1] = 1  # a motor that turns the other way: -1, not a code change
    wrap: bool = False  # the firmware reads the angle modulo 360 and takes the short way
    max_speed: float = Field(360.0, gt=0, description="deg/s")
    max_accel: Optional[float] = Field(None, gt=0, description="deg/s², None: the firmware's")
    # deg/s a junction may change its speed at once (Klipper: INSTANTANEOUS_CORNER_VELOCITY of
    # the registration, 1 unless set; RRF M566)
    jerk: Optional[float] = Field(None, ge=0, description="deg/s, None: the firmware's")
    # Klipper: the [manual_stepper NAME] that drives this axis (None: the letter, lower-case)
    stepper: Optional[str] = None

    @field_validator("stepper")
    @classmethod
    def _stepper(cls, v):
        if v is not None and not _STEPPER_NAME.fullmatch(v):
            raise ValueError(f"a Klipper manual_stepper name is lower-case letters, digits and _ "
                             f"(the NAME of [manual_stepper NAME]), got {v!r}")
        return v

    @model_validator(mode="after")
    def _range(self):
        if self.min is not None and self.max is not None and not self.min < self.max:
            raise ValueError(f"min ({self.min:g}) must be below max ({self.max:g})")
        return self


def _letter(v: str) -> str:
    if not (isinstance(v, str) and len(v) == 1 and v.upper() in string.ascii_uppercase
            and v.upper() not in "EFGMNPST"):
        raise ValueError(f"axis letter must be one letter other than E F G M N P S T, got {v!r}")
    return v.upper()


class Axes(_Strict):
    x: LinearAxis
    y: LinearAxis
    z: LinearAxis
    tilt: Optional[RotaryAxis] = None
    rotate: Optional[RotaryAxis] = None

    @model_validator(mode="after")
    def _letters(self):
        letters = [_letter(a.letter) for a in (self.x, self.y, self.z, self.tilt, self.rotate) if a]
        if len(set(letters)) != len(letters):
            raise ValueError(f"axis letters must differ, got {letters}")
        return self


def _unit(v: Vec3, what: str) -> Vec3:
    n = math.sqrt(sum(c * c for c in v))
    if not n > 1e-9:
        raise ValueError(f"{what} must be a non-zero direction, got {list(v)}")
    return tuple(c / n for c in v)


class Geometry(_Strict):
    c_A: Vec3  # probed: a point on the tilt axis, machine frame, at A = 0
    u_A: Vec3 = (1.0, 0.0, 0.0)
    c_B: Vec3  # probed: platter centre on its top surface, machine frame, at A = 0
    u_B: Vec3 = (0.0, 0.0, 1.0)

    @field_validator("u_A", "u_B")
    @classmethod
    def _dir(cls, v, info):
        return _unit(v, info.field_name)

    @model_validator(mode="after")
    def _not_parallel(self):
        if abs(sum(a * b for a, b in zip(self.u_A, self.u_B))) > 1 - 1e-6:
            raise ValueError("u_A and u_B must not be parallel")
        return self


class Platter(_Strict):
    diameter: float = Field(gt=0)
    thickness: float = Field(5.0, gt=0)
    # the bed heater's: no door (console, dashboard, OctoPrint API) sets a target above it
    max_temperature: float = Field(150.0, gt=0, description="°C the bed may be set to at most")


class Feed(_Strict):
    # None: the flavour's default (see kinematics/flavours)
    model: Optional[Literal["xyz", "all", "inverse_time"]] = None


class Motion(_Strict):
    tolerance: float = Field(0.01, gt=0, description="mm, tip deviation between points")
    max_rotary_step: float = Field(5.0, gt=0, description="deg per move, A and B")
    singularity_deg: float = Field(0.05, ge=0, lt=5, description="tilt below which B is held")
    travel_speed: float = Field(100.0, gt=0, description="mm/s")
    travel_lift: float = Field(1.0, ge=0, description="mm, along the tool axis")
    retract_length: float = Field(0.8, ge=0, description="mm of filament")
    retract_speed: float = Field(35.0, gt=0, description="mm/s")
    rotate_clearance: float = Field(5.0, ge=0, description="mm above anything that can swing")
    small_rotation: float = Field(10.0, ge=0, description="deg a travel may turn at lift height")


class Planner(_Strict):
    """The firmware's motion planner settings the time estimate follows (kinematics/motion.py);
    None: the flavour's default (its firmware's documented one)."""
    accel: Optional[float] = Field(None, gt=0, description="mm/s², printing moves (M204 P)")
    travel_accel: Optional[float] = Field(None, gt=0, description="mm/s², moves without E (M204 T)")
    # Klipper [printer]
    square_corner_velocity: Optional[float] = Field(None, ge=0, description="mm/s")
    minimum_cruise_ratio: Optional[float] = Field(None, ge=0, lt=1)
    # Marlin JUNCTION_DEVIATION_MM
    junction_deviation: Optional[float] = Field(None, ge=0, description="mm")
    # the extruder: Klipper's max_extrude_only_velocity/accel and instantaneous_corner_velocity,
    # RRF/Marlin's E max speed, accel and jerk
    extrude_speed: Optional[float] = Field(None, gt=0, description="mm/s of filament")
    extrude_accel: Optional[float] = Field(None, gt=0, description="mm/s² of filament")
    extrude_jerk: Optional[float] = Field(None, ge=0, description="mm/s of filament")


class Material(_Strict):
    filament_diameter: float = Field(gt=0)
    flow: float = Field(1.0, gt=0)
    temperature: float = Field(200.0, ge=0)
    bed_temperature: float = Field(0.0, ge=0)


class Tool(_Strict):
    name: str
    number: int = Field(ge=0)
    kind: Literal["extruder", "probe", "syringe"] = "extruder"
    nozzle_diameter: Optional[float] = Field(None, gt=0)
    offset: Vec3 = (0.0, 0.0, 0.0)  # probed: tool tip relative to the reference tool
    material: Optional[str] = None
    temperature: Optional[float] = Field(None, ge=0)
    # the tool heater's: no door (console, dashboard, OctoPrint API) sets a target above it
    max_temperature: float = Field(350.0, gt=0, description="°C the heater may be set to at most")


class Solid(_Strict):
    """A simple solid of the print head, in the head frame: origin at the nozzle tip, axes
    parallel to the machine's (the head does not rotate), +z up the nozzle."""
    name: str
    type: Literal["cone", "cylinder", "box"]
    z0: Optional[float] = None  # cone/cylinder: bottom and top heights
    z1: Optional[float] = None
    r0: Optional[float] = Field(None, ge=0)  # cone radius at z0 and z1; cylinder radius r0
    r1: Optional[float] = Field(None, ge=0)
    centre: tuple[float, float] = (0.0, 0.0)
    min: Optional[Vec3] = None  # box corners
    max: Optional[Vec3] = None

    @model_validator(mode="after")
    def _shape(self):
        need = {"cone": ("z0", "z1", "r0", "r1"), "cylinder": ("z0", "z1", "r0"),
                "box": ("min", "max")}[self.type]
        missing = [k for k in need if getattr(self, k) is None]
        if missing:
            raise ValueError(f"{self.type} {self.name!r} needs {', '.join(missing)}")
        if self.type == "box":
            if not all(a < b for a, b in zip(self.min, self.max)):
                raise ValueError(f"box {self.name!r}: min must be below max on every axis")
        elif not self.z0 < self.z1:
            raise ValueError(f"{self.type} {self.name!r}: z0 must be below z1")
        return self


class Head(_Strict):
    solids: list[Solid] = []
    clearance: float = Field(0.0, ge=0, description="mm added around every solid")


class Gcode(_Strict):
    start: str = ""
    end: str = ""
    progress: bool = True
    decimals: int = Field(3, ge=1, le=6)

    @field_validator("start", "end")
    @classmethod
    def _placeholders(cls, v):
        for _, field, _, _ in string.Formatter().parse(v):
            if field is not None and field not in TEMPLATE_FIELDS:
                raise ValueError(f"unknown placeholder {{{field}}} (known: {', '.join(TEMPLATE_FIELDS)})")
        return v


class MachineConfig(_Strict):
    name: str
    kind: str = "rotary_bed"
    flavour: str = "rrf"
    urdf: Optional[str] = None  # geometry and axis ranges from a URDF joint chain
    axes: Axes
    geometry: Optional[Geometry] = None
    platter: Platter
    feed: Feed = Feed()
    motion: Motion = Motion()
    planner: Planner = Planner()
    materials: dict[str, Material]
    tools: list[Tool]
    conformal_tool: str
    tool_offsets_by: Literal["firmware", "gcode"] = "firmware"
    head: Head = Head()
    gcode: Gcode = Gcode()

    @field_validator("kind")
    @classmethod
    def _kind(cls, v):
        from kinematics.kinds import kind_names
        if v not in kind_names():
            raise ValueError(f"unknown machine kind {v!r} (known: {', '.join(kind_names())})")
        return v

    @field_validator("flavour")
    @classmethod
    def _flavour(cls, v):
        from kinematics.flavours import flavour_names
        if v not in flavour_names():
            raise ValueError(f"unknown G-code flavour {v!r} (known: {', '.join(flavour_names())})")
        return v

    @model_validator(mode="after")
    def _tools(self):
        names = [t.name for t in self.tools]
        if len(set(names)) != len(names):
            raise ValueError(f"tools: names must differ, got {names}")
        for t in self.tools:
            if t.material is not None and t.material not in self.materials:
                raise ValueError(f"tools: {t.name}: unknown material {t.material!r}")
        tool = self.tool(self.conformal_tool) if self.conformal_tool in names else None
        if tool is None:
            raise ValueError(f"conformal_tool: no tool named {self.conformal_tool!r} (tools: {names})")
        if tool.kind == "probe" or tool.nozzle_diameter is None or tool.material is None:
            raise ValueError(f"conformal_tool: {tool.name} must be an extruder with nozzle_diameter and material")
        return self

    def tool(self, name: str) -> Tool:
        for t in self.tools:
            if t.name == name:
                return t
        raise MachineConfigError(f"no tool named {name!r}")


def format_validation_error(exc: ValidationError, source: str) -> str:
    parts = []
    for err in exc.errors():
        loc = ".".join(str(p) for p in err["loc"]) or "(top level)"
        msg = err["msg"]
        if err["type"] == "missing":
            msg = "missing (required)"
        elif err["type"] == "extra_forbidden":
            msg = "unknown option"
        elif msg.startswith("Value error, "):
            msg = msg[len("Value error, "):]
        parts.append(f"{loc}: {msg}")
    return f"{source}: " + "; ".join(parts)


def _read_yaml(path: Path) -> dict:
    try:
        raw = yaml.safe_load(path.read_text())
    except yaml.YAMLError as exc:
        raise MachineConfigError(f"{path}: not valid YAML: {' '.join(str(exc).split())}") from None
    if not isinstance(raw, dict):
        raise MachineConfigError(f"{path}: a machine config must be a YAML mapping")
    return raw


def _merge(base: dict, over: dict) -> dict:
    out = dict(base)
    for k, v in over.items():
        out[k] = _merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


def _without_urdf_values(base: dict) -> dict:
    """A base config's geometry and axis ranges give way to the derived config's URDF."""
    base = {k: v for k, v in base.items() if k != "geometry"}
    axes = base.get("axes") or {}
    base["axes"] = {k: {b: x for b, x in (v or {}).items() if b not in ("min", "max")}
                    for k, v in axes.items()}
    return base


def read_config(source) -> tuple[dict, str, Path | None]:
    """YAML path or dict -> (raw dict, name for messages, directory for relative paths).

    ``base: other.yaml`` (relative to the file) starts from another config and overrides it."""
    if isinstance(source, dict):
        return dict(source), "machine config", None
    path = Path(source)
    raw = _read_yaml(path)
    if "base" in raw:
        base_path = path.parent / str(raw.pop("base"))
        if not base_path.is_file():
            raise MachineConfigError(f"{path.name}: base: no such file {base_path}")
        base, _, _ = read_config(base_path)
        raw = _merge(_without_urdf_values(base) if raw.get("urdf") else base, raw)
    return raw, path.name, path.parent


def validate(raw: dict, source: str) -> MachineConfig:
    try:
        return MachineConfig.model_validate(raw)
    except ValidationError as exc:
        raise MachineConfigError(format_validation_error(exc, source)) from None
