# A Voron/Jubilee-style 5-axis build on Klipper: the cradle tilts about machine Y (G-code axis B,
# motor turning the other way: sign -1) and the platter rotates on C. Klipper's printer.cfg has
# B and C as [manual_stepper b] and [manual_stepper c] (config/klipper/printer.cfg: limits,
# speeds and accelerations as here); a config file cannot make them G-code axes, so every job
# does, after homing (MANUAL_STEPPER STEPPER=b GCODE_AXIS=B: {register_axes}), and hands them
# back at its end and on a cancel ({release_axes}). Klipper reads F over X/Y/Z; the extra axes
# follow in the same time. Values marked "probed" are measured by calibration and overridden by
# its results.
name: Klipper 5-axis (tilt about Y)
kind: rotary_bed
flavour: klipper
axes:
  # max_speed/max_accel: printer.cfg's max_velocity/max_accel (X, Y), max_z_velocity/max_z_accel
  x: {letter: X, min: 0, max: 350, max_speed: 300, max_accel: 3000}
  y: {letter: Y, min: 0, max: 350, max_speed: 300, max_accel: 3000}
  z: {letter: Z, min: 0, max: 300, max_speed: 25, max_accel: 500}
  # stepper: the NAME of [manual_stepper NAME]; max_accel: its accel (deg/s²)
  tilt: {letter: B, min: -100, max: 100, sign: -1, max_speed: 180, max_accel: 1000, stepper: b}
  rotate: {letter: C, max_speed: 720, max_accel: 3000, stepper: c}
geometry:
  c_A: [175.0, 175.0, 30.0]   # probed
  u_A: [0.0, 1.0, 0.0]        # tilt about machine Y
  c_B: [175.0, 175.0, 42.0]   # probed
  u_B: [0.0, 0.0, 1.0]
platter: {diameter: 60.0, thickness: 6.0}
feed: {model: xyz}
# printer.cfg's [printer] (the time estimate plans moves as klippy does: kinematics/motion.py)
planner: {square_corner_velocity: 5, minimum_cruise_ratio: 0.5}
materials:
  pla: {filament_diameter: 1.75, flow: 0.98, temperature: 215, bed_temperature: 60}
tools:
  - {name: T0, number: 0, nozzle_diameter: 0.4, material: pla, offset: [0.0, 0.0, 0.0]}   # probed
conformal_tool: T0
tool_offsets_by: gcode        # no firmware tool offsets: the G-code carries them
head:
  clearance: 0.2
  solids:
    - {name: nozzle, type: cone, z0: 0.0, z1: 4.0, r0: 0.5, r1: 3.5}
    - {name: toolhead, type: box, min: [-25.0, -25.0, 12.0], max: [25.0, 35.0, 70.0]}
gcode:
  start: |
    G28
    {register_axes}
    M190 S{bed_temperature}
    M109 S{temperature}
  end: |
    TURN_OFF_HEATERS
    G0 B0
    {release_axes}
    M84
