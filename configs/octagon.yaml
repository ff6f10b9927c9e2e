# The paper's experiment A (section VI.A): a synthetic octagon with coloured (red/green) and shaped
# (point/cross) features on its faces, two binary detectors, 10 viewpoints on a ring, a 90° view cone.
config_version: 1
name: octagon                 # names outputs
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
  ring: {count: 10, radius: 2.5, center: [0, 0]}   # evenly spaced, each looking at the centre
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
  samples: 40000              # (state, viewpoint) pairs sampled per fitted likelihood
  region: {x: [-3.5, 3.5], y: [-3.5, 3.5]}   # theta always covers the whole circle; wide, so the
                                           # likelihoods are broad in x-y like the paper's
  max_components: 4           # EM fits 1..max_components, the number chosen by BIC
  frame: viewpoint            # the paper's per-viewpoint fit (reproduces Table I); new configs: camera
prior: {mean: {x: 0, y: 0, theta: 180}, std: {x: 1.0, y: 1.0, theta: 180}}
filter: {max_components: 20, prune_below: 1.0e-4, merge_distance: 0.5}
estimator: {kind: gmm, point: mode}   # the paper reports the posterior's maximum; new configs: mean (docs/estimate.md)
planner: {criterion: merged_upper_bound, revisit_penalty: 1.0}
trials:
  count: 1000
  true_pose_region: {x: [-0.5, 0.5], y: [-0.5, 0.5]}   # 1 m²; theta uniform
  max_views: 20
  stop: {angular_std_deg: [17.5, 27.5], class_probability: 0.95}
  strategies: [random, planned]
