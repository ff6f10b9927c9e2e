"""Files: atomic writes, the output policy and run locks (`outputs`), CSV files (`csvfiles`), arrays + JSON in
one checked .npz (`npz`), safe YAML reading (`yaml_input`), provenance records (`provenance`). Knows nothing
of the maths' meaning; imports no layer, only `avp_cli.errors`."""
