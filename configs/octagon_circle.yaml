# The octagon with camera-frame likelihoods (configs/octagon_camera.yaml) and 72 candidate viewpoints on the
# ring's circle, 5 degrees apart: the camera-frame fit is moved exactly to each of them. The planner scores 22
# of them per step (planner.search: coarse_to_fine; `exhaustive` scores all 72, 3× the time).
config_version: 1
name: octagon_circle          # names outputs
seed: 2008                    # root seed of everything random in train and trials
state:                        # continuous part of the state, the same for every object class
  dims:
    - {name: x, kind: linear}       # metres
    - {name: y, kind: linear}
    - {name: theta, kind: angular}  # degrees in YAML, radians inside
sensors:                      # binary feature detectors
  - {name: color, detects: [red, green], detection_probability: 0.9, false_positive_probability: 0.05}
  - {name: shape, detects: [point, cross], detection_probability: 0.85, false_positive_probability: 0.05}
camera: {aperture_deg: 90, max_range: 4.5, max_incidence_deg: 60}
viewpoints:
  circle: {count: 72, radius: 2.5, center: [0, 0]}   # 72 candidates 5 degrees apart, each looking at the centre
objects:
  - name: octagon
    prism: {sides: 8, circumradius: 0.3}
    faces:                    # face index -> features on that face; face 0's outward normal points along theta
      0: [green, point]
      1: [green]
      2: [red, cross]
      3: [green]
      4: [green, point]
      5: [red]
      6: [green]
      7: [green]
likelihood:
  frame: camera               # one fit per object x feature in the camera frame (the default)
  samples: 40000              # relative (object, camera) poses sampled per object
  position_std: 1.5           # m: object positions normal about the trial region's centre ...
  region: {x: [-3.5, 3.5], y: [-3.5, 3.5]}   # ... kept inside this region
  max_components: 10          # EM fits 1..max_components aspect components, the number chosen by BIC
prior: {mean: {x: 0, y: 0, theta: 180}, std: {x: 0.29, y: 0.29, theta: 180}}   # x-y: the trial region's std
filter: {max_components: 20, prune_below: 1.0e-4, merge_distance: 0.5}
planner:
  criterion: merged_upper_bound
  revisit_penalty: 1.0
  search: coarse_to_fine      # score the middles of 12 runs of 6 candidates, then every member of the best 2 runs
trials:
  count: 1000
  true_pose_region: {x: [-0.5, 0.5], y: [-0.5, 0.5]}   # 1 m²; theta uniform
  max_views: 20
  stop: {angular_std_deg: [17.5, 27.5], class_probability: 0.95}
  strategies: [random, planned]
