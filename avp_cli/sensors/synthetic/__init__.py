"""The synthetic prism experiment: the simulated sensor (`sensor`: visibility cones and Bernoulli detections),
the likelihood training that samples it (`training`), the trial setup (`trials`) and the experiment kind
(`kind`). Imports `core`, `io`, `models`, `planning`, `config` and the rest of `sensors` only."""
