# The paper's experiment B (section VI.B): real SIFT features of a jam tin seen from 36 training views in
# 10° steps, feature types, single-view features suppressed, likelihoods from the views and the keypoint
# scales, and a running sensor under bad viewing conditions. The tins are rendered (labels made of real
# photographs, data/labels/README.md); a second tin of another size and label makes it a two-class problem.
# Paths are relative to this file: a copy in another folder must name the labels from there (or by absolute
# paths); every file is checked when the config loads. To use your own object, replace a `tin:` by
#   images: {dir: photos/my_mug, azimuths_deg: [0, 10, ..., 350], distance_m: 0.40}
# (one photograph per azimuth, taken with the camera.training intrinsics; see avp_cli/sensors/image/photos.py).
config_version: 1
name: jam_tin
seed: 2008
camera:
  height_m: 0.16              # optical centre above the table
  pitch_deg: 13               # tilted down
  training: {width: 1280, height: 960, focal_px: 1800}
  test: {width: 640, height: 480, focal_px: 800}
objects:
  - name: jam_tin
    tin: {radius_m: 0.042, body_height_m: 0.105, lid_height_m: 0.010, lid_overhang_m: 0.002,
          label: ../data/labels/jam.png, label_bottom_m: 0.010, label_top_m: 0.095, label_seam_deg: 0}
  - name: rocket_tin
    tin: {radius_m: 0.034, body_height_m: 0.115, lid_height_m: 0.008, lid_overhang_m: 0.002,
          label: ../data/labels/rocket.png, label_bottom_m: 0.010, label_top_m: 0.105, label_seam_deg: 90}
training:
  views: 36                   # 10° steps, as in the paper
  distance_m: 0.35
  light: {azimuth_deg: 20, elevation_deg: 30, diffuse: 0.75, ambient: 0.3}
  noise_std: 1.0
features:
  contrast_threshold: 0.03
  edge_threshold: 10
  surface_tolerance_m: 0.003
  descriptor_max_distance: 300
  type_distance: 180
  match_ratio: 0.8
likelihood:
  max_components: 3
  min_std: {azimuth_deg: 3.0, lateral_m: 0.001, log_size: 0.15}
  calibration_views: 24
test:                         # the bad viewing conditions of the running sensor
  light_azimuth_deg: [-70, 70]
  light_elevation_deg: [5, 60]
  diffuse: [0.4, 0.8]
  ambient: [0.1, 0.25]
  blur_px: [0.8, 1.8]
  noise_std: [3, 8]
  backdrop: true               # a photograph: test.backdrop_texture (default: data/labels/backdrop.png)
  backdrop_blur_px: [2, 4]     # the backdrop stands far behind the tin: out of focus
  # the card's picture: occluder.texture (default: data/labels/occluder.png); the textures' bytes enter the hashes
  occluder: {width_m: [0.03, 0.06], height_m: [0.05, 0.12], gap_m: [0.01, 0.04]}
detection:
  azimuth_step_deg: 2.5
  azimuth_offset_deg: 1.25    # off the training azimuths
  distances_m: [0.48, 0.56, 0.64, 0.72]
  variants: 2
viewpoints:
  ring: {count: 10, radius: 0.6, center: [0, 0]}
# x, y: the std of the trial region (uniform on ±0.1 m: 0.2/√12 m), so that the prior says what the trials do
# (docs/estimate.md); theta: uniform.
prior: {mean: {x: 0, y: 0, theta: 180}, std: {x: 0.0577, y: 0.0577, theta: 180}}
filter: {max_components: 20, prune_below: 1.0e-4, merge_distance: 0.5}
planner: {criterion: sparse_expected_entropy, revisit_penalty: 1.0}
planning: {type_epsilon: 0.005, max_types: 16, belief_components: 8, product_components: 6}
estimator: {point: mean}            # the reported pose: the merged mean (least squares under the belief; lower mean errors than the mode)
running: {kept_matches: 0.2}      # very few features per view (bad viewing conditions), as in the paper
trials:
  count: 1000
  true_pose_region: {x: [-0.1, 0.1], y: [-0.1, 0.1]}
  max_views: 10
  stop: {angular_std_deg: [17.5, 27.5], class_probability: 0.95}
  strategies: [random, planned]
workers: 2                    # processes that build the database and the detection grid (results do not change)
