"""The image sensor of the paper's experiment B (§VI.B): real SIFT features of rendered tins or photographs.

Data flow: `settings.load_image_config` (YAML) → `train.train_image_model` (the feature `database` —
render/photographs, SIFT, correspondences, suppression, types — then the type `likelihoods` and their
calibration; saved with `ImageModel.save` to `train.default_path`) → `grid.load_or_build_grid` (real
detections of degraded renders on a grid of relative poses, cached) → `sensor.ImageSensor`: a trial draws
``variant = sensor.draw_variant(rng)`` once, then per view ``obs = sensor.observe(obj, state, camera_pose,
variant)`` and ``sensor.likelihoods(obs, camera_pose)``, per detection a list (one per class) of
`avp_cli.filtering.belief.FeatureLikelihood` for `Belief.update`. `figures` draws the paper's Figures 6 and 7.

Modules: `render` (pinhole camera, ray-cast tin, shading), `scenes` (tins, training and test conditions),
`photos` (a user's turntable folder), `features` (SIFT, correspondences, suppression, types), `database`,
`likelihoods`, `detect` (test-time matching), `grid`, `sensor`, `estimator`, `trials`, `train`, `build`,
`bench`, `figures`, `parallel`, `inputs` and `config_files` (the files a config names), `settings` (the
schema); `kind` is the experiment kind (`avp_cli.sensors.kinds`). Imports `core`, `kernels`, `io`,
`filtering`, `planning`, `config` and the rest of `sensors` only.
"""

from avp_cli.planning.sparse_expected_entropy import SparseExpectedEntropyCriterion

#: The criteria the image estimator supports (the synthetic table's criteria need its per-viewpoint features).
IMAGE_CRITERIA = (SparseExpectedEntropyCriterion.name,)
