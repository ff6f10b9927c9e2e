# Zoo: two octagons that differ by one face (face 5: red on one, red + point on the other).
config_version: 1
name: zoo_pair_one_face
seed: 2008
state:
  dims:
    - {name: x, kind: linear}
    - {name: y, kind: linear}
    - {name: theta, kind: angular}
sensors:
  - {name: color, detects: [red, green], detection_probability: 0.9, false_positive_probability: 0.05}
  - {name: shape, detects: [point, cross], detection_probability: 0.85, false_positive_probability: 0.05}
camera: {aperture_deg: 90, max_range: 4.5, max_incidence_deg: 60}
viewpoints:
  ring: {count: 10, radius: 2.5, center: [0, 0]}
objects:
  - name: octagon
    prism: {sides: 8, circumradius: 0.3}
    faces: {0: [green, point], 1: [green], 2: [red, cross], 3: [green], 4: [green, point], 5: [red], 6: [green],
            7: [green]}
  - name: octagon_b
    prism: {sides: 8, circumradius: 0.3}
    faces: {0: [green, point], 1: [green], 2: [red, cross], 3: [green], 4: [green, point], 5: [red, point],
            6: [green], 7: [green]}
likelihood:
  frame: camera               # one fit per object x feature in the camera frame, moved exactly to each viewpoint
  samples: 160000             # relative (object, camera) poses sampled per object: 4× the zoo's others, so that BIC
                              # keeps the narrow aspect window that tells the two classes apart
  position_std: 1.5           # m: object positions normal about the trial region's centre ...
  region: {x: [-3.5, 3.5], y: [-3.5, 3.5]}   # ... kept inside this region
  max_components: 16          # EM fits 1..max_components aspect components, the number chosen by BIC (15 for point)
prior: {mean: {x: 0, y: 0, theta: 180}, std: {x: 0.29, y: 0.29, theta: 180}}   # x-y: the trial region's std
filter: {max_components: 20, prune_below: 1.0e-4, merge_distance: 0.5}
planner: {criterion: merged_upper_bound, revisit_penalty: 1.0,
          mc_samples: 800}    # mutual_information: 4× the default belief samples, to find that window
trials:
  count: 300
  true_pose_region: {x: [-0.5, 0.5], y: [-0.5, 0.5]}
  max_views: 20
  stop: {angular_std_deg: [17.5, 27.5], class_probability: 0.95}
  strategies: [random, planned]
