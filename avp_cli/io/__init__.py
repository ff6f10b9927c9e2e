"""Files: atomic writes, the output policy and run locks (`outputs`), CSV files (`csvfiles`), arrays + JSON in
one checked .npz (`npz`), safe YAML reading (`yaml_input`), provenance records (`provenance`). Knows nothing
of the maths' meaning; imports only `avp_cli.errors` (and the package's version)."""
