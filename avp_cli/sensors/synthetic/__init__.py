"""The synthetic prism experiment: the simulated sensor (`sensor`: visibility cones and Bernoulli detections)
and the likelihood training that samples it (`training`)."""
