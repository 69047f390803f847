# The reference machine with its geometry and axis ranges read from the URDF joint chain
# (config/e3d-toolchanger.urdf) instead of this YAML; everything else from the base config.
# tests/kinematics/test_urdf.py checks that both give identical poses.
base: e3d-toolchanger.yaml
name: E3D Toolchanger 5-axis (TAMS, URDF)
urdf: e3d-toolchanger.urdf
