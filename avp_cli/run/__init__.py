"""Running experiments: the CSV columns and rows (`records`), one trial as a pure function (`trials`), the
resume scan (`resume`), validating a run (`plan`), executing it (`runner`), sweeps (`sweep`) and the engines
that run trials (`engines/`: in process, process pool, Dask). May import every layer below it (`core` …
`sensors`); knows nothing of the report or the CLI."""
