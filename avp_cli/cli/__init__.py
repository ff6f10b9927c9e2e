"""The `avp` command line (`main.app`): typer commands, thin (parse, call a library function, print), one
module per command in `commands/`. The top layer: may import every other."""
