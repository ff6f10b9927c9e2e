"""The maths on ℝᵐ × Sⁿ: the public array layer (`arrays`: batched (log_weights, means, covariances)),
`GaussianMixture` (`mixture`), entropy bounds (`entropy`), camera ↔ world frames (`frames`), statistics of
weighted point sets (`particle_stats`). Imports numpy and `avp_cli.errors` only: no config, no I/O."""
