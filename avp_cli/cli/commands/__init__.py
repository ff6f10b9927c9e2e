"""One module per `avp` command (the `cli` layer: may import every other), and their shared options
(`options`)."""
