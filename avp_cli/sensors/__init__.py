"""The experiment kinds: the interfaces of a sensor model and of a kind (`base`), the registry of kinds
(`kinds`), and a folder per kind: `synthetic/` (the simulated prism sensor, the default) and `image/` (real
SIFT features of rendered tins or photographs). Imports `core`, `kernels`, `io`, `models`, `filtering`,
`planning` and `config` only; knows nothing of the runner, the report or the CLI."""
