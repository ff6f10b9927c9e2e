# Objects resting on a table in their stable poses, seen from 36 viewpoints on a hemisphere (docs/tabletop.md).
# The hypotheses are class × stable pose (<object>@<face>); the state of each is (x, y, z, theta): the position
# on the table, the table's height and the yaw theta (the rotation about the vertical).
config_version: 1
name: tabletop
seed: 2010
tabletop: {}                  # this section makes the YAML a table-top config
sensors:                      # binary feature detectors
  - {name: mark, detects: [dot, cross], detection_probability: 0.9, false_positive_probability: 0.05}
  - {name: pattern, detects: [stripe, ring], detection_probability: 0.85, false_positive_probability: 0.05}
camera: {aperture_deg: [60, 45], max_range: 2.0, max_incidence_deg: 70}   # frustum [horizontal, vertical]
viewpoints:
  hemisphere: {radius_m: 1.0, elevations_deg: [15, 40, 65], per_ring: 12, center: [0, 0, 0]}
objects:                      # faces: lateral 0..S-1 (box: +x, +y, -x, -y), top, bottom
  - name: box
    box: {size_m: [0.20, 0.12, 0.08]}
    faces: {0: [dot], 1: [stripe], 2: [dot, ring], 3: [stripe], top: [cross]}
    rests_on: [bottom, 1, 0]  # flat, on its long side, on its end
  - name: can
    prism: {sides: 6, circumradius: 0.05, height: 0.14}
    faces: {0: [dot], 2: [stripe], 4: [ring], top: [cross]}
    rests_on: [bottom, top, 0]   # upright, upside down, lying on a side
  - name: wedge
    prism: {sides: 3, circumradius: 0.08, height: 0.15}
    faces: {0: [dot], 1: [stripe], top: [ring], bottom: [cross]}
    rests_on: [2, bottom]     # lying on a long face, standing on its end
likelihood:
  samples: 20000              # camera-frame states per elevation ring × hypothesis
  max_components: 4           # EM fits 1..4 components, chosen by BIC
prior: {mean: {x: 0, y: 0, z: 0, theta: 180}, std: {x: 0.15, y: 0.15, z: 0.03, theta: 180}}
filter: {max_components: 20, prune_below: 1.0e-4, merge_distance: 0.5, negative_information: true}   # non-detections refute
                              # the hypotheses whose features are a superset of the seen ones
planner: {criterion: merged_upper_bound, revisit_penalty: 1.0}
trials:
  count: 1000
  true_pose_region: {x: [-0.2, 0.2], y: [-0.2, 0.2], z: [-0.05, 0.05]}   # z: the table's height
  max_views: 20
  stop: {angular_std_deg: [17.5, 27.5], class_probability: 0.95}
  strategies: [random, planned]
