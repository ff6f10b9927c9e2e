# A cube and a tile that differ by one face (ring instead of stripe on face 3): near-symmetric objects.
config_version: 1
name: zoo3d_near_symmetric
seed: 2010
tabletop: {}
sensors:
- name: mark
  detects: [dot, cross]
  detection_probability: 0.9
  false_positive_probability: 0.05
- name: pattern
  detects: [stripe, ring]
  detection_probability: 0.85
  false_positive_probability: 0.05
camera:
  aperture_deg: [60, 45]
  max_range: 2.0
  max_incidence_deg: 70
viewpoints:
  hemisphere:
    radius_m: 1.0
    elevations_deg: [15, 40, 65]
    per_ring: 12
    center: [0, 0, 0]
objects:
- name: cube
  box:
    size_m: [0.1, 0.1, 0.1]
  faces:
    0: [dot]
    1: [stripe]
    2: [dot]
    3: [stripe]
    top: [cross]
  rests_on: [bottom, 0]
- name: tile
  box:
    size_m: [0.1, 0.1, 0.1]
  faces:
    0: [dot]
    1: [stripe]
    2: [dot]
    3: [ring]
    top: [cross]
  rests_on: [bottom, 0]
- name: can
  prism: {sides: 6, circumradius: 0.05, height: 0.14}
  faces:
    0: [dot]
    2: [stripe]
    4: [ring]
    top: [cross]
  rests_on: [bottom, 0]
likelihood: {samples: 20000, max_components: 4}
prior:
  mean: {x: 0, y: 0, z: 0, theta: 180}
  std: {x: 0.15, y: 0.15, z: 0.03, theta: 180}
filter: {max_components: 20, prune_below: 0.0001, merge_distance: 0.5, negative_information: true}
planner: {criterion: merged_upper_bound, revisit_penalty: 1.0}
trials:
  count: 1000
  true_pose_region:
    x: [-0.2, 0.2]
    y: [-0.2, 0.2]
    z: [-0.05, 0.05]
  max_views: 20
  stop:
    angular_std_deg: [17.5, 27.5]
    class_probability: 0.95
  strategies: [random, planned]
