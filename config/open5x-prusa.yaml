# Open5x conversion of a Prusa i3 MK3S (Duet 2 WiFi, RepRapFirmware 3): a tilting cradle (U,
# about machine X) carrying a rotating platter (V). The firmware drives U and V as *linear*
# axes, so F is read over all five axes with degrees counted as mm (feed model "all"), and V
# has ordinary M208 limits: long jobs unwind it during travel.
# Values marked "probed" are measured by calibration and overridden by its results.
name: Open5x Prusa i3 MK3S
kind: rotary_bed
flavour: rrf
axes:
  x: {letter: X, min: 0, max: 250, max_speed: 150}
  y: {letter: Y, min: -4, max: 210, max_speed: 150}
  z: {letter: Z, min: 0, max: 210, max_speed: 12}
  tilt: {letter: U, min: -90, max: 90, max_speed: 90}
  rotate: {letter: V, min: -3600, max: 3600, max_speed: 300}
geometry:
  c_A: [125.0, 105.0, 35.0]   # probed
  u_A: [1.0, 0.0, 0.0]
  c_B: [125.0, 105.0, 45.0]   # probed
  u_B: [0.0, 0.0, 1.0]
platter: {diameter: 50.0, thickness: 5.0}
feed: {model: all}
motion: {tolerance: 0.01, max_rotary_step: 5.0, travel_speed: 100, retract_length: 0.8}
materials:
  pla: {filament_diameter: 1.75, flow: 1.0, temperature: 210, bed_temperature: 60}
tools:
  - {name: T0, number: 0, nozzle_diameter: 0.4, material: pla, offset: [0.0, 0.0, 0.0]}   # probed
conformal_tool: T0
head:
  clearance: 0.2
  solids:
    - {name: nozzle, type: cone, z0: 0.0, z1: 3.5, r0: 0.5, r1: 3.0}
    - {name: heater block, type: box, min: [-10.0, -8.0, 3.5], max: [10.0, 8.0, 15.0]}
    - {name: extruder, type: box, min: [-30.0, -25.0, 30.0], max: [30.0, 30.0, 90.0]}
gcode:
  start: |
    G28
    M190 S{bed_temperature}
    M109 S{temperature}
    T{tool_number}
  end: |
    M104 S0
    M140 S0
    G0 U0
    M84
