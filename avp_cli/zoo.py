"""`python -m avp_cli.zoo`: the `avp zoo` commands (`avp_cli.cli.commands.zoo`) under their older entry point;
the zoo's functions (`avp_cli.studies.zoo`) under their older module name."""

from avp_cli.cli.commands.zoo import app
from avp_cli.studies import zoo as _zoo


def __getattr__(name: str):
    return getattr(_zoo, name)


if __name__ == "__main__":
    app()
