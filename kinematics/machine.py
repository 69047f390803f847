"""A validated machine: its config, its kinematics kind and its G-code flavour."""
from __future__ import annotations

from pathlib import Path

from kinematics.config import MachineConfig, read_config, validate
from kinematics.errors import MachineConfigError
from kinematics.flavours import get_flavour
from kinematics.kinds import load_kind


class Machine:
    def __init__(self, config: MachineConfig, source: str = "machine config"):
        self.config = config
        self.source = source
        self.kinematics = load_kind(config)
        self.flavour = get_flavour(config.flavour)
        self.tool = config.tool(config.conformal_tool)
        self.material = config.materials[self.tool.material]
        self.feed_model = config.feed.model or self.flavour.feed_model
        if self.feed_model == "inverse_time" and not self.flavour.inverse_time:
            raise MachineConfigError(f"{source}: feed.model: {self.flavour.title} has no G93 "
                                     "inverse-time mode; use xyz or all")

    @property
    def name(self) -> str:
        return self.config.name

    def with_flavour(self, flavour: str) -> "Machine":
        get_flavour(flavour)
        return self._replace({"flavour": flavour})

    def with_calibration(self, calibration: dict) -> "Machine":
        """A copy with probe results in place of the configured c_A, u_A, c_B, u_B and tool
        offsets (``{"tool_offsets": {"T0": [x, y, z], ...}}``, by tool name or number)."""
        calibration = dict(calibration or {})
        raw = self.config.model_dump(mode="python")
        geometry = dict(raw.get("geometry") or {})
        for key in ("c_A", "u_A", "c_B", "u_B"):
            if key in calibration:
                geometry[key] = calibration.pop(key)
        if geometry:
            raw["geometry"] = geometry
        offsets = calibration.pop("tool_offsets", None) or {}
        if calibration:
            raise MachineConfigError(f"calibration: unknown entries {sorted(calibration)} "
                                     "(known: c_A, u_A, c_B, u_B, tool_offsets)")
        for key, offset in offsets.items():
            hits = [t for t in raw["tools"] if t["name"] == str(key) or str(t["number"]) == str(key)]
            if not hits:
                raise MachineConfigError(f"calibration: tool_offsets: no tool {key!r}")
            hits[0]["offset"] = offset
        return self._replace(raw)

    def with_job(self, tool: str | None = None, material: str | None = None) -> "Machine":
        """The machine as a job asks for it: printing with `tool` (by name, or number as text)
        and `material` (its temperatures and filament then come from the material). A name the
        machine does not have is a MachineConfigError naming the setting and what there is."""
        if tool is None and material is None:
            return self
        raw = self.config.model_dump(mode="python")
        name = self.tool.name
        if tool is not None:
            hits = [t for t in raw["tools"] if t["name"] == str(tool) or str(t["number"]) == str(tool).lstrip("Tt")]
            printing = [t["name"] for t in raw["tools"] if t["kind"] != "probe" and t["nozzle_diameter"]]
            if not hits or hits[0]["name"] not in printing:
                raise MachineConfigError(f"setting 'tool': {self.name} has no tool {tool!r} to print with "
                                         f"(its tools: {', '.join(printing)})")
            name = hits[0]["name"]
            raw["conformal_tool"] = name
        if material is not None:
            if material not in raw["materials"]:
                raise MachineConfigError(f"setting 'material': {self.name} has no material {material!r} "
                                         f"(its materials: {', '.join(raw['materials'])})")
            for t in raw["tools"]:
                if t["name"] == name:
                    t["material"], t["temperature"] = material, None   # the material's temperature
        return Machine(validate(raw, self.source), self.source)

    def _replace(self, update: dict) -> "Machine":
        raw = {**self.config.model_dump(mode="python"), **update}
        return Machine(validate(raw, self.source), self.source)


def load_machine(source) -> Machine:
    """A machine from a YAML path or a dict; MachineConfigError naming the option if bad."""
    if isinstance(source, Machine):
        return source
    raw, name, base = read_config(source)
    if raw.get("urdf"):
        from kinematics.urdf import merge_urdf
        raw = merge_urdf(raw, (base or Path(".")) / raw["urdf"], name)
    config = validate(raw, name)
    return Machine(config, name)
