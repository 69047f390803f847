# A plain 3-axis printer (a kind the kinematics accepts): no rotary axes, two hotends and a bed.
# It can print a conformal layer only where the surface faces straight up.
name: Cartesian test printer
kind: cartesian
flavour: marlin
axes:
  x: {letter: X, min: 0, max: 220}
  y: {letter: Y, min: 0, max: 220}
  z: {letter: Z, min: 0, max: 180}
platter: {diameter: 200.0}
materials:
  pla: {filament_diameter: 1.75, temperature: 210, bed_temperature: 60}
tools:
  - {name: E0, number: 0, nozzle_diameter: 0.4, material: pla}
  - {name: E1, number: 1, nozzle_diameter: 0.4, material: pla}
conformal_tool: E0
gcode:
  start: |
    M140 S{bed_temperature}
    M104 T{tool_number} S{temperature}
    G28
    M190 S{bed_temperature}
    M109 T{tool_number} S{temperature}
  end: |
    M104 T0 S0
    M104 T1 S0
    M140 S0
    G91
    G0 Z5
    G90
    M84
