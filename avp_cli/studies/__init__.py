"""Studies built on the runner and the report: the peer comparison at matched accuracy (`compare`), step
timings (`benchmark`), the zoo of objects (`zoo`), the planner diagnosis (`diagnosis`). May import every
layer below it (`core` … `report`); not the CLI."""
