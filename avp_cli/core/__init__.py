"""The maths on ℝᵐ × Sⁿ: the public array layer (`arrays`: batched (log_weights, means, covariances)),
`GaussianMixture` (`mixture`), entropy bounds (`entropy`), camera ↔ world frames (`frames`), statistics of
weighted point sets (`particle_stats`). The bottom layer: imports no other (numpy only; `avp_cli.errors` is
allowed), so no config and no I/O."""
