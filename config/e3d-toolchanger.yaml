# E3D Toolchanger with the Open5x-style 5-axis conversion (TAMS printer lab, Uni Hamburg):
# the reference machine. X/Y move the tool head, Z the bed carriage; the tilting cradle (A,
# about machine X) sits on the carriage and carries the rotating 45 mm platter (B).
# Values marked "probed" are measured by calibration (c5xd stores the results and they
# override these through Machine.with_calibration); the numbers here are nominal.
name: E3D Toolchanger 5-axis (TAMS)
kind: rotary_bed
flavour: rrf                  # RepRapFirmware 3.5 on a Duet 3
axes:
  x: {letter: X, min: -20, max: 300, max_speed: 200}
  y: {letter: Y, min: -10, max: 200, max_speed: 200}
  z: {letter: Z, min: 0, max: 250, max_speed: 20}
  tilt: {letter: A, min: -95, max: 95, sign: 1, max_speed: 120}      # deg, deg/s
  rotate: {letter: B, sign: 1, wrap: false, max_speed: 360}           # continuous, unbounded
geometry:
  c_A: [150.0, 100.0, 40.0]   # probed: a point on the tilt axis (machine frame, A = 0)
  u_A: [1.0, 0.0, 0.0]        # tilt about machine X
  c_B: [150.0, 100.0, 52.0]   # probed: platter centre on its top surface (A = 0)
  u_B: [0.0, 0.0, 1.0]        # probed with c_B: the rotation axis
platter: {diameter: 45.0, thickness: 6.0}
feed: {model: xyz}            # rotary axes under RRF's NIST rule; inverse_time (G93) also works
motion:
  tolerance: 0.01             # mm, tip deviation between points
  max_rotary_step: 5.0        # deg per move, A and B
  singularity_deg: 0.05       # normals closer than this to the B axis hold B still
  travel_speed: 120
  travel_lift: 1.0
  retract_length: 0.8
  retract_speed: 35
  rotate_clearance: 5.0
  small_rotation: 10.0
materials:
  pla-white: {filament_diameter: 1.75, flow: 1.0, temperature: 205, bed_temperature: 60}
  pla-red: {filament_diameter: 1.75, flow: 1.0, temperature: 205, bed_temperature: 60}
  conductive-ink: {filament_diameter: 4.7, flow: 1.0, temperature: 0}   # syringe bore
tools:
  - {name: T0, number: 0, kind: extruder, nozzle_diameter: 0.5, material: pla-white,
     offset: [0.0, 0.0, 0.0]}          # probed
  - {name: T1, number: 1, kind: extruder, nozzle_diameter: 0.5, material: pla-red,
     offset: [0.0, 0.0, 0.0]}          # probed
  - {name: T2, number: 2, kind: probe, offset: [0.0, 0.0, 0.0]}        # pressure probe; probed
  - {name: T3, number: 3, kind: syringe, nozzle_diameter: 0.41, material: conductive-ink,
     offset: [0.0, 0.0, 0.0]}          # probed
conformal_tool: T1            # the base part is printed 3-axis with T0, the conformal layer with T1
tool_offsets_by: firmware     # G10 offsets in the start G-code; RRF applies them on tool select
head:                         # high-clearance extruder, from the CAD, head frame (tip at origin)
  clearance: 0.2
  solids:
    - {name: nozzle, type: cone, z0: 0.0, z1: 4.0, r0: 0.5, r1: 3.0}
    - {name: heater block, type: box, min: [-8.0, -5.0, 4.0], max: [8.0, 11.0, 15.0]}
    - {name: carriage, type: box, min: [-35.0, -30.0, 45.0], max: [35.0, 40.0, 90.0]}
gcode:
  progress: true
  start: |
    ; start: {job_name} on {machine}
    M140 S{bed_temperature}
    G28
    G10 P{tool_number} X{tool_offset_x} Y{tool_offset_y} Z{tool_offset_z}
    M568 P{tool_number} S{temperature} A2
    T{tool_number}
    M116 P{tool_number}
    M190 S{bed_temperature}
  end: |
    M568 P{tool_number} A0
    T-1
    G0 A0
    M140 S0
    M84
