"""One module per `avp` command."""
