# An icf_jax scenario file (docs/scenarios.md, "Scenario files"): run it with
#   icf run examples/pillars.yaml --method icf-rrtconnect
format: icf-scenario/1
name: pillars
description: Two pillars and a crossbar between a start on the left and a goal on the right.
robot: panda                  # the embedded Franka Panda; or {mbm_urdf: path/to/panda_spherized.urdf}
q_start: [0.656, 0.051, 0.005, -1.947, 0.0, 1.998, 1.447]   # rad
q_goal: [-0.638, 0.051, -0.024, -1.947, 0.001, 1.998, 0.123]  # the goal pose is its FK
time_limit: 30.0              # s
obstacles:                    # world frame, metres; sizes as icf_jax primitives (box: half extents)
  - name: pillar_left
    shape: cylinder
    size: [0.04, 0.3]         # radius, half height
    pos: [0.5, 0.12, 0.3]
  - name: pillar_right
    shape: cylinder
    size: [0.04, 0.3]
    pos: [0.5, -0.12, 0.3]
  - name: crossbar
    shape: box
    size: [0.03, 0.2, 0.03]
    pos: [0.5, 0.0, 0.62]
  - name: drone                # a moving obstacle: constant velocity [m/s]
    shape: sphere
    size: [0.05]
    pos: [0.35, 0.6, 0.75]
    motion: {kind: constant, velocity: [0.0, -0.05, 0.0]}
